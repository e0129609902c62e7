"""Where the body is at a configuration: element vectors, material points, the outline (numpy only).

Kept apart from ``forces`` (whose compiled kernels load numba, 0.3 s): the figures, the extraction's
checks and the pressure fit's observations need positions alone.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .mesh import Mesh
from .shapes import shape_functions


def element_vectors(mesh: Mesh, q: NDArray) -> NDArray:
    """(..., n_dof) -> (..., n_el, 6, 2) element vector coordinates e_k."""
    q = np.asarray(q)
    return mesh.gather(q).reshape(q.shape[:-1] + (mesh.n_elements, 6, 2))


def position_at(mesh: Mesh, q: NDArray, x1: ArrayLike, x2: ArrayLike) -> NDArray:
    """r = S(x) e at body points: q (..., n_dof), x1/x2 (n,) -> (..., n, 2)."""
    element, local = mesh.locate(np.asarray(x1, dtype=float).ravel())
    s = shape_functions(local, np.broadcast_to(np.asarray(x2, float).ravel(), local.shape), mesh.element_length_m)
    e_vec = element_vectors(mesh, q)[..., element, :, :]  # (..., n, 6, 2)
    return np.einsum("nk,...nki->...ni", s, e_vec)


def body_outline(mesh: Mesh, q: NDArray, n: int = 41) -> NDArray:
    """Closed outline of the body at q: top edge, tip, bottom edge reversed, root; (2n + 1, 2) m."""
    x1 = np.linspace(0.0, mesh.length_m, n)
    h = 0.5 * mesh.height_m
    top = position_at(mesh, q, x1, np.full(n, h))
    bottom = position_at(mesh, q, x1, np.full(n, -h))
    return np.concatenate([top, bottom[::-1], top[:1]])
