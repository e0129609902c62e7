"""The planar fully parameterized ANCF beam element (paper Sect. 3.2, 6.1): pure, batched kernels.

Shapes are batch-first: ``(..., n_dof)`` for global coordinate vectors, ``(..., n_el, 12)`` for
element vectors, ``(n_el, n_q, ...)`` for quadrature data. Node dofs: [x, y, r_x1, r_x2, r_y1, r_y2].
"""

from .forces import (
    BeamModel,
    build_model,
    damping_forces,
    damping_matrix,
    damping_stiffness,
    dissipation_power,
    distributed_load,
    elastic_forces,
    elastic_tangent,
    point_force,
    position_at,
    body_outline,
    strain_energy,
)
from .material import Material
from .mesh import Mesh, assemble_matrix, assemble_vector, clamped_dofs, node_dofs, pinned_dofs
from .shapes import shape_functions, shape_gradients, shape_matrix
from .solve import (
    ConvergenceError,
    GeneralizedAlpha,
    free_dofs,
    integrate,
    kinetic_energy,
    potential_energy,
    solve_static,
)

__all__ = [
    "BeamModel", "body_outline", "ConvergenceError", "free_dofs", "GeneralizedAlpha", "Material", "Mesh", "assemble_matrix",
    "assemble_vector", "build_model", "clamped_dofs", "damping_forces", "damping_matrix",
    "damping_stiffness", "dissipation_power", "distributed_load", "elastic_forces", "elastic_tangent",
    "integrate", "kinetic_energy", "node_dofs", "pinned_dofs", "point_force", "position_at",
    "potential_energy", "shape_functions", "shape_gradients", "shape_matrix", "solve_static",
    "strain_energy",
]
