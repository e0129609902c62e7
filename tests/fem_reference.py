"""Independent 2D plane-stress finite-element reference for the paper's beam (scikit-fem).

The same continuum as the ANCF element (St. Venant-Kirchhoff, 2nd Piola-Kirchhoff S = D E with the
plane-stress D), but discretized with biquadratic 9-node Lagrange quadrilaterals (ElementQuad2) on
a fine structured mesh, total-Lagrangian Newton. Nothing from pipeline.ancf is used here.

Problem: body [0, L] x [-H/2, H/2], width w, clamped (u = 0) on x = 0. Loads: self-weight
rho * g per volume, and/or a tip load P (N, total, -y) applied as a uniform shear traction
P / (H w) on the end face x = L (equipollent to the ANCF point force at the tip centreline,
because int x2 dx2 = 0 over the end face). Output: the displacement of the tip centreline point
(L, 0), which is a node of the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from skfem import (
    Basis,
    BilinearForm,
    ElementQuad2,
    ElementVector,
    FacetBasis,
    LinearForm,
    MeshQuad,
    asm,
    condense,
    solve,
)
from skfem.helpers import ddot, eye, grad, mul, sym_grad, trace, transpose


@dataclass(frozen=True)
class BeamProblem:
    length_m: float = 0.5
    height_m: float = 0.2
    width_m: float = 0.015
    youngs_modulus_pa: float = 1.2e6
    poissons_ratio: float = 0.495
    density_kg_m3: float = 1130.0
    gravity_m_s2: float = 9.81  # acts in -y; 0 for no self-weight
    tip_load_n: float = 0.0  # total, in -y


def _plane_stress_lame(E: float, nu: float) -> tuple[float, float]:
    """(lambda*, mu) with S = lambda* tr(E) I + 2 mu E equal to the plane-stress D."""
    mu = E / (2.0 * (1.0 + nu))
    return E * nu / (1.0 - nu**2), mu


@lru_cache(maxsize=None)
def tip_displacement(problem: BeamProblem, nx: int = 40, ny: int = 16, nonlinear: bool = True) -> tuple[float, float]:
    """Displacement (u_x, u_y) in m of the tip centreline point (L, 0).

    nx x ny biquadratic elements; ``nonlinear`` = total-Lagrangian SVK Newton, else linear elasticity.
    """
    p = problem
    if ny % 2:
        raise ValueError("ny must be even so that the centreline is a mesh line")
    mesh = MeshQuad.init_tensor(
        np.linspace(0.0, p.length_m, nx + 1), np.linspace(-0.5 * p.height_m, 0.5 * p.height_m, ny + 1)
    ).with_boundaries({"root": lambda x: np.isclose(x[0], 0.0), "tip": lambda x: np.isclose(x[0], p.length_m)})
    element = ElementVector(ElementQuad2())
    basis = Basis(mesh, element, intorder=5)
    tip_basis = FacetBasis(mesh, element, facets=mesh.boundaries["tip"], intorder=5)
    lam, mu = _plane_stress_lame(p.youngs_modulus_pa, p.poissons_ratio)
    w = p.width_m

    body = np.array([0.0, -p.density_kg_m3 * p.gravity_m_s2])
    traction = np.array([0.0, -p.tip_load_n / (p.height_m * w)])

    @LinearForm
    def external(v, _):
        return w * (body[0] * v[0] + body[1] * v[1])

    @LinearForm
    def tip_traction(v, _):
        return w * (traction[0] * v[0] + traction[1] * v[1])

    f = asm(external, basis) + asm(tip_traction, tip_basis)
    fixed = basis.get_dofs("root").all()

    @BilinearForm
    def linear_stiffness(u, v, _):
        eps_u, eps_v = sym_grad(u), sym_grad(v)
        return w * (lam * trace(eps_u) * trace(eps_v) + 2.0 * mu * ddot(eps_u, eps_v))

    K0 = asm(linear_stiffness, basis)
    x = solve(*condense(K0, f, D=fixed))
    if nonlinear:

        def kinematics(prev):
            G = grad(prev)
            I = eye(np.ones(G.shape[2:]), 2)
            F = I + G
            E = 0.5 * (mul(transpose(F), F) - I)
            S = lam * trace(E) * I + 2.0 * mu * E
            return F, S

        @BilinearForm
        def tangent(du, v, prm):
            F, S = kinematics(prm["prev"])
            dE = 0.5 * (mul(transpose(F), grad(du)) + mul(transpose(grad(du)), F))
            dS = lam * trace(dE) * eye(np.ones(dE.shape[2:]), 2) + 2.0 * mu * dE
            return w * ddot(mul(grad(du), S) + mul(F, dS), grad(v))

        @LinearForm
        def internal(v, prm):
            F, S = kinematics(prm["prev"])
            return w * ddot(mul(F, S), grad(v))

        for _ in range(30):
            prev = basis.interpolate(x)
            r = f - asm(internal, basis, prev=prev)
            K = asm(tangent, basis, prev=prev)
            dx = solve(*condense(K, r, D=fixed))
            x = x + dx
            if np.linalg.norm(dx) <= 1e-12 * max(np.linalg.norm(x), 1e-30):
                break
        else:
            raise RuntimeError("FE Newton did not converge")
    # the tip centreline (L, 0) is a mesh vertex: read its two nodal dofs directly
    vertex = int(np.argmin(np.hypot(mesh.p[0] - p.length_m, mesh.p[1])))
    ux, uy = x[basis.nodal_dofs[:, vertex]]
    return float(ux), float(uy)


@lru_cache(maxsize=None)
def natural_frequencies_hz(problem: BeamProblem, nx: int = 40, ny: int = 16, count: int = 4) -> tuple[float, ...]:
    """Lowest natural frequencies (Hz) of the clamped beam, linear plane-stress elasticity, consistent mass."""
    from scipy.sparse.linalg import eigsh
    from skfem.helpers import dot

    p = problem
    mesh = MeshQuad.init_tensor(
        np.linspace(0.0, p.length_m, nx + 1), np.linspace(-0.5 * p.height_m, 0.5 * p.height_m, ny + 1)
    ).with_boundaries({"root": lambda x: np.isclose(x[0], 0.0)})
    basis = Basis(mesh, ElementVector(ElementQuad2()), intorder=5)
    lam, mu = _plane_stress_lame(p.youngs_modulus_pa, p.poissons_ratio)

    @BilinearForm
    def stiffness(u, v, _):
        eps_u, eps_v = sym_grad(u), sym_grad(v)
        return p.width_m * (lam * trace(eps_u) * trace(eps_v) + 2.0 * mu * ddot(eps_u, eps_v))

    @BilinearForm
    def mass(u, v, _):
        return p.width_m * p.density_kg_m3 * dot(u, v)

    free = basis.complement_dofs(basis.get_dofs("root"))
    K = asm(stiffness, basis)[free][:, free]
    M = asm(mass, basis)[free][:, free]
    w2 = eigsh(K, k=count, M=M, sigma=0.0, which="LM", return_eigenvectors=False)
    return tuple(float(f) for f in np.sort(np.sqrt(w2)) / (2.0 * np.pi))
