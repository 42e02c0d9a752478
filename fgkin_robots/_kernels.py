"""Numba kernel for exact inference on the fully constrained arm model (Fig. 7c)."""

import numpy as np
from numba import njit, prange


@njit(cache=True, parallel=True, nogil=True, fastmath={"contract", "arcp", "nsz", "reassoc"})
def joint_posterior_marginals(prior, tables, ev_idx, ev_val, ev_nnz, K1, K2, K3):
    """Marginals of P(theta | evidence) for B queries.

    The parents theta = (theta1, theta2, theta3) have a joint grid of
    M = K1*K2*K3 cells; each observed child p has a table ``tables[p]`` of
    shape (Kp, M) holding P(p = k | theta). The posterior is
    ``prior(theta) * prod_p sum_k e_p[k] P(p = k | theta)``, evaluated over
    the grid (only the active evidence states k are visited).

    Parameters
    ----------
    prior : (M,) float64
    tables : (P, Kp, M) float64
    ev_idx, ev_val : (P, B, W) int64 / float64; ev_nnz : (P, B) int64
        Sparse soft evidence per child and query.

    Returns
    -------
    (B, K1), (B, K2), (B, K3) marginals, and (B,) log of the evidence mass.
    """
    P = tables.shape[0]
    B = ev_idx.shape[1]
    M = prior.shape[0]
    m1 = np.zeros((B, K1))
    m2 = np.zeros((B, K2))
    m3 = np.zeros((B, K3))
    logmass = np.zeros(B)
    for b in prange(B):
        post = prior.copy()
        acc = np.empty(M)
        for p in range(P):
            acc[:] = 0.0
            for c in range(ev_nnz[p, b]):
                w = ev_val[p, b, c]
                row = tables[p, ev_idx[p, b, c]]
                for m in range(M):
                    acc[m] += w * row[m]
            for m in range(M):
                post[m] *= acc[m]
        s = 0.0
        for m in range(M):
            s += post[m]
        logmass[b] = np.log(s) if s > 0 else -np.inf
        if s <= 0:
            continue
        m = 0
        for i in range(K1):
            for j in range(K2):
                for k in range(K3):
                    v = post[m] / s
                    m1[b, i] += v
                    m2[b, j] += v
                    m3[b, k] += v
                    m += 1
    return m1, m2, m3, logmass
