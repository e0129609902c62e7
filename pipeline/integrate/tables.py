"""Time tables of states and loads: linear and quintic Hermite resampling, prescribed columns.

A table is a sorted time column (n_t,) s with rows (n_t, m). Loads given as tables (generalized
forces, chamber pressures) are interpolated linearly in time and held at the ends; integrated states
between steps are interpolated by the quintic Hermite of (q, q', q'') at the two neighbouring steps,
which is exact to the scheme's order and keeps the acceleration continuous.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray


def interpolate_rows(times_s: NDArray, values: NDArray, t) -> NDArray:
    """Piecewise-linear interpolation of rows (n_t, m) at times t (n,) -> (n, m), held at the ends."""
    times_s = np.asarray(times_s, dtype=float)
    t = np.clip(np.atleast_1d(np.asarray(t, float)), times_s[0], times_s[-1])
    if len(times_s) == 1:
        return np.repeat(np.asarray(values)[:1], len(t), axis=0)
    k = np.clip(np.searchsorted(times_s, t, side="right") - 1, 0, len(times_s) - 2)
    span = times_s[k + 1] - times_s[k]
    a = np.where(span > 0, (t - times_s[k]) / np.where(span > 0, span, 1.0), 0.0)
    return values[k] * (1 - a)[:, None] + values[k + 1] * a[:, None]


@njit(cache=True)
def interpolate_row_into(times, values, t, out):
    """out[:] = the row of the table (times (n,), values (n, m)) at time t, linear, held at the ends
    (the compiled twin of interpolate_rows for one time; an empty table leaves out untouched)."""
    n = times.shape[0]
    if n == 0:
        return
    if n == 1 or t <= times[0]:
        for j in range(values.shape[1]):
            out[j] = values[0, j]
        return
    if t >= times[n - 1]:
        for j in range(values.shape[1]):
            out[j] = values[n - 1, j]
        return
    lo, hi = 0, n - 1  # times[lo] <= t < times[hi]
    while hi - lo > 1:
        m = (lo + hi) // 2
        if times[m] <= t:
            lo = m
        else:
            hi = m
    span = times[hi] - times[lo]
    w = (t - times[lo]) / span if span > 0.0 else 0.0
    for j in range(values.shape[1]):
        out[j] = values[lo, j] * (1.0 - w) + values[hi, j] * w


def hermite5(t0, t1, y0, v0, a0, y1, v1, a1, t):
    """Quintic Hermite interpolation on [t0, t1] (arrays (n, m)), value and two derivatives (numpy
    form, for complex or other non-float inputs; hermite5_into is the compiled one)."""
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


@njit(cache=True, fastmath={"contract"})
def hermite5_into(t, X, V, A, times, k, on_grid, cols, q, qd, qdd):
    """q, qd, qdd[i, cols] from the quintic Hermite of (X, V, A) (n_steps + 1, m) on [t[k_i], t[k_i + 1]]
    at times[i] (values of the grid row k_i where on_grid[i]); the same basis as hermite5."""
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
