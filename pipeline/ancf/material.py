"""Material data and the 2D constitutive choice (plane stress / plane strain, Poisson split).

What each choice means for results (also in README "Constitutive choice and locking"):

* plane stress (default): the out-of-plane stress is zero. Right for a beam whose width is small
  compared with its height (the paper's beam: w/H = 0.075). D = E/(1-nu^2) [[1,nu,0],[nu,1,0],[0,0,(1-nu)/2]].
* plane strain: the out-of-plane strain is zero. Right only for w >> H. With nu = 0.495 the
  Lame constant is ~99 times the shear modulus, so the element is far stiffer.
* Poisson split (enhanced continuum mechanics, Nachbagauer et al. 2012): this element's transverse
  gradient r_y is constant through the height, so the transverse strain cannot follow -nu times
  the bending strain and plain GCM "Poisson-locks": a converged cantilever is too stiff by the factor
  D11/E (1/(1-nu^2) = 1.325 in plane stress at nu = 0.495, ~34 in plane strain). The split
  integrates D0 = diag(E, E, G) with the full rule and only the remainder D - D0 (the nu coupling)
  with one point through the height, which removes the locking.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

PlaneLaw = Literal["plane_stress", "plane_strain"]


@dataclass(frozen=True)
class Material:
    """St. Venant-Kirchhoff solid with Navier-Stokes (Newtonian) viscous damping, SI units.

    Defaults are the paper's silicone rubber (Sect. 9).
    """

    youngs_modulus_pa: float = 1.2e6
    poissons_ratio: float = 0.495
    density_kg_m3: float = 1130.0
    viscosity_pa_s: float = 3.0e4  # mu in sigma_v = 2 mu D + lambda_v tr(D) I
    bulk_viscosity_pa_s: float = 0.0  # lambda_v
    law: PlaneLaw = "plane_stress"
    poisson_split: bool = True

    def __post_init__(self) -> None:
        if not self.youngs_modulus_pa > 0:
            raise ValueError(f"youngs_modulus_pa must be positive, got {self.youngs_modulus_pa}")
        if not -1.0 < self.poissons_ratio < 0.5:
            raise ValueError(f"poissons_ratio must lie in (-1, 0.5), got {self.poissons_ratio}")
        if not self.density_kg_m3 > 0:
            raise ValueError(f"density_kg_m3 must be positive, got {self.density_kg_m3}")
        if self.viscosity_pa_s < 0 or self.bulk_viscosity_pa_s < 0:
            raise ValueError("viscosities must be >= 0")
        if self.law not in ("plane_stress", "plane_strain"):
            raise ValueError(f"law must be 'plane_stress' or 'plane_strain', got {self.law!r}")

    @property
    def shear_modulus_pa(self) -> float:
        return self.youngs_modulus_pa / (2.0 * (1.0 + self.poissons_ratio))

    def elasticity_matrix(self) -> NDArray:
        """Voigt D (3, 3) for [E11, E22, 2 E12] -> [S11, S22, S12]."""
        E, nu = self.youngs_modulus_pa, self.poissons_ratio
        if self.law == "plane_stress":
            c = E / (1.0 - nu**2)
            return c * np.array([[1.0, nu, 0.0], [nu, 1.0, 0.0], [0.0, 0.0, 0.5 * (1.0 - nu)]])
        lam = E * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))
        G = self.shear_modulus_pa
        return np.array([[lam + 2 * G, lam, 0.0], [lam, lam + 2 * G, 0.0], [0.0, 0.0, G]])

    def split_elasticity_matrices(self) -> tuple[NDArray, NDArray]:
        """(D0, Dv): the nu = 0 part diag(E, E, G) and the Poisson remainder D - D0."""
        E, G = self.youngs_modulus_pa, self.shear_modulus_pa
        D0 = np.diag([E, E, G])
        return D0, self.elasticity_matrix() - D0
