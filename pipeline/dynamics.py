"""Inverse dynamics with rheonomic constraints (paper Eq. 5-7, 19) and the forward check.

Notation (ancf-reference.md section 7): M q'' = Q_e(q, q') - C_q^T lambda, Q_e = Q_k + Q_v + Q_g.
The supports C_m (multipliers lambda_m) and the driving constraints C_s = q[c] - f(t)
(multipliers lambda_s) are coordinate constraints, so C_q is a selection and Q_d = f''.

* Fully constrained (n_c + n_m = n_dof): q, q', q'' are f, f', f''; lambda = Q_e - M q'' (the first
  block row of Eq. 7 with C_q = I), for every time sample in a few batched array calls.
* Partially constrained: coordinate partitioning q = [q_d; q_i] with q_d = f(t) (and the supports),
  M_ii q_i'' = Q_i(q, q') - M_id f''(t), integrated by generalized-alpha (Arnold & Bruls form) with
  a modified Newton method (the Newton matrix is kept across steps while it converges fast). The
  step loop runs compiled (ancf/compiled.py reduced_alpha_steps), back in Python only to rebuild the
  Newton matrix; the output samples between steps come from quintic Hermite interpolation of
  (q_i, q_i', q_i''), one compiled pass.
  Then lambda_d = Q_d - M_dd f'' - M_di q_i'' at every output time, batched.

Actuation: Q_ca = -C_sq^T lambda_s (the generalized force that must be applied: M q'' = Q_e + Q_ca);
Q_sd = B_di^T Q_ca (Eq. 19) are its components on the non-support dofs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from .ancf import ConvergenceError, GeneralizedAlpha, free_dofs, integrate
from .ancf import compiled
from .ancf.forces import (
    BeamModel,
    damping_matrix,
    damping_stiffness,
    elastic_tangent,
    inertia_forces,
    internal_forces,
)
from .artifacts import ActuationForces
from .record import NULL_RECORDER
from .trajectory import Constraints

@dataclass(frozen=True)
class InverseOptions:
    """time_step_s: step of the partially constrained integration and the forward check."""

    time_step_s: float = 1e-4
    rho_inf: float = 0.5
    newton_tolerance: float = 1e-10
    max_iterations: int = 30
    damping: bool = True


def applied_forces_batch(model: BeamModel, q: NDArray, qdot: NDArray | None = None) -> NDArray:
    """Q_e = Q_k + Q_v + Q_g at configurations (n_t, n_dof) -> (n_t, n_dof) (no Q_v if qdot is None)."""
    q = np.atleast_2d(q)
    Q = internal_forces(model, q, None if qdot is None else np.atleast_2d(qdot))  # one pass for Q_k + Q_v
    Q += model.gravity_force
    return Q


# --- shared helpers -------------------------------------------------------------------------------
def interpolate_rows(times_s: NDArray, values: NDArray, t) -> NDArray:
    """Piecewise-linear interpolation of rows (n_t, m) at times t (n,) -> (n, m), held at the ends."""
    t = np.clip(np.atleast_1d(np.asarray(t, float)), times_s[0], times_s[-1])
    k = np.clip(np.searchsorted(times_s, t, side="right") - 1, 0, len(times_s) - 2)
    span = times_s[k + 1] - times_s[k]
    a = np.where(span > 0, (t - times_s[k]) / np.where(span > 0, span, 1.0), 0.0)
    return values[k] * (1 - a)[:, None] + values[k + 1] * a[:, None]


def node_errors(n_nodes: int, q: NDArray, q_desired: NDArray) -> tuple[NDArray, NDArray]:
    """Per sample and node: |r - r_d| (m) and max(|r_x - r_x,d|, |r_y - r_y,d|); (n, n_nodes) each."""
    norms = np.linalg.norm((q - q_desired).reshape(len(q), n_nodes, 3, 2), axis=-1)  # [r, r_x, r_y]
    return norms[..., 0], norms[..., 1:].max(axis=-1)


def prescribed_state(constraints: Constraints, times_s: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """q, q', q'' (n_t, n_dof) with the constrained dofs from f and the rest at the initial state."""
    return _prescribed_state(constraints, times_s)[:3]


def _columns(dofs: NDArray):
    """Column index for (n_t, n_dof) arrays: a sorted run of dofs (the usual case, every dof but the
    clamped root) as a slice (a view, no scatter/gather copy), anything else as the index array."""
    d = np.asarray(dofs, dtype=int)
    if d.size and d[-1] - d[0] + 1 == d.size and np.array_equal(d, np.arange(d[0], d[-1] + 1)):
        return slice(int(d[0]), int(d[-1]) + 1)
    return d


def _prescribed_state(constraints: Constraints, times_s: NDArray):
    """prescribed_state and f (n_t, n_c) itself (so that the constraint residual needs no second f)."""
    f, fd, fdd = constraints.evaluate(times_s)
    n_t = len(times_s)
    q0 = np.asarray(constraints.initial_q, dtype=float)
    cols = _columns(constraints.dofs)
    dtypes = [np.result_type(q0, g) for g in (f, fd, fdd)]
    if all(d == np.float64 for d in dtypes):
        q, qd, qdd = np.empty((n_t, q0.size)), np.empty((n_t, q0.size)), np.empty((n_t, q0.size))
        fs = [np.ascontiguousarray(g, dtype=float).reshape(n_t, len(constraints.dofs)) for g in (f, fd, fdd)]
        compiled.prescribed_rows_into(np.ascontiguousarray(q0, dtype=float),
                                      np.ascontiguousarray(constraints.dofs, dtype=np.int64), *fs, q, qd, qdd)
        return q, qd, qdd, f
    q = np.empty((n_t, q0.size), dtype=dtypes[0])
    q[:] = q0
    qd = np.zeros(q.shape, dtype=dtypes[1])
    qdd = np.zeros(q.shape, dtype=dtypes[2])
    q[:, cols], qd[:, cols], qdd[:, cols] = f, fd, fdd
    return q, qd, qdd, f


def _lu_solve(lu_piv: tuple[NDArray, NDArray], b: NDArray) -> NDArray:
    """sla.lu_solve(lu_piv, b) without its wrapper: the same LAPACK getrs call (~15 us less per call)."""
    lu, piv = lu_piv
    x, info = sla.lapack.dgetrs(lu, piv, b)
    if info:
        raise ValueError(f"illegal value in argument {-info} of the LAPACK getrs call")
    return x


def _hermite5(t0, t1, y0, v0, a0, y1, v1, a1, t):
    """Quintic Hermite interpolation on [t0, t1] (arrays (n, m)), value and two derivatives."""
    h = (t1 - t0)[:, None]
    s = ((t - t0) / (t1 - t0))[:, None]
    s2, s3, s4, s5 = s * s, s**3, s**4, s**5
    H0 = 1 - 10 * s3 + 15 * s4 - 6 * s5
    H1 = s - 6 * s3 + 8 * s4 - 3 * s5
    H2 = 0.5 * (s2 - 3 * s3 + 3 * s4 - s5)
    H5 = 10 * s3 - 15 * s4 + 6 * s5
    H4 = -4 * s3 + 7 * s4 - 3 * s5
    H3 = 0.5 * (s3 - 2 * s4 + s5)
    dH0 = (-30 * s2 + 60 * s3 - 30 * s4) / h
    dH1 = (1 - 18 * s2 + 32 * s3 - 15 * s4)
    dH2 = 0.5 * (2 * s - 9 * s2 + 12 * s3 - 5 * s4) * h
    dH5 = -dH0
    dH4 = (-12 * s2 + 28 * s3 - 15 * s4)
    dH3 = 0.5 * (3 * s2 - 8 * s3 + 5 * s4) * h
    ddH0 = (-60 * s + 180 * s2 - 120 * s3) / h**2
    ddH1 = (-36 * s + 96 * s2 - 60 * s3) / h
    ddH2 = 0.5 * (2 - 18 * s + 36 * s2 - 20 * s3)
    ddH5 = -ddH0
    ddH4 = (-24 * s + 84 * s2 - 60 * s3) / h
    ddH3 = 0.5 * (6 * s - 24 * s2 + 20 * s3)
    y = H0 * y0 + H1 * h * v0 + H2 * h * h * a0 + H5 * y1 + H4 * h * v1 + H3 * h * h * a1
    v = dH0 * y0 + dH1 * v0 + dH2 * a0 + dH5 * y1 + dH4 * v1 + dH3 * a1
    a = ddH0 * y0 + ddH1 * v0 + ddH2 * a0 + ddH5 * y1 + ddH4 * v1 + ddH3 * a1
    return y, v, a


# --- partially constrained: reduced generalized-alpha ---------------------------------------------
@dataclass(frozen=True)
class ReducedSolution:
    t: NDArray  # (n_steps+1,)
    q: NDArray  # (n_steps+1, n_dof) full coordinates
    qdot: NDArray
    qddot: NDArray
    newton_iterations: int
    matrix_updates: int


def integrate_reduced(
    model: BeamModel,
    constraints: Constraints,
    support_dofs: NDArray,
    t_end: float,
    options: InverseOptions,
    progress: Callable[[float], None] | None = None,
) -> ReducedSolution:
    """Integrate M_ii q_i'' = Q_i - M_id f'' (coordinate partitioning) on a uniform grid."""
    n_dof = model.n_dof
    c = constraints.dofs
    free = free_dofs(n_dof, c, support_dofs)
    n_steps = max(1, int(np.ceil(t_end / options.time_step_s - 1e-9)))
    dt = t_end / n_steps
    grid = np.arange(n_steps + 1) * dt
    M = model.mass_matrix
    M_ii = M[np.ix_(free, free)]
    M_ic = M[np.ix_(free, c)]
    scheme = GeneralizedAlpha(options.rho_inf)
    dq_da, dv_da = scheme.newton_factors(dt)
    f_all, fd_all, fdd_all = constraints.evaluate(grid)

    q2 = np.array(constraints.initial_q, dtype=float).reshape(1, n_dof)  # the compiled loop writes rows
    qd2 = np.zeros((1, n_dof))
    q_full, qd_full = q2[0], qd2[0]  # views: the Newton matrix is built at the loop's last iterate
    qd_full[c] = fd_all[0]
    x, v = q_full[free].copy(), np.zeros(len(free))

    def residual(k, x_, v_, acc_):
        q_full[c], qd_full[c] = f_all[k], fd_all[k]
        q_full[free], qd_full[free] = x_, v_
        Q = applied_forces_batch(model, q_full[None], qd_full[None] if options.damping else None)[0]
        return M_ii @ acc_ + M_ic @ fdd_all[k] - Q[free]

    def newton_matrix():
        K = np.asarray(elastic_tangent(model, q_full, sparse=False))
        A = M_ii + dq_da * K[np.ix_(free, free)]
        if options.damping:
            Ks = np.asarray(damping_stiffness(model, q_full, qd_full, sparse=False))
            Cd = np.asarray(damping_matrix(model, q_full, sparse=False))
            A = A + dq_da * Ks[np.ix_(free, free)] + dv_da * Cd[np.ix_(free, free)]
        return sla.lu_factor(A, check_finite=False)

    acc = np.linalg.solve(M_ii, -residual(0, x, v, np.zeros(len(free))))
    scale = max(1.0, np.linalg.norm(x))
    if model.fused_layout is not None:
        X, V, A_, total, updates = _reduced_steps_compiled(
            model, options, scheme, free, c, grid, f_all, fd_all, fdd_all, M_ii, M_ic, x, v, acc, scale,
            q2, qd2, newton_matrix, progress)
    else:
        X, V, A_, total, updates = _reduced_steps_python(
            options, scheme, grid, x, v, acc, scale, residual, newton_matrix, progress)
    q, qd, qdd = prescribed_state(constraints, grid)
    q[:, free], qd[:, free], qdd[:, free] = X, V, A_
    return ReducedSolution(grid, q, qd, qdd, total, updates)


def _not_converged(t: float, options: InverseOptions) -> ConvergenceError:
    return ConvergenceError(
        f"partially constrained step at t = {t:.6g} s did not converge in {options.max_iterations} "
        "Newton iterations; reduce solver.time_step_s"
    )


def _reduced_steps_python(options, scheme, grid, x, v, acc, scale, residual, newton_matrix, progress):
    """The modified-Newton step loop in Python (models whose quadrature the compiled kernel does not take).

    Returns X, V, A (n_steps + 1, n_free), Newton iterations, Newton matrix updates.
    """
    dt = grid[1] - grid[0]
    dq_da, _ = scheme.newton_factors(dt)
    a = acc.copy()
    X, V, A_ = [x.copy()], [v.copy()], [acc.copy()]
    lu, updates, total = None, 0, 0
    for k in range(1, len(grid)):
        acc_new = acc.copy()
        converged, fresh, prev = False, False, np.inf
        for it in range(options.max_iterations):
            x_new, v_new, _ = scheme.step(x, v, a, acc, acc_new, dt)
            r = residual(k, x_new, v_new, acc_new)
            if lu is None:
                lu, fresh, updates = newton_matrix(), True, updates + 1
            da = -_lu_solve(lu, r)
            step = np.linalg.norm(da) * dq_da
            total += 1
            if not fresh and it >= 2 and step > 0.5 * prev:
                lu, fresh, updates = newton_matrix(), True, updates + 1  # slow contraction: refresh
                da = -_lu_solve(lu, r)
                step = np.linalg.norm(da) * dq_da
            acc_new = acc_new + da
            prev = step
            if step <= options.newton_tolerance * scale:
                converged = True
                break
        if not converged:
            raise _not_converged(grid[k], options)
        x, v, a = scheme.step(x, v, a, acc, acc_new, dt)
        acc = acc_new
        X.append(x.copy()), V.append(v.copy()), A_.append(acc.copy())
        if progress is not None:
            progress(grid[k])
    return np.array(X), np.array(V), np.array(A_), total, updates


def _reduced_steps_compiled(model, options, scheme, free, c, grid, f_all, fd_all, fdd_all, M_ii, M_ic, x, v, acc,
                            scale, q2, qd2, newton_matrix, progress):
    """The same step loop in one compiled call (compiled.reduced_alpha_steps), back in Python only to
    build and factorize the Newton matrix (and, with a progress callback, every ~1 % of the steps)."""
    n_steps, n = len(grid) - 1, len(free)
    dt = grid[1] - grid[0]
    dq_da, _ = scheme.newton_factors(dt)
    X, V, A_ = np.empty((n_steps + 1, n)), np.empty((n_steps + 1, n)), np.empty((n_steps + 1, n))
    X[0], V[0], A_[0] = x, v, acc
    x, v, acc, a = x.copy(), v.copy(), acc.copy(), acc.copy()
    acc_new, r, da = np.empty(n), np.empty(n), np.empty(n)
    D_all, D_mid, dV_mid, n_x2 = model.fused_layout
    D_all, D_mid, dV_mid = compiled.internal_kernel_operands(model.full.dV, D_all, D_mid, dV_mid, n_x2)
    mat = model.material
    mu, lam = float(mat.viscosity_pa_s), float(mat.bulk_viscosity_pa_s)
    viscous = bool(options.damping and (mu != 0.0 or lam != 0.0))
    Mc_fdd = np.ascontiguousarray(fdd_all @ M_ic.T) if c.size else np.zeros((n_steps + 1, n))
    cons = np.ascontiguousarray(c, dtype=np.int64)
    istate = np.array([1, 0, 0, 0, 0], dtype=np.int64)  # k, iteration, total, fresh, resume
    fstate = np.array([np.inf])
    lu, piv = np.zeros((0, 0)), np.zeros(0, dtype=np.int32)
    updates = 0
    chunk = n_steps if progress is None else max(1, n_steps // 100)
    args_tail = (
        np.ascontiguousarray(free, dtype=np.int64), cons, np.ascontiguousarray(f_all, dtype=float),
        np.ascontiguousarray(fd_all, dtype=float), Mc_fdd, np.ascontiguousarray(M_ii), model.gravity_force[free],
    )
    kernel_args = (model.full.grad, model.full.dV, D_all, D_mid, dV_mid, int(n_x2), mu, lam, viscous,
                   scheme.alpha_m, scheme.alpha_f, scheme.beta, scheme.gamma, dt, dq_da,
                   options.newton_tolerance * scale, int(options.max_iterations), X, V, A_)
    Q2 = np.zeros((1, q2.shape[1]))
    done = 1  # steps up to done - 1 are reported to progress
    while istate[0] <= n_steps:
        k_stop = min(n_steps, int(istate[0]) + chunk - 1)
        status = compiled.reduced_alpha_steps(
            istate, fstate, k_stop, x, v, a, acc, acc_new, r, da, q2, qd2, Q2, *args_tail, lu, piv, *kernel_args)
        if status == compiled.STEPS_NEED_MATRIX:
            lu, piv = newton_matrix()
            lu, piv = np.ascontiguousarray(lu), np.ascontiguousarray(piv)
            updates += 1
        elif status == compiled.STEPS_NOT_CONVERGED:
            raise _not_converged(grid[istate[0]], options)
        if progress is not None:
            for k in range(done, int(istate[0])):
                progress(grid[k])
            done = int(istate[0])
    return X, V, A_, int(istate[2]), updates


def _resample(sol: ReducedSolution, constraints: Constraints, free: NDArray, times_s: NDArray):
    """Full state at output times: prescribed dofs exact, free dofs by quintic Hermite between steps."""
    return _resample_with_f(sol, constraints, free, times_s)[:3]


def _resample_with_f(sol: ReducedSolution, constraints: Constraints, free: NDArray, times_s: NDArray):
    """_resample and f (n_t, n_c) at the output times (for the constraint residual without a second f)."""
    q, qd, qdd, f = _prescribed_state(constraints, times_s)
    t = sol.t
    k = np.clip(np.searchsorted(t, times_s, side="right") - 1, 0, len(t) - 2)
    on_grid = np.abs(t[k] - times_s) <= 1e-12 * max(1.0, t[-1])
    # free columns first on the integration grid (few rows), then one compiled pass over the output times
    X, V, A = (np.ascontiguousarray(a[:, free], dtype=float) for a in (sol.q, sol.qdot, sol.qddot))
    if q.dtype == qd.dtype == qdd.dtype == np.float64:
        compiled.hermite5_into(np.ascontiguousarray(t, dtype=float), X, V, A, np.ascontiguousarray(times_s, dtype=float), k, on_grid,
                               np.ascontiguousarray(free, dtype=np.int64), q, qd, qdd)
    else:
        y, v, a = _hermite5(t[k], t[k + 1], X[k], V[k], A[k], X[k + 1], V[k + 1], A[k + 1], times_s)
        k_on = k[on_grid]
        y[on_grid], v[on_grid], a[on_grid] = X[k_on], V[k_on], A[k_on]
        _set_columns(q, free, y), _set_columns(qd, free, v), _set_columns(qdd, free, a)
    return q, qd, qdd, f


def _set_columns(target: NDArray, cols: NDArray, values: NDArray) -> None:
    """target[:, cols] = values for (n_t, n_dof) arrays; sorted distinct cols take np.place (5x faster
    than the fancy-index scatter: row-major order of the masked entries = the order of values)."""
    cols = np.asarray(cols, dtype=int)
    if cols.size > 1 and np.all(np.diff(cols) > 0) and target.flags.c_contiguous:
        mask = np.zeros(target.shape[1], dtype=bool)
        mask[cols] = True
        np.place(target, np.broadcast_to(mask, target.shape), np.ascontiguousarray(values, dtype=target.dtype))
    else:
        target[:, cols] = values


# --- the inverse solve ----------------------------------------------------------------------------
def inverse_dynamics(
    model: BeamModel,
    constraints: Constraints,
    support_dofs: NDArray,
    times_s: NDArray,
    options: InverseOptions = InverseOptions(),
    recorder=NULL_RECORDER,
    progress: Callable[[float], None] | None = None,
) -> ActuationForces:
    """Multipliers and actuation forces of the driving constraints at the output times (n_t,)."""
    times_s = np.asarray(times_s, dtype=float)
    support_dofs = np.asarray(support_dofs, dtype=int)
    n_dof = model.n_dof
    c = constraints.dofs
    if np.intersect1d(c, support_dofs).size:
        raise ValueError("driving constraints and supports overlap; drop the support dofs from the constraints")
    free = free_dofs(n_dof, c, support_dofs)
    fully = free.size == 0
    f = None
    if fully:
        q, qd, qdd, f = _prescribed_state(constraints, times_s)
    else:
        sol = integrate_reduced(model, constraints, support_dofs, float(times_s[-1]), options, progress)
        q, qd, qdd, f = _resample_with_f(sol, constraints, free, times_s)
        recorder.values("inverse/integration", {
            "steps": len(sol.t) - 1, "time_step_s": float(sol.t[1] - sol.t[0]),
            "newton_iterations": sol.newton_iterations, "newton_matrix_updates": sol.matrix_updates,
        })
    # First block row of Eq. 7: C_q^T lambda = Q_e - M q'' (C_q = selection).
    lam = applied_forces_batch(model, q, qd if options.damping else None)
    # in place: every (n_t, n_dof) temporary costs ~1000 first-touch page faults at 10001 samples
    if lam.dtype == np.float64 and lam.flags.c_contiguous and model.element_mass_matrices is not None:
        compiled.subtract_inertia_into(lam, qdd, model.element_mass_matrices)
    else:
        lam -= inertia_forces(model, qdd)
    cols = _columns(c)
    actuation = np.zeros((len(times_s), n_dof))
    multipliers = lam[:, cols].copy()
    _set_columns(actuation, c, -multipliers)
    if not c.size:
        residual = 0.0
    elif q.dtype == np.float64:  # C_s = q[c] - f(t) with the f just evaluated (Constraints.residual would evaluate it again)
        residual = float(compiled.max_abs_column_difference(q, np.ascontiguousarray(c, dtype=np.int64),
                                                            np.ascontiguousarray(f, dtype=float)))
    else:
        residual = float(np.max(np.abs(q[:, cols] - f)))
    return ActuationForces(
        times_s=times_s, q=q, qdot=qd, qddot=qdd, constrained_dofs=c, support_dofs=support_dofs,
        multipliers=multipliers, support_reactions=lam[:, support_dofs], actuation=actuation,
        fully_constrained=fully, constraint_residual=residual,
    )


def constraint_violations(actuation: ActuationForces, constraints: Constraints) -> dict[str, float]:
    """Max |C|, |C'|, |C''| over the run (zero by construction for coordinate constraints)."""
    f, fd, fdd = constraints.evaluate(actuation.times_s)
    c = constraints.dofs
    if c.size == 0:
        return {"position": 0.0, "velocity": 0.0, "acceleration": 0.0}
    return {
        "position": float(np.max(np.abs(actuation.q[:, c] - f))),
        "velocity": float(np.max(np.abs(actuation.qdot[:, c] - fd))),
        "acceleration": float(np.max(np.abs(actuation.qddot[:, c] - fdd))),
    }


def free_equation_residual(model: BeamModel, actuation: ActuationForces, damping: bool = True) -> float:
    """Relative residual of M_ii q_i'' = Q_i - M_id f'' at the output samples (0 if fully constrained)."""
    free = free_dofs(model.n_dof, actuation.constrained_dofs, actuation.support_dofs)
    if free.size == 0:
        return 0.0
    Q = applied_forces_batch(model, actuation.q, actuation.qdot if damping else None)
    Ma = inertia_forces(model, actuation.qddot)
    r = (Ma - Q)[:, free]
    scale = np.max(np.abs(Ma[:, free])) + np.max(np.abs(Q[:, free])) + 1e-30
    return float(np.max(np.abs(r)) / scale)


def generalized_free_forces(actuation: ActuationForces) -> NDArray:
    """Q_sd = B_di^T Q_ca (Eq. 19): the actuation on the non-support dofs, (n_t, n_dof - n_m)."""
    free = free_dofs(actuation.q.shape[1], actuation.support_dofs)
    return actuation.actuation[:, free]


# --- forward check --------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrackingReport:
    """Forward simulation with only the supports and Q_ca(t) applied, compared with the inverse one.

    times_s: (n_t,) the forward step times; q: (n_t, n_dof) forward coordinates; position_error_m:
    (n_t, n_nodes) |r_fwd - r_inv| at the nodes; gradient_error: (n_t, n_nodes) max of |r_x| and
    |r_y| differences (dimensionless).
    """

    times_s: NDArray
    q: NDArray
    q_inverse: NDArray
    position_error_m: NDArray
    gradient_error: NDArray
    max_tracking_error_m: float
    max_gradient_error: float
    newton_iterations: int


def forward_check(
    model: BeamModel,
    actuation: ActuationForces,
    support_dofs: NDArray,
    options: InverseOptions = InverseOptions(),
    recorder=NULL_RECORDER,
    progress: Callable[[float], None] | None = None,
) -> TrackingReport:
    """Integrate M q'' = Q_e + Q_ca(t) from the inverse solution's initial state (pipeline.ancf.integrate).

    Q_ca(t) is interpolated linearly between the inverse output samples (exact on them: use a
    forward step that is a multiple of the output sample interval).
    """
    t_in = actuation.times_s
    t_end = float(t_in[-1])
    n_steps = max(1, int(np.ceil(t_end / options.time_step_s - 1e-9)))
    dt = t_end / n_steps
    Q_ca = actuation.actuation

    def force_fn(t, q, qdot):
        return interpolate_rows(t_in, Q_ca, t)[0], None

    sol = integrate(
        model, actuation.q[0], actuation.qdot[0], t_end, dt, support_dofs, force_fn=force_fn,
        damping=options.damping, gravity=True, scheme=GeneralizedAlpha(options.rho_inf), progress=progress,
        tol=options.newton_tolerance,
    )
    q_inv = interpolate_rows(t_in, actuation.q, sol.t)
    pos, grad = node_errors(model.mesh.n_nodes, sol.q, q_inv)
    report = TrackingReport(
        times_s=sol.t, q=sol.q, q_inverse=q_inv, position_error_m=pos, gradient_error=grad,
        max_tracking_error_m=float(pos.max()), max_gradient_error=float(grad.max()),
        newton_iterations=sol.newton_iterations,
    )
    return report
