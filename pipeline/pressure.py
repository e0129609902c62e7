"""From generalized actuation forces to air pressure (paper Sect. 8, Eq. 19-32).

Two actuator models, both linear in the coordinates q for a uniform pressure on each channel:

* **Chambers** (Sect. 8.6, Eq. 30-31): a closed cavity inside the body, given in the straight
  (material) coordinates (x1 along the body, x2 across from the centreline) as a rectangle or a
  polygon. By Nanson's formula, n da = J F^-T n_o dA_o, the pressure force on the cavity walls is
  ``Q_p = p C_p(q)`` with ``C_p = w * oint_Gamma S^T R S_,t dt q`` (R rotates the tangent onto the
  cavity's outward normal). In the plane the current line element ``dr = S_,t e dt`` is linear in
  e, so ``C_p(q) = K q`` with a constant, symmetric matrix K, and ``C_p = w dA/dq`` (A = current
  cavity area): positive pressure pushes the walls away from the cavity (virtual work p dV).
* **Face patches** (Sect. 8.3-8.5, Eq. 20-29): a uniform pressure on a stretch of the top
  (x2 = +H/2) or bottom (x2 = -H/2) face, acting along the current surface normal; positive
  pressure pushes INTO the body (traction -p n_out). Each patch gives one column of beta_s,
  ``beta_k(q) = K_k q`` with a constant, non-symmetric K_k (a follower load).

The pressures follow from matching the generalized actuation forces on the degrees of freedom,
``Q_sd = B_di^T Q_ca`` (Eq. 19; B_di keeps the non-support coordinates), by least squares at every
time sample: ``Q_sd ~ beta(q(t)) p(t)``. One shared chamber pressure is the paper's
``p_t = Q_c . C_p / C_p . C_p``. Bounds and rate limits turn it into a bounded least squares.

Kernels here are pure functions on arrays; ``pressure_stage`` is the stage; ``write_pressure_outputs``
writes pressure.csv, pressure.json and the plots.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from . import atomic
from .ancf import Mesh, assemble_matrix, free_dofs, node_errors
from .ancf.mesh import assemble_chain
from .ancf import compiled
from .ancf.forces import BeamModel, element_elastic_tangent
from .ancf.mesh import assemble_dense_batch
from .ancf.shapes import gauss_legendre, shape_functions, shape_gradients
from .artifacts import ActuationForces
from .errors import ConvergenceError
from .integrate import GeneralizedAlpha, Loads, integrate, interpolate_rows
from .record import NULL_RECORDER

#: Rotation taking a tangent onto the normal on its right (clockwise by 90 degrees): the outward
#: normal of a counter-clockwise boundary.
ROTATE_RIGHT = np.array([[0.0, 1.0], [-1.0, 0.0]])
#: Rotation onto the normal on the left (counter-clockwise by 90 degrees).
ROTATE_LEFT = ROTATE_RIGHT.T
#: Gauss points per boundary piece. The integrand S^T R S_,t is at most degree 5 along a straight
#: segment in material coordinates (s1 is cubic in x1, s3/s6 bilinear), so 3 points are exact.
BOUNDARY_GAUSS_POINTS = 3
#: Default number of forward-check steps over the run when no step is given.
DEFAULT_FORWARD_STEPS = 200
#: Per-sample residuals are relative to max(|Q_sd(t)|, RESIDUAL_FLOOR * max_t |Q_sd|).
RESIDUAL_FLOOR = 1e-6


# =================================================================================================
# kernels: boundary integrals that are linear in q
# =================================================================================================
def split_at_element_borders(mesh: Mesh, start: ArrayLike, end: ArrayLike) -> list[tuple[NDArray, NDArray]]:
    """Cut the straight material segment start -> end (x1, x2) where it crosses element borders.

    Returns the pieces in order, each a (start, end) pair of (2,) arrays; a piece lies in one element.
    """
    a, b = np.asarray(start, float), np.asarray(end, float)
    l = mesh.element_length_m
    lo, hi = sorted((a[0], b[0]))
    borders = l * np.arange(1, mesh.n_elements)
    inside = borders[(borders > lo + 1e-12 * l) & (borders < hi - 1e-12 * l)]
    if b[0] == a[0]:
        ts = np.array([0.0, 1.0])
    else:
        ts = np.concatenate([[0.0], np.sort((inside - a[0]) / (b[0] - a[0])), [1.0]])
    points = a[None, :] + ts[:, None] * (b - a)[None, :]
    return [(points[i], points[i + 1]) for i in range(len(ts) - 1) if ts[i + 1] - ts[i] > 1e-14]


def boundary_blocks(
    mesh: Mesh,
    segments: Sequence[tuple[ArrayLike, ArrayLike]],
    rotation: NDArray,
    width_m: float,
    n_gauss: int = BOUNDARY_GAUSS_POINTS,
) -> NDArray:
    """Element blocks (n_el, 12, 12) of K = w * sum_segments int S^T R S_,t dt over straight material segments.

    ``K @ q`` is the generalized force of a unit pressure whose traction per current length is
    ``R dr``; segments are (start, end) pairs of (x1, x2) points in the straight configuration. Each
    piece lies in one element, so K is the assembly of these blocks (boundary_matrix).
    """
    out = np.zeros((mesh.n_elements, 12, 12))
    pieces = [p for a, b in segments for p in split_at_element_borders(mesh, a, b)]
    if not pieces:
        return out
    starts = np.array([p[0] for p in pieces])  # (n_s, 2)
    deltas = np.array([p[1] - p[0] for p in pieces])  # (n_s, 2) dx/dt on t in [0, 1]
    l = mesh.element_length_m
    mid = starts[:, 0] + 0.5 * deltas[:, 0]
    element = np.clip(np.floor(mid / l).astype(int), 0, mesh.n_elements - 1)  # (n_s,)
    t, wt = gauss_legendre(n_gauss, 0.0, 1.0)
    x = starts[:, None, :] + t[None, :, None] * deltas[:, None, :]  # (n_s, g, 2)
    x1_local = x[..., 0] - (element * l)[:, None]
    s = shape_functions(x1_local, x[..., 1], l)  # (n_s, g, 6)
    ds_dt = np.einsum("sgkI,sI->sgk", shape_gradients(x1_local, x[..., 1], l), deltas)  # (n_s, g, 6)
    scalar = width_m * np.einsum("g,sgk,sgm->skm", wt, s, ds_dt)  # (n_s, 6, 6)
    blocks = np.einsum("skm,ij->skimj", scalar, rotation).reshape(len(pieces), 12, 12)
    np.add.at(out, element, blocks)
    return out


def boundary_matrix(
    mesh: Mesh,
    segments: Sequence[tuple[ArrayLike, ArrayLike]],
    rotation: NDArray,
    width_m: float,
    n_gauss: int = BOUNDARY_GAUSS_POINTS,
) -> sp.csr_array:
    """K = w * sum_segments int S^T R S_,t dt (global, n_dof x n_dof CSR), the assembly of boundary_blocks."""
    return sp.csr_array(assemble_matrix(mesh, boundary_blocks(mesh, segments, rotation, width_m, n_gauss), sparse=True))


def rectangle_polygon(x1_start_m: float, x1_end_m: float, offset_m: float, height_m: float) -> NDArray:
    """Corners (4, 2) of a rectangular cavity, counter-clockwise in (x1, x2)."""
    lo, hi = offset_m - 0.5 * height_m, offset_m + 0.5 * height_m
    return np.array([[x1_start_m, lo], [x1_end_m, lo], [x1_end_m, hi], [x1_start_m, hi]], dtype=float)


def polygon_area(polygon: ArrayLike) -> float:
    """Signed shoelace area of a closed polygon (n, 2); positive when counter-clockwise."""
    p = np.asarray(polygon, float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def chamber_blocks(mesh: Mesh, polygon: ArrayLike, n_gauss: int = BOUNDARY_GAUSS_POINTS) -> NDArray:
    """Element blocks (n_el, 12, 12) of the Nanson chamber matrix (chamber_matrix)."""
    p = np.asarray(polygon, float)
    if polygon_area(p) < 0.0:
        p = p[::-1]
    segments = [(p[i], p[(i + 1) % len(p)]) for i in range(len(p))]
    return boundary_blocks(mesh, segments, ROTATE_RIGHT, mesh.width_m, n_gauss)


def chamber_matrix(mesh: Mesh, polygon: ArrayLike, n_gauss: int = BOUNDARY_GAUSS_POINTS) -> sp.csr_array:
    """Nanson chamber matrix K with C_p(q) = K q = w dA_cavity/dq (Eq. 30-31, closed form).

    polygon: (n, 2) corners in material coordinates, either orientation. K is constant and symmetric.
    """
    return sp.csr_array(assemble_matrix(mesh, chamber_blocks(mesh, polygon, n_gauss), sparse=True))


def face_patch_matrix(
    mesh: Mesh, face: str, x1_start_m: float, x1_end_m: float, n_gauss: int = BOUNDARY_GAUSS_POINTS
) -> sp.csr_array:
    """Matrix K_k of a uniform unit pressure on a patch of the top or bottom face: beta_k(q) = K_k q
    (the assembly of face_patch_blocks)."""
    return sp.csr_array(assemble_matrix(mesh, face_patch_blocks(mesh, face, x1_start_m, x1_end_m, n_gauss), sparse=True))


def face_patch_blocks(
    mesh: Mesh, face: str, x1_start_m: float, x1_end_m: float, n_gauss: int = BOUNDARY_GAUSS_POINTS
) -> NDArray:
    """Element blocks (n_el, 12, 12) of a uniform unit pressure on a patch of the top or bottom face.

    Positive pressure pushes into the body: traction -p n_out, n_out = outward normal of the solid.
    Along increasing x1 the outward normal of the top face is on the left, of the bottom on the right.
    """
    half = 0.5 * mesh.height_m
    if face == "top":
        x2, outward = half, ROTATE_LEFT
    elif face == "bottom":
        x2, outward = -half, ROTATE_RIGHT
    else:
        raise ValueError(f"face must be 'top' or 'bottom', got {face!r}")
    segment = [((x1_start_m, x2), (x1_end_m, x2))]
    return boundary_blocks(mesh, segment, -outward, mesh.width_m, n_gauss)


def linear_columns(matrices: Sequence, q: NDArray) -> NDArray:
    """Columns c_k(q) = K_k q for a batch of configurations: q (n_t, n_dof) -> (n_t, n_dof, n_ch)."""
    q = np.atleast_2d(q)
    return np.stack([np.asarray((K @ q.T).T) for K in matrices], axis=-1)


# =================================================================================================
# kernels: least squares for the pressures
# =================================================================================================
def least_squares_pressures(beta: NDArray, force: NDArray, rcond: float = 1e-12) -> NDArray:
    """Unbounded least squares p(t) = argmin |beta(t) p - Q(t)|, batched over time.

    beta (n_t, n_d, n_ch), force (n_t, n_d) -> (n_t, n_ch). A batched QR solve (Householder, no
    squaring of the condition number); samples whose R is rank deficient use the pseudo-inverse
    (minimum-norm solution), as does n_ch > n_d.
    """
    n_t, n_d, n_ch = beta.shape
    if n_ch > n_d:
        return np.einsum("tcd,td->tc", np.linalg.pinv(beta, rcond=rcond), force)
    Qm, R = np.linalg.qr(beta)  # (n_t, n_d, n_ch), (n_t, n_ch, n_ch)
    diag = np.abs(np.diagonal(R, axis1=-2, axis2=-1))
    scale = np.maximum(diag.max(axis=-1, initial=0.0), np.finfo(float).tiny)
    ok = diag.min(axis=-1) > rcond * 1e3 * scale
    p = np.zeros((n_t, n_ch))
    if ok.any():
        rhs = np.einsum("tdc,td->tc", Qm[ok], force[ok])
        p[ok] = np.linalg.solve(R[ok], rhs[..., None])[..., 0]
    if (~ok).any():
        p[~ok] = np.einsum("tcd,td->tc", np.linalg.pinv(beta[~ok], rcond=rcond), force[~ok])
    return p


def _bounded_sample(A: NDArray, b: NDArray, lo: NDArray, hi: NDArray, p_free: NDArray) -> NDArray:
    """min |A p - b| subject to lo <= p <= hi for one sample (closed form for one channel)."""
    if np.all(p_free >= lo) and np.all(p_free <= hi):
        return p_free
    if A.shape[1] == 1:  # a convex parabola: the bounded minimum is the clipped free minimum
        return np.clip(p_free, lo, hi)
    from scipy.optimize import lsq_linear

    lo_ = np.where(lo == hi, lo - 1e-12 * (1 + abs(lo)), lo)  # lsq_linear wants lo < hi
    return np.clip(lsq_linear(A, b, bounds=(lo_, hi), method="bvls").x, lo, hi)


def bounded_pressures(
    beta: NDArray,
    force: NDArray,
    times_s: NDArray,
    min_pa: float | None = None,
    max_pa: float | None = None,
    max_rate_pa_s: float | None = None,
    free_solution: NDArray | None = None,
) -> NDArray:
    """Least-squares pressures with bounds and a rate limit, (n_t, n_ch).

    Bounds alone: each sample is an independent bounded least squares (only the samples whose free
    solution leaves the box are re-solved). Rate limit |dp/dt| <= max_rate_pa_s: a causal,
    sequential bounded least squares in time; sample k is solved in the box
    [max(min, p_{k-1} - r dt), min(max, p_{k-1} + r dt)]. This is greedy (it does not look ahead),
    so it is feasible by construction but not the optimum of the whole schedule.
    """
    p_free = least_squares_pressures(beta, force) if free_solution is None else free_solution
    n_t, n_ch = p_free.shape
    lo = np.full(n_ch, -np.inf if min_pa is None else float(min_pa))
    hi = np.full(n_ch, np.inf if max_pa is None else float(max_pa))
    if max_rate_pa_s is None:
        outside = np.any((p_free < lo) | (p_free > hi), axis=1)
        p = p_free.copy()
        for k in np.flatnonzero(outside):
            p[k] = _bounded_sample(beta[k], force[k], lo, hi, p_free[k])
        return p
    rate = float(max_rate_pa_s)
    p = np.empty_like(p_free)
    p[0] = _bounded_sample(beta[0], force[0], lo, hi, p_free[0])
    dts = np.diff(times_s)
    for k in range(1, n_t):
        step = rate * dts[k - 1]
        lo_k = np.maximum(lo, p[k - 1] - step)
        hi_k = np.minimum(hi, p[k - 1] + step)
        lo_k = np.minimum(lo_k, hi_k)  # the previous value lies in [lo, hi], so this is a no-op guard
        p[k] = _bounded_sample(beta[k], force[k], lo_k, hi_k, p_free[k])
    return p


def compliance_weighting(model: BeamModel, q: NDArray, free: NDArray) -> NDArray:
    """W(t) = S K_ff(q(t))^-1 with S the node-position rows: (n_t, n_pos, n_free).

    |W (Q_sd - beta p)| is the quasi-static node displacement (m) that the force the pressures leave
    unexplained would cause, so minimizing it asks for the schedule that bends the body closest to
    the plan, instead of the one closest in the mixed N / N m force norm of Eq. 29. The tangent
    stiffness K of every sample is assembled in one batched call.
    """
    if model.fused_layout is not None:
        blocks = compiled.element_tangents_batch(q, None, model.fused_layout)
    else:
        blocks = element_elastic_tangent(model, model.mesh.gather(q).reshape(len(q), model.mesh.n_elements, 6, 2))
    K = assemble_dense_batch(model.mesh, blocks)[:, free][:, :, free]
    positions = np.flatnonzero(free % 6 < 2)
    selector = np.zeros((len(positions), len(free)))
    selector[np.arange(len(positions)), positions] = 1.0
    # S K^-1 = (K^-T S^T)^T, K symmetric: one batched solve with the selector as right-hand side
    return np.swapaxes(np.linalg.solve(K, np.broadcast_to(selector.T, (len(q),) + selector.T.shape)), 1, 2)


def relative_residual(beta: NDArray, p: NDArray, force: NDArray) -> tuple[NDArray, NDArray]:
    """Share of the force left unexplained: |Q - beta p| / |Q| per sample, and Q - beta p.

    Returns (residual (n_t,), unexplained (n_t, n_d)). The denominator is floored at
    RESIDUAL_FLOOR * max_t |Q| so that samples where the required force is only round-off (a start
    from rest) do not report a meaningless 0/0; a run with Q = 0 throughout has residual 0.
    """
    unexplained = force - np.einsum("tdc,tc->td", beta, p)
    norm_q = np.linalg.norm(force, axis=1)
    norm_r = np.linalg.norm(unexplained, axis=1)
    floor = RESIDUAL_FLOOR * (norm_q.max(initial=0.0))
    denom = np.maximum(norm_q, floor)
    res = np.divide(norm_r, denom, out=np.zeros_like(norm_r), where=denom > 0)
    return res, unexplained


# =================================================================================================
# layout: channels from the plan section
# =================================================================================================
@dataclass(frozen=True)
class PressureLayout:
    """Pressure channels: a name and the constant matrix K_ch of each, with column c_ch(q) = K_ch q.

    element_blocks: (n_ch, n_el, 12, 12) the element blocks whose assembly is K_ch (what the
    compiled integrators take); matrices: the assembled K_ch (CSR); description: JSON-able layout
    (chambers or patches in material coordinates, m) for pressure.json.
    """

    mode: str
    channel_names: tuple[str, ...]
    element_blocks: NDArray = field(repr=False)
    description: list = field(default_factory=list)
    matrices: tuple = field(init=False, repr=False)

    def __post_init__(self) -> None:
        blocks = np.ascontiguousarray(self.element_blocks, dtype=float)
        blocks.setflags(write=False)
        object.__setattr__(self, "element_blocks", blocks)
        object.__setattr__(self, "matrices", tuple(sp.csr_array(assemble_chain(b, sparse=True)) for b in blocks))

    def columns(self, q: NDArray) -> NDArray:
        """beta(q) over all coordinates: (n_t, n_dof) -> (n_t, n_dof, n_ch)."""
        return linear_columns(self.matrices, q)

    def force(self, q: NDArray, p: NDArray) -> NDArray:
        """Generalized pressure force sum_ch p_ch K_ch q for one configuration (n_dof,)."""
        return sum(pc * (K @ q) for pc, K in zip(p, self.matrices))

    def jacobian(self, p: NDArray):
        """d(sum_ch p_ch K_ch q)/dq = sum_ch p_ch K_ch (constant in q), sparse (n_dof, n_dof)."""
        return sum(pc * K for pc, K in zip(p, self.matrices))


def _field(obj: Any, name: str, default: Any = None) -> Any:
    return getattr(obj, name, default)


def _check_inside(mesh: Mesh, polygon: NDArray, where: str) -> None:
    half = 0.5 * mesh.height_m
    tol = 1e-12 * max(mesh.length_m, mesh.height_m)
    if np.any(polygon[:, 0] < -tol) or np.any(polygon[:, 0] > mesh.length_m + tol):
        raise ValueError(f"{where}: x1 must lie in [0, {mesh.length_m:g}] m (the body's length); got {polygon[:, 0].tolist()}")
    if np.any(np.abs(polygon[:, 1]) > half + tol):
        raise ValueError(f"{where}: x2 must lie in [-{half:g}, {half:g}] m (half the height); got {polygon[:, 1].tolist()}")


def chamber_polygon(mesh: Mesh, chamber: Any, index: int) -> NDArray:
    """The cavity polygon (n, 2) of one ChamberSpec, validated against the body."""
    where = f"pressure.chambers[{index}]"
    poly = _field(chamber, "polygon_m")
    if poly is not None:
        poly = np.asarray(poly, float)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
            raise ValueError(f"{where}.polygon_m: give at least three (x1, x2) corners in m")
        if abs(polygon_area(poly)) <= 0.0:
            raise ValueError(f"{where}.polygon_m: the polygon has zero area")
        where += ".polygon_m"
    else:
        a, b = float(chamber.x1_start_m), float(chamber.x1_end_m)
        h = float(chamber.height_m)
        if not b > a:
            raise ValueError(f"{where}: x1_end_m ({b:g}) must be greater than x1_start_m ({a:g})")
        if not h > 0:
            raise ValueError(f"{where}.height_m must be positive, got {h:g}")
        poly = rectangle_polygon(a, b, float(chamber.offset_m), h)
    _check_inside(mesh, poly, where)
    return poly


def _patches(mesh: Mesh, points: Sequence[Any]) -> list[tuple[str, float, float, float]]:
    """(face, x1, start, end) of every pressure point: its patch, or its tributary stretch of face."""
    out = []
    for i, pt in enumerate(points):
        x1, face = float(pt.x1_m), str(pt.face)
        if face not in ("top", "bottom"):
            raise ValueError(f"pressure.points[{i}].face must be 'top' or 'bottom', got {face!r}")
        if not 0.0 <= x1 <= mesh.length_m:
            raise ValueError(f"pressure.points[{i}].x1_m = {x1:g} lies outside the body [0, {mesh.length_m:g}] m")
        out.append([face, x1, _field(pt, "patch_length_m"), i])
    rows = []
    for i, (face, x1, patch, _) in enumerate(out):
        if patch is not None:
            if not float(patch) > 0:
                raise ValueError(f"pressure.points[{i}].patch_length_m must be positive, got {patch}")
            a, b = max(0.0, x1 - 0.5 * patch), min(mesh.length_m, x1 + 0.5 * patch)
        else:  # tributary stretch: half-way to the neighbouring points on the same face
            same = sorted(o[1] for o in out if o[0] == face)
            k = same.index(x1)
            a = 0.0 if k == 0 else 0.5 * (same[k - 1] + x1)
            b = mesh.length_m if k == len(same) - 1 else 0.5 * (x1 + same[k + 1])
        if not b > a:
            raise ValueError(f"pressure.points[{i}]: its patch on the {face} face has zero length; give patch_length_m")
        rows.append((face, x1, a, b))
    return rows


def build_layout(mesh: Mesh, section: Any) -> PressureLayout:
    """Channels of a PressureSection: one shared chamber pressure, one per chamber line, or patches."""
    mode = str(section.mode)
    chambers = list(_field(section, "chambers", []) or [])
    points = list(_field(section, "points", []) or [])
    if mode in ("shared", "per_line"):
        if not chambers:
            raise ValueError(f"pressure.mode is {mode!r} but pressure.chambers is empty; describe at least one chamber")
        polys = [chamber_polygon(mesh, c, i) for i, c in enumerate(chambers)]
        blocks = [chamber_blocks(mesh, p) for p in polys]
        lines = [str(_field(c, "line", "main")) for c in chambers]
        desc = [
            {"index": i, "line": lines[i], "polygon_m": polys[i].tolist(),
             "area_m2": abs(polygon_area(polys[i])), "volume_m3": abs(polygon_area(polys[i])) * mesh.width_m}
            for i in range(len(polys))
        ]
        if mode == "shared":
            return PressureLayout(mode, ("shared",), np.array([sum(blocks)]), desc)
        names = tuple(dict.fromkeys(lines))  # first-seen order
        grouped = np.array([sum(b for b, ln in zip(blocks, lines) if ln == name) for name in names])
        return PressureLayout(mode, names, grouped, desc)
    if mode == "space_dependent":
        if not points:
            raise ValueError("pressure.mode is 'space_dependent' but pressure.points is empty; list the pressure points")
        rows = _patches(mesh, points)
        blocks = np.array([face_patch_blocks(mesh, face, a, b) for face, _, a, b in rows])
        names = tuple(f"p{k + 1}_{face}" for k, (face, *_rest) in enumerate(rows))
        desc = [{"channel": n, "face": f, "x1_m": x, "patch_m": [a, b]} for n, (f, x, a, b) in zip(names, rows)]
        return PressureLayout(mode, names, blocks, desc)
    raise ValueError(f"pressure.mode must be 'shared', 'per_line' or 'space_dependent', got {mode!r}")


# =================================================================================================
# the stage
# =================================================================================================
@dataclass(frozen=True)
class PressureResult:
    """Pressure schedule and how well it explains and produces the desired motion.

    times_s (n_t,); pressures_pa (n_t, n_ch) in Pa; residual (n_t,) = |Q_sd - beta p| / |Q_sd|;
    pressure_residual = sqrt(sum_t |Q_sd - beta p|^2 / sum_t |Q_sd|^2) (ratio of norms over the run);
    residual_rms = RMS over time of residual. Forward check with the pressure alone: forward_times_s
    (n_f,), forward_q (n_f, n_dof), position_error_m (n_f,) = max over nodes of |r - r_desired|,
    pressure_tracking_error_m = its maximum, final_error_m at t = T, max_gradient_error =
    max |r_x - r_x,desired|, |r_y - r_y,desired| over nodes and time (dimensionless). NaN if skipped.
    """

    times_s: NDArray
    channel_names: tuple[str, ...]
    pressures_pa: NDArray
    mode: str
    bounds: dict
    sample_rate_hz: float
    residual: NDArray
    pressure_residual: float
    residual_rms: float
    free_pressures_pa: NDArray  # (n_t, n_ch) unbounded least-squares solution
    layout: list = field(default_factory=list)
    weighting: str = "euclidean"  # the least-squares norm: euclidean (Eq. 29) or compliance
    forward_times_s: NDArray | None = None
    forward_q: NDArray | None = None
    position_error_m: NDArray | None = None
    pressure_tracking_error_m: float = math.nan
    final_error_m: float = math.nan
    max_gradient_error: float = math.nan
    forward_message: str = ""

    @property
    def max_pressure_pa(self) -> float:
        return float(np.max(np.abs(self.pressures_pa))) if self.pressures_pa.size else 0.0


def forward_pressure_only(
    model: BeamModel,
    layout: PressureLayout,
    support_dofs: NDArray,
    times_s: NDArray,
    pressures_pa: NDArray,
    q0: NDArray,
    v0: NDArray,
    dt_s: float,
    gravity: bool = True,
    damping: bool = True,
    rho_inf: float = 0.5,
    progress: Callable[[float], None] | None = None,
):
    """Simulate the body driven by the pressure schedule alone (and held at its supports).

    The pressure is interpolated linearly in time; the pressure force is the follower load
    sum p_ch(t) K_ch q (pipeline.integrate, compiled). Returns a DynamicSolution on t0 + k dt.
    """
    t0 = float(times_s[0])
    duration = float(times_s[-1] - t0)
    n_steps = max(1, int(round(duration / dt_s)))
    loads = Loads(pressure_times_s=np.asarray(times_s, float) - t0, pressures_pa=pressures_pa,
                  chamber_blocks=layout.element_blocks)
    return integrate(
        model, q0, v0, n_steps * (duration / n_steps), duration / n_steps, support_dofs, loads=loads,
        damping=damping, gravity=gravity, scheme=GeneralizedAlpha(rho_inf=rho_inf), progress=progress,
    )


def pressure_stage(
    model: BeamModel,
    support_dofs: ArrayLike,
    actuation: ActuationForces,
    section: Any,
    recorder=NULL_RECORDER,
    progress: Callable[[str, float], None] | None = None,
    *,
    forward_dt_s: float | None = None,
    gravity: bool = True,
    damping: bool = True,
    rho_inf: float = 0.5,
) -> PressureResult:
    """Pressures that reproduce the generalized actuation forces (Eq. 19-32), and their forward check.

    section: any object with the PressureSection fields (mode, chambers, points, min_pa, max_pa,
    max_rate_pa_s, forward_check). progress(stage, fraction), as in pipeline.run, is called during
    the forward check with stage "pressure". forward_dt_s: step of the pressure-only forward simulation
    (default: the run's duration / 200, or ``section.forward_dt_s`` if present). gravity/damping:
    as in the inverse dynamics (the model's gravity vector is used when gravity is on).
    """
    mesh = model.mesh
    with recorder.stage("pressure"):
        support = np.asarray(support_dofs, dtype=int)
        layout = build_layout(mesh, section)
        times = np.asarray(actuation.times_s, float)
        q = np.asarray(actuation.q, float)
        if q.shape != (len(times), mesh.n_dof) or actuation.actuation.shape != q.shape:
            raise ValueError(
                f"actuation forces do not match the body: q {q.shape}, Q_ca {actuation.actuation.shape}, "
                f"expected ({len(times)}, {mesh.n_dof}); run the inverse dynamics with the same mesh"
            )
        free = free_dofs(mesh.n_dof, support)
        force = np.asarray(actuation.actuation, float)[:, free]  # Q_sd (n_t, n_d), Eq. 19
        beta = layout.columns(q)[:, free, :]  # (n_t, n_d, n_ch)
        min_pa, max_pa = _field(section, "min_pa"), _field(section, "max_pa")
        rate = _field(section, "max_rate_pa_s")
        if min_pa is not None and max_pa is not None and not float(max_pa) >= float(min_pa):
            raise ValueError(f"pressure.max_pa ({max_pa}) must be >= pressure.min_pa ({min_pa})")
        if rate is not None and not float(rate) > 0:
            raise ValueError(f"pressure.max_rate_pa_s must be positive, got {rate}")
        weighting = _field(section, "weighting", "euclidean")
        if weighting not in ("euclidean", "compliance"):
            raise ValueError(f"pressure.weighting must be 'euclidean' or 'compliance', got {weighting!r}")
        A, b = beta, force
        if weighting == "compliance":
            W = compliance_weighting(model, q, free)
            A, b = W @ beta, np.einsum("tpd,td->tp", W, force)
        p_free = least_squares_pressures(A, b)
        if min_pa is None and max_pa is None and rate is None:
            p = p_free
        else:
            p = bounded_pressures(A, b, times, min_pa, max_pa, rate, free_solution=p_free)
        # the residual in the norm of the fit: the force (euclidean) or the displacement (compliance)
        residual, unexplained = relative_residual(A, p, b)
        total = float(np.sum(b**2))
        overall = math.sqrt(float(np.sum(unexplained**2)) / total) if total > 0 else 0.0
        dts = np.diff(times)
        rate_hz = float(1.0 / np.median(dts)) if len(dts) else 0.0
        recorder.series("pressure/channels", times, p, list(layout.channel_names))
        recorder.series("pressure/residual", times, residual, ["residual"])
        recorder.values("pressure/layout", {"mode": layout.mode, "channels": list(layout.channel_names),
                                            "layout": layout.description})

        fwd: dict[str, Any] = {}
        if bool(_field(section, "forward_check", True)) and len(times) > 1:
            dt = forward_dt_s or _field(section, "forward_dt_s") or (times[-1] - times[0]) / DEFAULT_FORWARD_STEPS
            duration = float(times[-1] - times[0])
            tick = None if progress is None else (lambda t: progress("pressure", min(1.0, t / duration)))
            try:
                sol = forward_pressure_only(
                    model, layout, support, times, p, q[0], np.asarray(actuation.qdot[0], float), float(dt),
                    gravity=gravity, damping=damping, rho_inf=rho_inf, progress=tick,
                )
                t_f = times[0] + sol.t
                desired = interpolate_rows(times, q, t_f)
                pos_err, grad_err = (e.max(axis=1) for e in node_errors(mesh.n_nodes, sol.q, desired))
                fwd = dict(
                    forward_times_s=t_f, forward_q=sol.q, position_error_m=pos_err,
                    pressure_tracking_error_m=float(pos_err.max()), final_error_m=float(pos_err[-1]),
                    max_gradient_error=float(grad_err.max()),
                )
                recorder.series("pressure/tracking_error_m", t_f, pos_err, ["max_node_position_error_m"])
            except ConvergenceError as exc:
                fwd = dict(forward_message=f"the pressure-only forward simulation failed: {exc}")
                recorder.text("pressure/forward", fwd["forward_message"], level="warning")
        result = PressureResult(
            times_s=times, channel_names=layout.channel_names, pressures_pa=p, mode=layout.mode,
            bounds={"min_pa": min_pa, "max_pa": max_pa, "max_rate_pa_s": rate}, sample_rate_hz=rate_hz,
            residual=residual, pressure_residual=overall, residual_rms=float(np.sqrt(np.mean(residual**2))),
            free_pressures_pa=p_free, layout=layout.description, weighting=weighting, **fwd,
        )
        recorder.values("pressure/summary", pressure_summary(result))
    return result


# =================================================================================================
# outputs
# =================================================================================================
def pressure_summary(result: PressureResult) -> dict:
    """The figures that go into summary.json (JSON-able; NaN becomes None)."""

    def num(x: float) -> float | None:
        return None if x is None or not math.isfinite(x) else float(x)

    p = result.pressures_pa
    return {
        "max_pressure_pa": num(result.max_pressure_pa),
        "min_pressure_pa": num(float(p.min())) if p.size else None,
        "pressure_residual": num(result.pressure_residual),
        "pressure_residual_rms": num(result.residual_rms),
        "pressure_tracking_error_m": num(result.pressure_tracking_error_m),
        "pressure_final_error_m": num(result.final_error_m),
        "pressure_gradient_error": num(result.max_gradient_error),
        "pressure_mode": result.mode,
        "pressure_weighting": result.weighting,
        "pressure_channels": list(result.channel_names),
    }


def pressure_csv_text(result: PressureResult) -> str:
    """CSV with header ``time_s,<channel>_pa,...`` and one row per time sample."""
    header = ",".join(["time_s"] + [f"{name}_pa" for name in result.channel_names])
    data = np.column_stack([result.times_s, result.pressures_pa])
    rows = [",".join(f"{v:.10g}" for v in row) for row in data]
    return "\n".join([header] + rows) + "\n"


def write_pressure_outputs(result: PressureResult, out_dir: Path, figures: str = "png") -> dict:
    """Write pressure.csv, pressure.json and the figures ("png", "svg", "pdf" or "none") into out_dir
    (atomically); return the summary figures."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic.write_text(out / "pressure.csv", pressure_csv_text(result))
    summary = pressure_summary(result)
    meta = {
        "channels": list(result.channel_names),
        "units": "Pa",
        "time_units": "s",
        "mode": result.mode,
        "weighting": result.weighting,
        "bounds": result.bounds,
        "sample_rate_hz": result.sample_rate_hz,
        "n_samples": int(len(result.times_s)),
        "layout": result.layout,
        "residual_definition": "|Q_sd - beta p| / |Q_sd| per sample (weighting compliance: |S K^-1 (Q_sd - beta p)| / |S K^-1 Q_sd|); pressure_residual = ratio of norms over the run",
        "sign_convention": "chambers: p > 0 inflates the cavity; face patches: p > 0 pushes into the body",
        "forward_message": result.forward_message,
        **summary,
    }
    atomic.write_text(out / "pressure.json", json.dumps(meta, indent=2) + "\n")
    files = ["pressure.csv", "pressure.json"]
    if figures != "none":
        from . import figures as fg

        with fg.FigureWriter(out, figures) as writer:
            made = [
                writer.save(fg.pressure_schedule(result.times_s, result.pressures_pa, result.channel_names,
                                                 result.bounds, result.mode), "pressure"),
                writer.save(fg.series_plot(result.times_s, result.residual, "|Q_sd - beta p| / |Q_sd| (-)",
                                           "Share of the generalized force left unexplained "
                                           f"(run: {result.pressure_residual:.3g})"), "pressure_residual"),
            ]
            if result.position_error_m is not None:
                made.append(writer.save(fg.series_plot(result.forward_times_s, result.position_error_m,
                                                       "max node position error (mm)",
                                                       "Forward simulation with the pressure alone vs the desired "
                                                       "motion", scale=1e3), "pressure_tracking"))
        files += [f.name for f in made]
    summary["pressure_files"] = files
    return summary
