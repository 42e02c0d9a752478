"""Numba kernel for (soft) co-activation counts: the sufficient statistics of MLE and EM."""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._numba import JIT, PJIT, advance


@njit(**JIT)
def _count_rows(lo, hi, idx, val, nnz, strides, weights, out):
    V = idx.shape[0]
    pos = np.zeros(V, np.int64)
    for s in range(lo, hi):
        ok = True
        for v in range(V):
            if nnz[v, s] == 0:
                ok = False
            pos[v] = 0
        if not ok:
            continue
        w0 = weights[s]
        last = V - 1
        while True:
            base = 0
            w = w0
            for v in range(last):
                base += idx[v, s, pos[v]] * strides[v]
                w *= val[v, s, pos[v]]
            sl = strides[last]
            for c in range(nnz[last, s]):
                out[base + idx[last, s, c] * sl] += w * val[last, s, c]
            if not advance(pos, nnz[:, s], last):
                break


@njit(**PJIT)
def soft_counts(idx, val, nnz, strides, weights, size, n_chunks):
    """Weighted co-activation counts of sparse codes.

    Parameters
    ----------
    idx, val : ndarray of shape (V, N, W), int64 / float64
        Per variable and sample, the active states and their activations
        (padded to the widest row).
    nnz : ndarray of int64, shape (V, N)
        How many entries of each row are used.
    strides : ndarray of int64, shape (V,)
        C-order strides of the variables in the count table.
    weights : ndarray of float64, shape (N,)
        Sample weights.
    size : int
        Number of cells of the count table.
    n_chunks : int
        Number of per-thread partial tables (summed at the end).

    Returns
    -------
    ndarray of float64, shape (size,)
        Sum over samples of weight * product of activations.
    """
    N = idx.shape[1]
    parts = np.zeros((n_chunks, size))
    step = (N + n_chunks - 1) // n_chunks
    for c in prange(n_chunks):
        lo = c * step
        hi = min(N, lo + step)
        _count_rows(lo, hi, idx, val, nnz, strides, weights, parts[c])
    out = np.zeros(size)
    for c in range(n_chunks):
        out += parts[c]
    return out


@njit(**JIT)
def _soft_counts_serial(idx, val, nnz, strides, weights, size):
    """:func:`soft_counts` on one thread, into one table (for small problems: no thread pool)."""
    out = np.zeros(size)
    _count_rows(0, idx.shape[1], idx, val, nnz, strides, weights, out)
    return out


@njit(**PJIT)
def gather_codes(order, i, a, n, idx, val, nnz):
    """One variable's sparse code permuted and padded in a single pass.

    ``idx[r, :w], val[r, :w], nnz[r] = i[order[r]], a[order[r]], n[order[r]]``
    (``w = i.shape[1] <= idx.shape[1]``; the rest of each row set to 0).

    Parameters
    ----------
    order : ndarray of int64, shape (R,)
        Source row of each output row.
    i, a : ndarray of shape (N, w), int64 / float64
        The code's active states and activations.
    n : ndarray of int64, shape (N,)
        Active states per row.
    idx, val : ndarray of shape (R, W), int64 / float64
        Output: the permuted, padded code.
    nnz : ndarray of int64, shape (R,)
        Output: active states per row.
    """
    w = i.shape[1]
    W = idx.shape[1]
    for r in prange(order.shape[0]):
        _gather_row(r, order, i, a, n, idx, val, nnz, w, W)


@njit(**JIT)
def _gather_codes_serial(order, i, a, n, idx, val, nnz):
    """:func:`gather_codes` on one thread (for small problems)."""
    w = i.shape[1]
    W = idx.shape[1]
    for r in range(order.shape[0]):
        _gather_row(r, order, i, a, n, idx, val, nnz, w, W)


@njit(inline="always", **JIT)
def _gather_row(r, order, i, a, n, idx, val, nnz, w, W):
    s = order[r]
    for c in range(w):
        idx[r, c] = i[s, c]
        val[r, c] = a[s, c]
    for c in range(w, W):
        idx[r, c] = 0
        val[r, c] = 0.0
    nnz[r] = n[s]
