"""Special-purpose kernels used as the speed floor in bench_bp.py (not part of fgkin)."""

import numpy as np
from numba import njit


@njit(cache=True, fastmath=True)
def forward_backward(prior, tables, ev_last):
    """Scaled forward-backward on a chain with one (K, K) table per edge; marginals (N, K)."""
    n = tables.shape[0] + 1
    K = prior.shape[0]
    a = np.empty((n, K))
    b = np.empty((n, K))
    s = prior.sum()
    for k in range(K):
        a[0, k] = prior[k] / s
    for i in range(1, n):
        T = tables[i - 1]
        s = 0.0
        for y in range(K):
            a[i, y] = 0.0
        for x in range(K):
            ax = a[i - 1, x]
            for y in range(K):
                a[i, y] += ax * T[x, y]
        for y in range(K):
            s += a[i, y]
        for y in range(K):
            a[i, y] /= s
    for k in range(K):
        b[n - 1, k] = ev_last[k]
    for i in range(n - 2, -1, -1):
        T = tables[i]
        s = 0.0
        for x in range(K):
            acc = 0.0
            for y in range(K):
                acc += T[x, y] * b[i + 1, y]
            b[i, x] = acc
            s += acc
        for x in range(K):
            b[i, x] /= s
    m = a * b
    for i in range(n):
        s = m[i].sum()
        for k in range(K):
            m[i, k] /= s
    return m
