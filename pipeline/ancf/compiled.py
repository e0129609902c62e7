"""Compiled (numba) loops for Q_k, Q_v and M q'' over many configurations at once.

The same integrals as ``forces.element_elastic_forces`` / ``element_damping_forces`` (which stay the
reference and are used for complex steps, tangents and deeper batches), written as loops over
samples, elements and quadrature points. ``internal_forces_batch`` is the one-pass kernel behind
``forces.internal_forces`` (and elastic_forces / damping_forces): F (and Fdot) once per point of the
5 x 3 rule, the D0 (or plain D) stress at every point, the Poisson part D - D0 only at the middle
points x2 = 0 (its 5 x 1 rule), the viscous stress at every point, one scatter; about half the
work of the three separate passes (benchmarks/bench_forces.py). Element dofs are the contiguous
block 6e..6e+11, so no gather is needed. Threads over samples for large batches.
"""

from __future__ import annotations

import types

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

#: Below this many configurations the serial kernels are used (thread start-up costs more).
PARALLEL_MIN_SAMPLES = 64


def _elastic_kernel_py(q, grad, dV, D, out):  # q, out: (n_t, n_dof); grad (e, nq, 6, 2); dV (e, nq)
    n_t = q.shape[0]
    n_el, n_q = dV.shape
    for t in prange(n_t):
        for e in range(n_el):
            b = 6 * e
            for p in range(n_q):
                F11 = F12 = F21 = F22 = 0.0
                for k in range(6):
                    g0, g1 = grad[e, p, k, 0], grad[e, p, k, 1]
                    x, y = q[t, b + 2 * k], q[t, b + 2 * k + 1]
                    F11 += x * g0
                    F12 += x * g1
                    F21 += y * g0
                    F22 += y * g1
                E11 = 0.5 * (F11 * F11 + F21 * F21 - 1.0)
                E22 = 0.5 * (F12 * F12 + F22 * F22 - 1.0)
                G12 = F11 * F12 + F21 * F22
                S11 = D[0, 0] * E11 + D[0, 1] * E22 + D[0, 2] * G12
                S22 = D[1, 0] * E11 + D[1, 1] * E22 + D[1, 2] * G12
                S12 = D[2, 0] * E11 + D[2, 1] * E22 + D[2, 2] * G12
                w = dV[e, p]
                P11 = w * (F11 * S11 + F12 * S12)
                P12 = w * (F11 * S12 + F12 * S22)
                P21 = w * (F21 * S11 + F22 * S12)
                P22 = w * (F21 * S12 + F22 * S22)
                for k in range(6):
                    g0, g1 = grad[e, p, k, 0], grad[e, p, k, 1]
                    out[t, b + 2 * k] -= P11 * g0 + P12 * g1
                    out[t, b + 2 * k + 1] -= P21 * g0 + P22 * g1

def _damping_kernel_py(q, qd, grad, dV, mu, lam, out):
    n_t = q.shape[0]
    n_el, n_q = dV.shape
    for t in prange(n_t):
        for e in range(n_el):
            b = 6 * e
            for p in range(n_q):
                F11 = F12 = F21 = F22 = 0.0
                D11 = D12 = D21 = D22 = 0.0
                for k in range(6):
                    g0, g1 = grad[e, p, k, 0], grad[e, p, k, 1]
                    x, y = q[t, b + 2 * k], q[t, b + 2 * k + 1]
                    u, v = qd[t, b + 2 * k], qd[t, b + 2 * k + 1]
                    F11 += x * g0
                    F12 += x * g1
                    F21 += y * g0
                    F22 += y * g1
                    D11 += u * g0
                    D12 += u * g1
                    D21 += v * g0
                    D22 += v * g1
                C11 = F11 * F11 + F21 * F21
                C22 = F12 * F12 + F22 * F22
                C12 = F11 * F12 + F21 * F22
                detC = C11 * C22 - C12 * C12
                I11, I22, I12 = C22 / detC, C11 / detC, -C12 / detC
                J = F11 * F22 - F12 * F21
                A11 = F11 * D11 + F21 * D21
                A22 = F12 * D12 + F22 * D22
                A12 = 0.5 * (F11 * D12 + F21 * D22 + F12 * D11 + F22 * D21)
                B11 = I11 * A11 + I12 * A12
                B12 = I11 * A12 + I12 * A22
                B21 = I12 * A11 + I22 * A12
                B22 = I12 * A12 + I22 * A22
                S11 = 2.0 * mu * (B11 * I11 + B12 * I12)
                S22 = 2.0 * mu * (B21 * I12 + B22 * I22)
                S12 = 2.0 * mu * (B11 * I12 + B12 * I22)
                if lam != 0.0:
                    tr = B11 + B22
                    S11 += lam * tr * I11
                    S22 += lam * tr * I22
                    S12 += lam * tr * I12
                w = dV[e, p] * J
                P11 = w * (F11 * S11 + F12 * S12)
                P12 = w * (F11 * S12 + F12 * S22)
                P21 = w * (F21 * S11 + F22 * S12)
                P22 = w * (F21 * S12 + F22 * S22)
                for k in range(6):
                    g0, g1 = grad[e, p, k, 0], grad[e, p, k, 1]
                    out[t, b + 2 * k] -= P11 * g0 + P12 * g1
                    out[t, b + 2 * k + 1] -= P21 * g0 + P22 * g1


def _variant(fn, suffix: str):
    """A copy of fn under another __qualname__. numba names its cache files after the qualname and
    first line and does not key them by the parallel flag, so njit(cache=True) and njit(cache=True,
    parallel=True) of one function share one cache entry: whichever compiled first is loaded for
    both (the threaded kernels silently ran serial). Distinct names give distinct cache files."""
    copy = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + suffix, fn.__defaults__, fn.__closure__)
    copy.__qualname__ = fn.__qualname__ + suffix
    copy.__doc__ = fn.__doc__
    return copy


_elastic_serial = njit(cache=True)(_elastic_kernel_py)
_damping_serial = njit(cache=True)(_damping_kernel_py)
_elastic_parallel = njit(cache=True, parallel=True)(_variant(_elastic_kernel_py, "_parallel"))
_damping_parallel = njit(cache=True, parallel=True)(_variant(_damping_kernel_py, "_parallel"))


def elastic_forces_batch(q: NDArray, parts) -> NDArray:
    """Q_k for configurations q (n_t, n_dof); parts = ((D, grad, dV), ...) as in BeamModel.elastic_parts."""
    q = np.ascontiguousarray(q, dtype=float)
    out = np.zeros(q.shape)
    kernel = _elastic_parallel if q.shape[0] >= PARALLEL_MIN_SAMPLES else _elastic_serial
    for D, grad, dV in parts:
        kernel(q, grad, dV, D, out)
    return out


def damping_forces_batch(q: NDArray, qdot: NDArray, grad: NDArray, dV: NDArray, mu: float, lam: float) -> NDArray:
    """Q_v for configurations and velocities (n_t, n_dof) with the full-rule quadrature data."""
    q = np.ascontiguousarray(q, dtype=float)
    qdot = np.ascontiguousarray(qdot, dtype=float)
    out = np.zeros(q.shape)
    kernel = _damping_parallel if q.shape[0] >= PARALLEL_MIN_SAMPLES else _damping_serial
    kernel(q, qdot, grad, dV, float(mu), float(lam), out)
    return out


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


def _fused_kernel_py(q, qd, grad, dV, D_all, D_mid, dV_mid, n_x2, mu, lam, out):
    """Q_k + Q_v on the full rule: q, qd, out (n_t, n_dof); grad (e, n_q, 6, 2); dV (e, n_q).

    D_all acts at every point with dV; D_mid (Poisson part of the split) only at the middle point
    x2 = 0 of every x1 column (index i1 * n_x2 + n_x2 // 2) with weight dV_mid (e, n_q // n_x2)
    (zero: no split). The elastic and viscous stresses are summed before the one scatter.
    """
    n_t = q.shape[0]
    n_el, n_q = dV.shape
    n_x1 = n_q // n_x2
    mid = n_x2 // 2
    a11, a12, a13 = D_all[0, 0], D_all[0, 1], D_all[0, 2]
    a21, a22, a23 = D_all[1, 0], D_all[1, 1], D_all[1, 2]
    a31, a32, a33 = D_all[2, 0], D_all[2, 1], D_all[2, 2]
    m11, m12, m13 = D_mid[0, 0], D_mid[0, 1], D_mid[0, 2]
    m21, m22, m23 = D_mid[1, 0], D_mid[1, 1], D_mid[1, 2]
    m31, m32, m33 = D_mid[2, 0], D_mid[2, 1], D_mid[2, 2]
    two_mu = 2.0 * mu
    for t in prange(n_t):
        for e in range(n_el):
            b = 6 * e
            for i1 in range(n_x1):
                for i2 in range(n_x2):
                    p = i1 * n_x2 + i2
                    F11, F12, F21, F22 = _gradient(q, t, b, grad, e, p)
                    L11, L12, L21, L22 = _gradient(qd, t, b, grad, e, p)
                    E11, E22, G12 = _green_voigt(F11, F12, F21, F22)
                    w = dV[e, p]
                    S11 = a11 * E11 + a12 * E22 + a13 * G12
                    S22 = a21 * E11 + a22 * E22 + a23 * G12
                    S12 = a31 * E11 + a32 * E22 + a33 * G12
                    V11, V22, V12 = _viscous(F11, F12, F21, F22, L11, L12, L21, L22, two_mu, lam)
                    S11, S22, S12 = w * (S11 + V11), w * (S22 + V22), w * (S12 + V12)
                    if i2 == mid:
                        wm = dV_mid[e, i1]
                        S11 += wm * (m11 * E11 + m12 * E22 + m13 * G12)
                        S22 += wm * (m21 * E11 + m22 * E22 + m23 * G12)
                        S12 += wm * (m31 * E11 + m32 * E22 + m33 * G12)
                    _scatter(out, t, b, grad, e, p, F11, F12, F21, F22, S11, S22, S12)


def _fused_elastic_kernel_py(q, grad, dV, D_all, D_mid, dV_mid, n_x2, out):
    """Q_k alone on the full rule (the Poisson part at the middle points as in the fused kernel)."""
    n_t = q.shape[0]
    n_el, n_q = dV.shape
    n_x1 = n_q // n_x2
    mid = n_x2 // 2
    a11, a12, a13 = D_all[0, 0], D_all[0, 1], D_all[0, 2]
    a21, a22, a23 = D_all[1, 0], D_all[1, 1], D_all[1, 2]
    a31, a32, a33 = D_all[2, 0], D_all[2, 1], D_all[2, 2]
    m11, m12, m13 = D_mid[0, 0], D_mid[0, 1], D_mid[0, 2]
    m21, m22, m23 = D_mid[1, 0], D_mid[1, 1], D_mid[1, 2]
    m31, m32, m33 = D_mid[2, 0], D_mid[2, 1], D_mid[2, 2]
    for t in prange(n_t):
        for e in range(n_el):
            b = 6 * e
            for i1 in range(n_x1):
                for i2 in range(n_x2):
                    p = i1 * n_x2 + i2
                    F11, F12, F21, F22 = _gradient(q, t, b, grad, e, p)
                    E11, E22, G12 = _green_voigt(F11, F12, F21, F22)
                    w = dV[e, p]
                    S11 = w * (a11 * E11 + a12 * E22 + a13 * G12)
                    S22 = w * (a21 * E11 + a22 * E22 + a23 * G12)
                    S12 = w * (a31 * E11 + a32 * E22 + a33 * G12)
                    if i2 == mid:
                        wm = dV_mid[e, i1]
                        S11 += wm * (m11 * E11 + m12 * E22 + m13 * G12)
                        S22 += wm * (m21 * E11 + m22 * E22 + m23 * G12)
                        S12 += wm * (m31 * E11 + m32 * E22 + m33 * G12)
                    _scatter(out, t, b, grad, e, p, F11, F12, F21, F22, S11, S22, S12)


# fastmath "contract" only (fused multiply-adds, 1.2x): on states with det F > 0.4 the results stay
# within 1e-15 relative of the einsum reference; full fastmath (reassociation) loses digits in the
# Green strain (F^T F - I) / 2 and is not used.
_fused_serial = njit(cache=True, fastmath={"contract"})(_fused_kernel_py)
_fused_parallel = njit(cache=True, fastmath={"contract"}, parallel=True)(_variant(_fused_kernel_py, "_parallel"))
_fused_elastic_serial = njit(cache=True, fastmath={"contract"})(_fused_elastic_kernel_py)
_fused_elastic_parallel = njit(cache=True, fastmath={"contract"}, parallel=True)(
    _variant(_fused_elastic_kernel_py, "_parallel")
)


def internal_forces_batch(
    q: NDArray, qdot: NDArray | None, grad: NDArray, dV: NDArray, D_all: NDArray | None,
    D_mid: NDArray | None, dV_mid: NDArray | None, n_x2: int, mu: float, lam: float,
) -> NDArray:
    """Q_k + Q_v (n_t, n_dof) on the full rule in one pass (no Q_k if D_all is None, no Q_v if qdot is None).

    D_mid, dV_mid (e, n_x1): the Poisson part of the split at the middle points x2 = 0 (None: no split).
    """
    q = np.ascontiguousarray(q, dtype=float)
    out = np.zeros(q.shape)
    parallel = q.shape[0] >= PARALLEL_MIN_SAMPLES
    if D_all is None:  # Q_v alone: the damping kernel is already one pass
        if qdot is not None:
            kernel = _damping_parallel if parallel else _damping_serial
            kernel(q, np.ascontiguousarray(qdot, dtype=float), grad, dV, float(mu), float(lam), out)
        return out
    D_all = np.ascontiguousarray(D_all, dtype=float)
    if D_mid is None:
        D_mid, dV_mid = np.zeros((3, 3)), np.zeros((dV.shape[0], dV.shape[1] // n_x2))
    D_mid = np.ascontiguousarray(D_mid, dtype=float)
    if qdot is None:
        kernel = _fused_elastic_parallel if parallel else _fused_elastic_serial
        kernel(q, grad, dV, D_all, D_mid, dV_mid, int(n_x2), out)
    else:
        kernel = _fused_parallel if parallel else _fused_serial
        kernel(q, np.ascontiguousarray(qdot, dtype=float), grad, dV, D_all, D_mid, dV_mid, int(n_x2),
               float(mu), float(lam), out)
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
