"""Kinetic and potential energy of the beam (for energy balances and the tests)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .forces import BeamModel, strain_energy


def kinetic_energy(model: BeamModel, qdot: NDArray) -> NDArray:
    """T = q'^T M q' / 2: (..., n_dof) -> (...) J."""
    return 0.5 * np.einsum("...a,ab,...b->...", qdot, model.mass_matrix, qdot)


def potential_energy(model: BeamModel, q: NDArray, gravity: bool = True) -> NDArray:
    """Strain energy plus the potential of the constant gravity force, J."""
    U = strain_energy(model, q)
    return U - np.einsum("...a,a->...", q, model.gravity_force) if gravity else U
