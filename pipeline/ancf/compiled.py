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
