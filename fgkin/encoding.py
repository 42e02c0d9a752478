"""Numba kernel behind :meth:`fgkin.PopulationCode.encode_sparse`.

Each value activates only the neurons within ``h`` centres of it, so the
sparse code is computed per value over that window: Gaussian responses,
those below ``tail`` times the window's peak set to zero, the rest
normalised and written in increasing neuron order.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._numba import JIT, PJIT


@njit(**PJIT)
def sparse_window_code(x, centres, widths, tail, h):
    """Sparse Gaussian population code of values.

    Parameters
    ----------
    x : ndarray of float64, shape (N,)
        Values (in range).
    centres : ndarray of float64, shape (K,)
        Increasing centres of the tuning curves.
    widths : ndarray of float64, shape (K,)
        Their standard deviations.
    tail : float
        Responses below ``tail`` times a row's maximum are set to 0.
    h : int
        Neurons evaluated on each side of the nearest centre.

    Returns
    -------
    idx : ndarray of int64, shape (N, W)
        Row n's first ``nnz[n]`` entries are its active neurons
        (increasing), the rest 0; W is the largest number of active neurons
        of any value.
    val : ndarray of float64, shape (N, W)
        Their normalised activations.
    nnz : ndarray of int64, shape (N,)
        Active neurons per row.
    """
    N = x.shape[0]
    idx = np.zeros((N, 2 * h + 1), np.int64)
    val = np.zeros((N, 2 * h + 1))
    nnz = np.zeros(N, np.int64)
    for n in prange(N):
        _window_row(n, x, centres, widths, tail, h, idx, val, nnz)
    W = max(1, nnz.max()) if N else 1
    return idx[:, :W].copy(), val[:, :W].copy(), nnz


@njit(**JIT)
def _sparse_window_code_serial(x, centres, widths, tail, h):
    """:func:`sparse_window_code` on one thread (for small problems: no thread pool)."""
    N = x.shape[0]
    idx = np.zeros((N, 2 * h + 1), np.int64)
    val = np.zeros((N, 2 * h + 1))
    nnz = np.zeros(N, np.int64)
    for n in range(N):
        _window_row(n, x, centres, widths, tail, h, idx, val, nnz)
    W = max(1, nnz.max()) if N else 1
    return idx[:, :W].copy(), val[:, :W].copy(), nnz


@njit(inline="always", **JIT)
def _window_row(n, x, centres, widths, tail, h, idx, val, nnz):
    K = centres.shape[0]
    xv = x[n]
    k0 = np.searchsorted(centres, xv)
    if k0 > K - 1:
        k0 = K - 1
    lo = max(0, k0 - h)
    hi = min(K, k0 + h + 1)
    peak = 0.0
    for k in range(lo, hi):
        z = (xv - centres[k]) / widths[k]
        r = np.exp(-0.5 * z * z)
        val[n, k - lo] = r
        if r > peak:
            peak = r
    cut = tail * peak
    s = 0.0
    c = 0
    for k in range(lo, hi):
        r = val[n, k - lo]
        val[n, k - lo] = 0.0
        if r >= cut:
            idx[n, c] = k
            val[n, c] = r
            s += r
            c += 1
    for j in range(c):
        val[n, j] /= s
    nnz[n] = c
