"""The planar fully parameterized ANCF beam element (paper Sect. 3.2, 6.1): pure, batched kernels.

Shapes are batch-first: ``(..., n_dof)`` for global coordinate vectors, ``(..., n_el, 12)`` for
element vectors, ``(n_el, n_q, ...)`` for quadrature data. Node dofs: [x, y, r_x1, r_x2, r_y1, r_y2].
The solvers that use these kernels (time integration, statics) are in ``pipeline.integrate``.
"""

from .energy import kinetic_energy, potential_energy
from .forces import (
    BeamModel,
    body_outline,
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
    strain_energy,
)
from .material import Material
from .mesh import (
    Mesh,
    assemble_matrix,
    assemble_vector,
    clamped_dofs,
    free_dofs,
    node_dofs,
    node_errors,
    pinned_dofs,
)
from .shapes import shape_functions, shape_gradients, shape_matrix

__all__ = [
    "BeamModel", "Material", "Mesh", "assemble_matrix", "assemble_vector", "body_outline", "build_model",
    "clamped_dofs", "damping_forces", "damping_matrix", "damping_stiffness", "dissipation_power",
    "distributed_load", "elastic_forces", "elastic_tangent", "free_dofs", "kinetic_energy", "node_dofs",
    "node_errors", "pinned_dofs", "point_force", "position_at", "potential_energy", "shape_functions",
    "shape_gradients", "shape_matrix", "strain_energy",
]
