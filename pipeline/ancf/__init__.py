"""The planar fully parameterized ANCF beam element (paper Sect. 3.2, 6.1): pure, batched kernels.

Shapes are batch-first: ``(..., n_dof)`` for global coordinate vectors, ``(..., n_el, 12)`` for
element vectors, ``(n_el, n_q, ...)`` for quadrature data. Node dofs: [x, y, r_x1, r_x2, r_y1, r_y2].
The solvers that use these kernels (time integration, statics) are in ``pipeline.integrate``.

The names below are loaded on first use (PEP 562): ``from msc.pipeline.ancf import Mesh`` loads the
mesh and the shape functions alone, without the compiled (numba) kernels of ``forces`` and ``energy``,
whose loading takes 0.3-0.5 s; ``msc reconstruct`` and ``msc export`` need only the former.
"""

from __future__ import annotations

import importlib

#: public name -> the submodule that defines it
_WHERE = {
    "kinetic_energy": "energy", "potential_energy": "energy",
    **{name: "forces" for name in (
        "BeamModel", "build_model", "damping_forces", "damping_matrix", "damping_stiffness",
        "dissipation_power", "distributed_load", "elastic_forces", "elastic_tangent", "point_force",
        "strain_energy")},
    **{name: "geometry" for name in ("body_outline", "element_vectors", "position_at")},
    "Material": "material",
    **{name: "mesh" for name in (
        "Mesh", "assemble_matrix", "assemble_vector", "clamped_dofs", "free_dofs", "node_dofs", "node_errors",
        "pinned_dofs")},
    **{name: "shapes" for name in ("shape_functions", "shape_gradients", "shape_matrix")},
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{where}"), name)
    globals()[name] = value  # once loaded, an ordinary module attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
