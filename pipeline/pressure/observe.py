"""What a photo observes, as a residual of the model's coordinates q (pressure.fit.fit_to).

Each observation of one keyframe gives residual(q) (n_r,) in m and its exact jacobian(q) (n_r, n_dof):

* ``NodeTarget`` (fit_to: positions): W (q - q_photo), the reconstructed node positions (and optionally
  gradients). A photo does not show where the material points are *along* the body: the extraction
  labels them by arc length (or the thickness stretch), so every reconstructed node carries the
  labelling's tangential error (pneunet_two_lines: up to 0.14 mm tangential against 0.06 mm normal).
* ``PointTarget`` (fit_to: points): for every observed body point X_p with its cross-section
  coordinate x2_p (from the photo: the normal offset over the local thickness), the signed normal
  distance d_p = n . (X_p - r(x1*, x2_p)) to the model's material line at x2_p, x1* its foot point
  (closest point) on that line; plus the free end r(L, 0) against the photographed tip (the end
  face is seen, so the tip's place along the body is observed). It measures what the silhouette
  shows, not the arc-length labels. Jacobian: at the foot point (c - r) is along n and r_x is
  normal to it, so the foot point's motion and the normal's turning drop out to first order:
  d d_p / dq = -n^T S(x1*, x2_p).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from ..ancf import Mesh
from ..ancf.shapes import shape_functions, shape_gradients

#: Foot-point iterations at most (Gauss-Newton on x1, the curvature term left out: the rate is kappa * d,
#: about 1e-3 for a 0.1 mm distance on a 70 mm radius, so three steps from the labels reach round-off,
#: one or two from the foot points of a nearby q); they stop once no point moves by FOOT_TOLERANCE * L.
FOOT_ITERATIONS = 4
FOOT_TOLERANCE = 1e-13


@dataclass(frozen=True)
class NodeTarget:
    """W (q - target): W (n_r, n_dof), target (n_dof,)."""

    W: NDArray
    target: NDArray
    #: rows in order along the body (only PointTarget's are: fit._schedule_covariance)
    rows_along_body: ClassVar[bool] = False

    @property
    def n_rows(self) -> int:
        return self.W.shape[0]

    def residual(self, q: NDArray) -> NDArray:
        return self.W @ (q - self.target)

    def jacobian(self, q: NDArray) -> NDArray:
        return self.W


def field_and_derivatives(mesh: Mesh, q: NDArray, x1: NDArray, x2: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """(r (n, 2), r_x1 (n, 2), s (n, 6) shape functions, element (n,)) of q at material points (x1, x2)."""
    element, local = mesh.locate(x1)
    e = mesh.gather(np.asarray(q, float))[element].reshape(len(element), 6, 2)
    s = shape_functions(local, x2, mesh.element_length_m)
    g = shape_gradients(local, x2, mesh.element_length_m)[..., 0]
    return np.einsum("nk,nki->ni", s, e), np.einsum("nk,nki->ni", g, e), s, element


def foot_points(mesh: Mesh, q: NDArray, X: NDArray, x1: NDArray, x2: NDArray) -> NDArray:
    """x1* (n,) in [0, L]: the closest point of the material line x2 of q to X (n, 2), from the guess x1."""
    x1 = np.clip(np.asarray(x1, float), 0.0, mesh.length_m)
    for _ in range(FOOT_ITERATIONS):
        r, r_x, _, _ = field_and_derivatives(mesh, q, x1, x2)
        step = np.einsum("ni,ni->n", X - r, r_x) / np.maximum(np.einsum("ni,ni->n", r_x, r_x), 1e-30)
        x1 = np.clip(x1 + step, 0.0, mesh.length_m)
        if not len(step) or np.abs(step).max() <= FOOT_TOLERANCE * mesh.length_m:
            break
    return x1


@dataclass(frozen=True)
class PointTarget:
    """The normal distances of observed points to the model's material lines, and the tip (module docstring).

    points_m (n, 2) observed positions; x1_m (n,) their labels (only a start for the foot points);
    x2_m (n,) their cross-section coordinates; weights (n,) the material area each stands for; tip_m
    (2,) the photographed free end. The points are kept in the order of their labels (the rows run
    along the body). Rows are scaled so that the points of a frame weigh as much as the n_nodes node
    positions of fit_to: positions (sum of squared row weights = n_nodes), and the tip as one node.
    """

    mesh: Mesh
    points_m: NDArray
    x1_m: NDArray
    x2_m: NDArray
    weights: NDArray
    tip_m: NDArray
    row_weight: NDArray = field(init=False, repr=False)
    #: the last q, its geometry and its foot points: the quasi-static fit asks for the residual and the
    #: Jacobian at the same q, and the dynamic fit at nearby ones (its sensitivity run's q differs from
    #: the plain run's by ~1e-9 m), whose search starts from the last foot points (the foot points, up
    #: to 4 shape-function passes, are most of a residual's cost)
    _cache: list = field(default_factory=lambda: [None, None, None], init=False, repr=False, compare=False)
    #: the rows are the points in order along the body (their labels x1 ascending), for the covariance's
    #: correlation along the body (fit._schedule_covariance)
    rows_along_body: ClassVar[bool] = True

    def __post_init__(self) -> None:
        order = np.argsort(np.asarray(self.x1_m, float), kind="stable")  # along the body
        for name in ("points_m", "x1_m", "x2_m", "weights"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), float)[order])
        w = self.weights
        object.__setattr__(self, "row_weight", np.sqrt(w * (self.mesh.n_nodes / np.sum(w))))

    @property
    def n_rows(self) -> int:
        return len(self.x2_m) + 2

    def _geometry(self, q: NDArray):
        q = np.asarray(q, float)
        last, geometry, last_feet = self._cache
        if last is not None and np.array_equal(last, q):
            return geometry
        x1 = foot_points(self.mesh, q, self.points_m, self.x1_m if last_feet is None else last_feet, self.x2_m)
        r, r_x, s, element = field_and_derivatives(self.mesh, q, x1, self.x2_m)
        t = r_x / np.linalg.norm(r_x, axis=1, keepdims=True)
        n = np.stack([-t[:, 1], t[:, 0]], 1)
        self._cache[:] = [q.copy(), (r, n, s, element), x1]
        return r, n, s, element

    def residual(self, q: NDArray) -> NDArray:
        r, n, _, _ = self._geometry(q)
        d = np.einsum("ni,ni->n", self.points_m - r, n)
        tip = np.asarray(q, float)[self.mesh.n_dof - 6:self.mesh.n_dof - 4] - self.tip_m
        return np.r_[self.row_weight * d, tip]

    def jacobian(self, q: NDArray) -> NDArray:
        """(n_points + 2, n_dof): -w_p n_p^T S(x1*_p, x2_p) on the element's 12 dofs, the tip's unit rows."""
        _, n, s, element = self._geometry(q)
        J = np.zeros((self.n_rows, self.mesh.n_dof))
        # dof 2k + c of the element multiplies s_k in component c (S = [s_1 I, ..., s_6 I])
        block = -(self.row_weight[:, None, None] * s[:, :, None] * n[:, None, :]).reshape(len(s), 12)
        J[np.arange(len(s))[:, None], self.mesh.element_dofs[element]] = block
        J[-2, self.mesh.n_dof - 6] = 1.0
        J[-1, self.mesh.n_dof - 5] = 1.0
        return J

    def misfit(self, q: NDArray) -> tuple[float, float]:
        """(weighted RMS, max) of the points' normal distances, m."""
        r, n, _, _ = self._geometry(q)
        d = np.abs(np.einsum("ni,ni->n", self.points_m - r, n))
        w = np.asarray(self.weights, float)
        return float(np.sqrt(np.sum(w * d * d) / np.sum(w))), float(d.max()) if d.size else 0.0
