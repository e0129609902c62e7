"""Compiled (numba) loops for Q_k and Q_v over many configurations at once.

The same integrals as ``forces.element_elastic_forces`` / ``element_damping_forces`` (which stay the
reference and are used for single configurations, complex steps and tangents), written as loops
over samples, elements and quadrature points so that numba fuses them: for the inverse dynamics of
10001 time samples this is 15-30x faster than the general einsum path and 1.6-2x faster than a
matmul formulation (benchmarks/bench_forces.py). Element dofs are the contiguous block 6e..6e+11,
so no gather is needed. Threads over samples for large batches.
"""

from __future__ import annotations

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


_elastic_serial = njit(cache=True)(_elastic_kernel_py)
_damping_serial = njit(cache=True)(_damping_kernel_py)
_elastic_parallel = njit(cache=True, parallel=True)(_elastic_kernel_py)
_damping_parallel = njit(cache=True, parallel=True)(_damping_kernel_py)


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
