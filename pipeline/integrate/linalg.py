"""Banded LU with partial pivoting (LAPACK gbtf2/gbtrs layout), compiled, and the Newton matrix of a mesh.

The elements of a chain share only their end nodes and own the contiguous dofs 6e..6e+11, so any
matrix assembled from element blocks and restricted to a subset of the dofs (kept in order) is
banded with half-bandwidth <= 11: factorizing it costs O(n kl (kl + ku)) instead of O(n^3), and the
same code serves 8 and 1000 elements. Band storage (as LAPACK): A[i, j] is ab[kl + ku + i - j, j] in
an (2 kl + ku + 1, n) array; the top kl rows hold the fill-in of the row interchanges.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray


def free_index_map(n_dof: int, free: NDArray) -> NDArray:
    """(n_dof,) int64: the position of each dof among the free ones, -1 for the others."""
    gmap = -np.ones(n_dof, dtype=np.int64)
    gmap[np.asarray(free, dtype=np.int64)] = np.arange(len(free), dtype=np.int64)
    return gmap


def element_bandwidth(gmap: NDArray, n_elements: int) -> int:
    """Half-bandwidth of element-block matrices restricted to the free dofs (at least 0)."""
    width = 0
    for e in range(n_elements):
        idx = gmap[6 * e:6 * e + 12]
        idx = idx[idx >= 0]
        if idx.size:
            width = max(width, int(idx.max() - idx.min()))
    return width


def band_storage(n: int, kl: int, ku: int) -> NDArray:
    """Zeroed band storage for an n x n matrix with kl sub- and ku super-diagonals (room for pivoting)."""
    return np.zeros((2 * kl + ku + 1, n))


@njit(cache=True)
def band_add_blocks(ab, kl, ku, blocks, gmap):
    """ab += the element blocks (n_el, 12, 12) restricted to the free dofs (gmap, -1: not free)."""
    kv = kl + ku
    for e in range(blocks.shape[0]):
        b = 6 * e
        for i in range(12):
            r = gmap[b + i]
            if r < 0:
                continue
            for j in range(12):
                c = gmap[b + j]
                if c >= 0:
                    ab[kv + r - c, c] += blocks[e, i, j]


@njit(cache=True)
def band_lu_factor(ab, kl, ku, piv):
    """In-place LU with partial pivoting of a band matrix (LAPACK dgbtf2). Returns 0, or j + 1 when
    the pivot of column j is zero (singular). The top kl rows (fill-in) must be zero on entry, as
    band_storage and band_add_blocks leave them."""
    n = ab.shape[1]
    kv = kl + ku
    ju = 0
    for j in range(n):
        km = min(kl, n - 1 - j)
        jp = 0
        best = abs(ab[kv, j])
        for i in range(1, km + 1):
            v = abs(ab[kv + i, j])
            if v > best:
                best, jp = v, i
        piv[j] = j + jp
        if ab[kv + jp, j] == 0.0:
            return j + 1
        ju = max(ju, min(j + ku + jp, n - 1))
        if jp != 0:  # swap rows j and j + jp over the columns j .. ju
            for c in range(j, ju + 1):
                r1, r2 = kv + j - c, kv + j + jp - c
                ab[r1, c], ab[r2, c] = ab[r2, c], ab[r1, c]
        inv = 1.0 / ab[kv, j]
        for i in range(1, km + 1):
            ab[kv + i, j] *= inv
        for c in range(j + 1, ju + 1):
            u = ab[kv + j - c, c]
            if u != 0.0:
                for i in range(1, km + 1):
                    ab[kv + j + i - c, c] -= ab[kv + i, j] * u
    return 0


@njit(cache=True)
def band_lu_solve(ab, kl, ku, piv, b):
    """b <- A^-1 b in place from band_lu_factor's factors (LAPACK dgbtrs, no transpose)."""
    n = ab.shape[1]
    kv = kl + ku
    for j in range(n):  # L y = P b, the interchanges applied as the factorization made them
        lm = min(kl, n - 1 - j)
        p = piv[j]
        if p != j:
            b[j], b[p] = b[p], b[j]
        bj = b[j]
        if bj != 0.0:
            for i in range(1, lm + 1):
                b[j + i] -= ab[kv + i, j] * bj
    for j in range(n - 1, -1, -1):  # U x = y, U has kl + ku super-diagonals
        b[j] /= ab[kv, j]
        bj = b[j]
        if bj != 0.0:
            for i in range(max(0, j - kv), j):
                b[i] -= ab[kv + i - j, j] * bj


def band_from_dense(A: NDArray, kl: int, ku: int) -> NDArray:
    """Band storage of a dense matrix (for tests and small one-off solves)."""
    n = A.shape[0]
    ab = band_storage(n, kl, ku)
    for j in range(n):
        for i in range(max(0, j - ku), min(n, j + kl + 1)):
            ab[kl + ku + i - j, j] = A[i, j]
    return ab
