"""Compiled (numba) loops for Q_k, Q_v and M q'' over many configurations at once.

The same integrals as ``forces.element_elastic_forces`` / ``element_damping_forces`` (which stay the
reference, and serve complex steps, tangents, deeper batches and quadrature rules this kernel does
not take), written as loops over samples, elements and quadrature points: F (and Fdot) once per
point of the 5 x 3 rule, the D0 (or plain D) stress at every point, the Poisson part D - D0 only at
the middle points x2 = 0 (which are its 5 x 1 rule), the viscous stress at every point, and one
scatter (benchmarks/bench_forces.py). Element dofs are the contiguous block 6e..6e+11, so no gather
is needed. Threads over samples for large batches.
"""

from __future__ import annotations

import types

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

#: Below this many configurations the serial kernels are used (thread start-up costs more).
PARALLEL_MIN_SAMPLES = 64


def _variant(fn, suffix: str):
    """A copy of fn under another __qualname__. numba names its cache files after the qualname and
    first line and does not key them by the parallel flag, so njit(cache=True) and njit(cache=True,
    parallel=True) of one function share one cache entry: whichever compiled first is loaded for
    both (the threaded kernels silently ran serial). Distinct names give distinct cache files."""
    copy = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + suffix, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = fn.__qualname__ + suffix
    copy.__doc__ = fn.__doc__
    return copy


# --- fused Q_k + Q_v: one deformation gradient per quadrature point -------------------------------
@njit(inline="always")
def _gradient(q, t, b, grad, e, p):
    """F = sum_k e_k g_k^T at one point (4 scalars)."""
    F11 = F12 = F21 = F22 = 0.0
    for k in range(6):
        g0, g1 = grad[e, p, k, 0], grad[e, p, k, 1]
        x, y = q[t, b + 2 * k], q[t, b + 2 * k + 1]
        F11 += x * g0
        F12 += x * g1
        F21 += y * g0
        F22 += y * g1
    return F11, F12, F21, F22


@njit(inline="always")
def _green_voigt(F11, F12, F21, F22):
    """[E11, E22, 2 E12]."""
    return 0.5 * (F11 * F11 + F21 * F21 - 1.0), 0.5 * (F12 * F12 + F22 * F22 - 1.0), F11 * F12 + F21 * F22


@njit(inline="always")
def _viscous(F11, F12, F21, F22, L11, L12, L21, L22, two_mu, lam):
    """J S_v = J [2 mu C^-1 Edot C^-1 + lambda_v tr(C^-1 Edot) C^-1], Voigt (S11, S22, S12)."""
    C11 = F11 * F11 + F21 * F21
    C22 = F12 * F12 + F22 * F22
    C12 = F11 * F12 + F21 * F22
    r = 1.0 / (C11 * C22 - C12 * C12)
    I11, I22, I12 = C22 * r, C11 * r, -C12 * r
    A11 = F11 * L11 + F21 * L21
    A22 = F12 * L12 + F22 * L22
    A12 = 0.5 * (F11 * L12 + F21 * L22 + F12 * L11 + F22 * L21)
    B11 = I11 * A11 + I12 * A12
    B12 = I11 * A12 + I12 * A22
    B21 = I12 * A11 + I22 * A12
    B22 = I12 * A12 + I22 * A22
    V11 = two_mu * (B11 * I11 + B12 * I12)
    V22 = two_mu * (B21 * I12 + B22 * I22)
    V12 = two_mu * (B11 * I12 + B12 * I22)
    if lam != 0.0:
        tr = B11 + B22
        V11 += lam * tr * I11
        V22 += lam * tr * I22
        V12 += lam * tr * I12
    J = F11 * F22 - F12 * F21
    return J * V11, J * V22, J * V12


@njit(inline="always")
def _scatter(out, t, b, grad, e, p, F11, F12, F21, F22, S11, S22, S12):
    """out_k -= (F S) g_k (S already weighted by the volume)."""
    P11 = F11 * S11 + F12 * S12
    P12 = F11 * S12 + F12 * S22
    P21 = F21 * S11 + F22 * S12
    P22 = F21 * S12 + F22 * S22
    for k in range(6):
        g0, g1 = grad[e, p, k, 0], grad[e, p, k, 1]
        out[t, b + 2 * k] -= P11 * g0 + P12 * g1
        out[t, b + 2 * k + 1] -= P21 * g0 + P22 * g1


@njit(inline="always")
def _stress(D, E11, E22, G12):
    """D [E11, E22, 2 E12] for a 3 x 3 Voigt D."""
    return (D[0, 0] * E11 + D[0, 1] * E22 + D[0, 2] * G12,
            D[1, 0] * E11 + D[1, 1] * E22 + D[1, 2] * G12,
            D[2, 0] * E11 + D[2, 1] * E22 + D[2, 2] * G12)


def _internal_kernel_py(q, qd, grad, dV, D_all, D_mid, dV_mid, n_x2, mu, lam, elastic, viscous, out):
    """Q_k (if elastic) + Q_v (if viscous) on the full rule: q, qd, out (n_t, n_dof); grad (e, n_q, 6, 2).

    D_all acts at every point with dV (e, n_q); D_mid (the Poisson part of the split) only at the
    middle point x2 = 0 of every x1 column (index i1 * n_x2 + n_x2 // 2) with weight dV_mid
    (e, n_q // n_x2); zeros: no split. The stresses are summed before the one scatter.
    """
    n_t = q.shape[0]
    n_el, n_q = dV.shape
    n_x1 = n_q // n_x2
    mid = n_x2 // 2
    two_mu = 2.0 * mu
    for t in prange(n_t):
        for e in range(n_el):
            b = 6 * e
            for i1 in range(n_x1):
                for i2 in range(n_x2):
                    p = i1 * n_x2 + i2
                    F11, F12, F21, F22 = _gradient(q, t, b, grad, e, p)
                    S11 = S22 = S12 = E11 = E22 = G12 = 0.0
                    if elastic:
                        E11, E22, G12 = _green_voigt(F11, F12, F21, F22)
                        S11, S22, S12 = _stress(D_all, E11, E22, G12)
                    if viscous:
                        L11, L12, L21, L22 = _gradient(qd, t, b, grad, e, p)
                        V11, V22, V12 = _viscous(F11, F12, F21, F22, L11, L12, L21, L22, two_mu, lam)
                        S11, S22, S12 = S11 + V11, S22 + V22, S12 + V12
                    w = dV[e, p]
                    S11, S22, S12 = w * S11, w * S22, w * S12
                    if elastic and i2 == mid:
                        wm = dV_mid[e, i1]
                        P11, P22, P12 = _stress(D_mid, E11, E22, G12)
                        S11, S22, S12 = S11 + wm * P11, S22 + wm * P22, S12 + wm * P12
                    _scatter(out, t, b, grad, e, p, F11, F12, F21, F22, S11, S22, S12)


# fastmath "contract" only (fused multiply-adds, 1.2x): on states with det F > 0.4 the results stay
# within 1e-15 relative of the einsum reference; full fastmath (reassociation) loses digits in the
# Green strain (F^T F - I) / 2 and is not used.
_internal_serial = njit(cache=True, fastmath={"contract"})(_internal_kernel_py)
_internal_parallel = njit(cache=True, fastmath={"contract"}, parallel=True)(_variant(_internal_kernel_py, "_parallel"))


def internal_forces_batch(
    q: NDArray, qdot: NDArray | None, grad: NDArray, dV: NDArray, D_all: NDArray | None,
    D_mid: NDArray | None, dV_mid: NDArray | None, n_x2: int, mu: float, lam: float,
) -> NDArray:
    """Q_k + Q_v (n_t, n_dof) on the full rule in one pass (no Q_k if D_all is None, no Q_v if qdot is None).

    D_mid, dV_mid (e, n_x1): the Poisson part of the split at the middle points x2 = 0 (None: no split).
    """
    q = np.ascontiguousarray(q, dtype=float)
    out = np.zeros(q.shape)
    elastic, viscous = D_all is not None, qdot is not None and (mu != 0.0 or lam != 0.0)
    if not (elastic or viscous):
        return out
    n_x1 = dV.shape[1] // n_x2
    D_all = np.zeros((3, 3)) if D_all is None else np.ascontiguousarray(D_all, dtype=float)
    if D_mid is None:
        D_mid, dV_mid = np.zeros((3, 3)), np.zeros((dV.shape[0], n_x1))
    qdot = q if not viscous else np.ascontiguousarray(qdot, dtype=float)  # unread when not viscous
    kernel = _internal_parallel if q.shape[0] >= PARALLEL_MIN_SAMPLES else _internal_serial
    kernel(q, qdot, grad, dV, D_all, np.ascontiguousarray(D_mid, dtype=float), np.ascontiguousarray(dV_mid, dtype=float),
           int(n_x2), float(mu), float(lam), elastic, viscous, out)
    return out


# --- inertia M q'' element by element -------------------------------------------------------------
def _inertia_kernel_py(a, M_el, out):  # a, out: (n_t, n_dof); M_el (e, 12, 12); dofs 6e..6e+11
    n_t = a.shape[0]
    n_el = M_el.shape[0]
    for t in prange(n_t):
        for e in range(n_el):
            b = 6 * e
            for i in range(12):
                s = 0.0
                for j in range(12):
                    s += M_el[e, i, j] * a[t, b + j]
                out[t, b + i] += s


_inertia_serial = njit(cache=True)(_inertia_kernel_py)
_inertia_parallel = njit(cache=True, parallel=True)(_variant(_inertia_kernel_py, "_parallel"))


def inertia_forces_batch(qddot: NDArray, element_mass_matrices: NDArray) -> NDArray:
    """M q'' (n_t, n_dof) from the element mass matrices (e, 12, 12), cost linear in n_el."""
    a = np.ascontiguousarray(qddot, dtype=float)
    out = np.zeros(a.shape)
    kernel = _inertia_parallel if a.shape[0] >= PARALLEL_MIN_SAMPLES else _inertia_serial
    kernel(a, np.ascontiguousarray(element_mass_matrices, dtype=float), out)
    return out


# --- partially constrained inverse: the reduced generalized-alpha step loop -----------------------
def internal_kernel_operands(dV: NDArray, D_all: NDArray, D_mid: NDArray | None, dV_mid: NDArray | None, n_x2: int):
    """(D_all, D_mid, dV_mid) as the kernel takes them (zeros for no Poisson split), as internal_forces_batch."""
    n_x1 = dV.shape[1] // n_x2
    if D_mid is None:
        D_mid, dV_mid = np.zeros((3, 3)), np.zeros((dV.shape[0], n_x1))
    return (np.ascontiguousarray(D_all, dtype=float), np.ascontiguousarray(D_mid, dtype=float),
            np.ascontiguousarray(dV_mid, dtype=float))


@njit(cache=True)
def lu_solve_into(lu, piv, b, out):
    """out = A^-1 b from the LAPACK getrf factors of A (scipy.linalg.lu_factor: piv 0-based)."""
    n = b.shape[0]
    for i in range(n):
        out[i] = b[i]
    for i in range(n):
        p = piv[i]
        if p != i:
            out[i], out[p] = out[p], out[i]
    for i in range(n):  # L y = P b, unit lower triangle
        s = out[i]
        for j in range(i):
            s -= lu[i, j] * out[j]
        out[i] = s
    for i in range(n - 1, -1, -1):  # U x = y
        s = out[i]
        for j in range(i + 1, n):
            s -= lu[i, j] * out[j]
        out[i] = s / lu[i, i]


@njit(inline="always")
def _newton_correction(lu, piv, r, da, dq_da):
    """da = -A^-1 r from the stored LU factors; returns the position-level size |da| dq/dq''."""
    lu_solve_into(lu, piv, r, da)
    s = 0.0
    for j in range(da.shape[0]):
        da[j] = -da[j]
        s += da[j] * da[j]
    return np.sqrt(s) * dq_da


#: reduced_alpha_steps results
STEPS_DONE, STEPS_NEED_MATRIX, STEPS_NOT_CONVERGED = 0, 1, 2


@njit(cache=True, fastmath={"contract"})
def reduced_alpha_steps(
    istate, fstate, k_stop, x, v, a, acc, acc_new, r, da, q2, qd2, Q2, free, cons, f_all, fd_all,
    Mc_fdd, M_ii, g_free, lu, piv, grad, dV, D_all, D_mid, dV_mid, n_x2, mu, lam, viscous,
    alpha_m, alpha_f, beta, gamma, dt, dq_da, tol_abs, max_iterations, X, V, ACC,
):
    """Modified-Newton generalized-alpha steps k = istate[0] .. k_stop of M_ii q_i'' = Q_i - M_ic f''.

    The same iteration as the Python loop it replaces (dynamics.integrate_reduced): predictor of
    (x, v) from the trial acceleration acc_new, residual r = M_ii acc_new + M_ic f''_k - Q_i - Q_g,i,
    correction da = -A^-1 r with the stored LU factors of the Newton matrix A. Returns
    STEPS_NEED_MATRIX when A must be built (no factors yet, or slow contraction: step > 0.5 * previous
    from the third iteration on, once per time step) at the state left in q2, qd2 (1, n_dof); the
    caller factorizes and calls again, which resumes at the same iteration. State between calls:
    istate = [k, iteration, total iterations, fresh (A built in this step), resume (0: no, 1: first
    A, 2: refresh)], fstate = [previous step norm]; x, v, a, acc, acc_new, r in place. Converged
    steps go to X, V, ACC[k] (n_steps + 1, n_free). STEPS_NOT_CONVERGED leaves istate[0] at the step.
    """
    n = x.shape[0]
    n_c = cons.shape[0]
    am, af = alpha_m, alpha_f
    k = istate[0]
    while k <= k_stop:
        resume = istate[4]
        if resume == 0:  # a new step: start from the last acceleration
            for j in range(n):
                acc_new[j] = acc[j]
            istate[1] = 0
            istate[3] = 0
            fstate[0] = np.inf
        converged = False
        while istate[1] < max_iterations:
            if resume != 0:  # the caller has just factorized A at this iterate
                step = _newton_correction(lu, piv, r, da, dq_da)
                if resume == 1:
                    istate[2] += 1
                istate[3] = 1
                istate[4] = 0
                resume = 0
            else:
                for j in range(n):  # GeneralizedAlpha.step, trial state
                    an = ((1.0 - af) * acc_new[j] + af * acc[j] - am * a[j]) / (1.0 - am)
                    q2[0, free[j]] = x[j] + dt * v[j] + dt * dt * ((0.5 - beta) * a[j] + beta * an)
                    qd2[0, free[j]] = v[j] + dt * ((1.0 - gamma) * a[j] + gamma * an)
                for i in range(n_c):
                    q2[0, cons[i]] = f_all[k, i]
                    qd2[0, cons[i]] = fd_all[k, i]
                Q2[0, :] = 0.0
                _internal_serial(q2, qd2, grad, dV, D_all, D_mid, dV_mid, n_x2, mu, lam, True, viscous, Q2)
                for j in range(n):
                    s = 0.0
                    for l in range(n):
                        s += M_ii[j, l] * acc_new[l]
                    r[j] = (s + Mc_fdd[k, j]) - (Q2[0, free[j]] + g_free[j])
                if lu.shape[0] != n:  # no factors yet
                    istate[0] = k
                    istate[4] = 1
                    return STEPS_NEED_MATRIX
                step = _newton_correction(lu, piv, r, da, dq_da)
                istate[2] += 1
                if istate[3] == 0 and istate[1] >= 2 and step > 0.5 * fstate[0]:  # slow contraction
                    istate[0] = k
                    istate[4] = 2
                    return STEPS_NEED_MATRIX
            for j in range(n):
                acc_new[j] += da[j]
            fstate[0] = step
            if step <= tol_abs:
                converged = True
                break
            istate[1] += 1
        if not converged:
            istate[0] = k
            return STEPS_NOT_CONVERGED
        for j in range(n):  # GeneralizedAlpha.step with the converged acceleration
            an = ((1.0 - af) * acc_new[j] + af * acc[j] - am * a[j]) / (1.0 - am)
            x[j] = x[j] + dt * v[j] + dt * dt * ((0.5 - beta) * a[j] + beta * an)
            v[j] = v[j] + dt * ((1.0 - gamma) * a[j] + gamma * an)
            a[j] = an
            acc[j] = acc_new[j]
            X[k, j], V[k, j], ACC[k, j] = x[j], v[j], acc[j]
        k += 1
    istate[0] = k
    return STEPS_DONE


# --- quintic Hermite resampling -------------------------------------------------------------------
@njit(cache=True, fastmath={"contract"})
def hermite5_into(t, X, V, A, times, k, on_grid, cols, q, qd, qdd):
    """q, qd, qdd[i, cols] from the quintic Hermite of (X, V, A) (n_steps + 1, m) on [t[k_i], t[k_i + 1]]
    at times[i] (values of the grid row k_i where on_grid[i]); the same basis as dynamics._hermite5."""
    m = cols.shape[0]
    for i in range(times.shape[0]):
        kk = k[i]
        if on_grid[i]:
            for j in range(m):
                c = cols[j]
                q[i, c], qd[i, c], qdd[i, c] = X[kk, j], V[kk, j], A[kk, j]
            continue
        h = t[kk + 1] - t[kk]
        s = (times[i] - t[kk]) / h
        s2 = s * s
        s3, s4, s5 = s ** 3, s ** 4, s ** 5
        H0 = 1 - 10 * s3 + 15 * s4 - 6 * s5
        H1 = (s - 6 * s3 + 8 * s4 - 3 * s5) * h
        H2 = 0.5 * (s2 - 3 * s3 + 3 * s4 - s5) * h * h
        H5 = 10 * s3 - 15 * s4 + 6 * s5
        H4 = (-4 * s3 + 7 * s4 - 3 * s5) * h
        H3 = 0.5 * (s3 - 2 * s4 + s5) * h * h
        dH0 = (-30 * s2 + 60 * s3 - 30 * s4) / h
        dH1 = 1 - 18 * s2 + 32 * s3 - 15 * s4
        dH2 = 0.5 * (2 * s - 9 * s2 + 12 * s3 - 5 * s4) * h
        dH5 = -dH0
        dH4 = -12 * s2 + 28 * s3 - 15 * s4
        dH3 = 0.5 * (3 * s2 - 8 * s3 + 5 * s4) * h
        ddH0 = (-60 * s + 180 * s2 - 120 * s3) / (h * h)
        ddH1 = (-36 * s + 96 * s2 - 60 * s3) / h
        ddH2 = 0.5 * (2 - 18 * s + 36 * s2 - 20 * s3)
        ddH5 = -ddH0
        ddH4 = (-24 * s + 84 * s2 - 60 * s3) / h
        ddH3 = 0.5 * (6 * s - 24 * s2 + 20 * s3)
        for j in range(m):
            c = cols[j]
            y0, v0, a0, y1, v1, a1 = X[kk, j], V[kk, j], A[kk, j], X[kk + 1, j], V[kk + 1, j], A[kk + 1, j]
            q[i, c] = H0 * y0 + H1 * v0 + H2 * a0 + H5 * y1 + H4 * v1 + H3 * a1
            qd[i, c] = dH0 * y0 + dH1 * v0 + dH2 * a0 + dH5 * y1 + dH4 * v1 + dH3 * a1
            qdd[i, c] = ddH0 * y0 + ddH1 * v0 + ddH2 * a0 + ddH5 * y1 + ddH4 * v1 + ddH3 * a1


@njit(cache=True)
def prescribed_rows_into(q0, cols, f, fd, fdd, q, qd, qdd):
    """q[i] = q0, qd[i] = qdd[i] = 0, then the columns cols from f, fd, fdd (n_t, n_c): one pass, no
    fancy-index scatter (the inverse solve's prescribed state at every output time)."""
    n_dof = q0.shape[0]
    for i in range(q.shape[0]):
        for j in range(n_dof):
            q[i, j] = q0[j]
            qd[i, j] = 0.0
            qdd[i, j] = 0.0
        for j in range(cols.shape[0]):
            c = cols[j]
            q[i, c], qd[i, c], qdd[i, c] = f[i, j], fd[i, j], fdd[i, j]


def subtract_inertia_into(target: NDArray, qddot: NDArray, element_mass_matrices: NDArray) -> None:
    """target -= M q'' in place (target, qddot (n_t, n_dof) C-contiguous float): the inertia kernel
    with the negated element matrices accumulating into target, no (n_t, n_dof) temporary."""
    if not (target.flags.c_contiguous and target.dtype == np.float64 and target.shape == qddot.shape):
        raise ValueError("subtract_inertia_into needs a C-contiguous float64 target of qddot's shape")
    a = np.ascontiguousarray(qddot, dtype=float)
    kernel = _inertia_parallel if a.shape[0] >= PARALLEL_MIN_SAMPLES else _inertia_serial
    kernel(a, -np.ascontiguousarray(element_mass_matrices, dtype=float), target)


@njit(cache=True)
def max_abs_column_difference(q, cols, f):
    """max |q[:, cols] - f| (0 for no columns) without the gathered temporaries."""
    m = 0.0
    for i in range(q.shape[0]):
        for j in range(cols.shape[0]):
            d = abs(q[i, cols[j]] - f[i, j])
            if d > m or d != d:  # NaN propagates
                m = d
    return m
