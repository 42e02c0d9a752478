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


@njit(cache=True, nogil=True, fastmath={"contract", "arcp", "nsz", "reassoc"})
def _reduce_pose(table, zi, zw, nz, out):
    """out = sum over active pose cells z of w_z * table[z] (table: (Z, M))."""
    out[:] = 0.0
    for c in range(nz):
        w = zw[c]
        row = table[zi[c]]
        for m in range(out.shape[0]):
            out[m] += w * row[m]


@njit(cache=True, nogil=True)
def _encode_one(value, centres, widths, tail, out):
    s = 0.0
    peak = 0.0
    for k in range(centres.shape[0]):
        z = (value - centres[k]) / widths[k]
        out[k] = np.exp(-0.5 * z * z)
        peak = max(peak, out[k])
    for k in range(centres.shape[0]):
        if out[k] < tail * peak:
            out[k] = 0.0
        s += out[k]
    for k in range(centres.shape[0]):
        out[k] /= s


@njit(cache=True, nogil=True)
def _peak_decode(p, centres):
    K = p.shape[0]
    k = 0
    for i in range(K):
        if p[i] > p[k]:
            k = i
    j = min(max(k, 1), K - 2)
    x0, x1, x2 = centres[j - 1], centres[j], centres[j + 1]
    if p[j - 1] > 0 and p[j] > 0 and p[j + 1] > 0:
        y0, y1, y2 = np.log(p[j - 1]), np.log(p[j]), np.log(p[j + 1])
        den = (x0 - x1) * (x0 - x2) * (x1 - x2)
        a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
        b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
        if a < 0:
            return min(max(-b / (2 * a), x0), x2)
    return centres[k]


@njit(cache=True, parallel=True, nogil=True)
def markov_chain_ik(T1, T2, N1, T3, N2, zi, zw, znz, centres, widths, tail, max_iter, threshold, pseudo,
                    beliefs, estimates, iters, divergence):
    """Algorithm 1 for B queries on the chain theta1 -> theta2 -> theta3 given the pose Z.

    Tables are joint soft counts over (pose cell, joints): T1 (Z, K), T2 (Z, K*K)
    over (theta1, theta2), T3 (Z, K*K) over (theta2, theta3); N1 = T1 and N2 (Z, K)
    are the counts of the conditioning joint. For each query the pose evidence
    (active cells ``zi``, weights ``zw``) reduces them to r1(theta1) and the
    conditionals r2 = P(theta2 | theta1), r3 = P(theta3 | theta2). Then, until
    the summed KL divergence between consecutive beliefs is below
    ``threshold``: forward phase, backward phase, belief update, and re-entry
    of each decoded joint as a population-coded factor f_theta_n.
    """
    B = zi.shape[0]
    K = centres.shape[1]
    for b in prange(B):
        r1 = np.empty(K)
        r2 = np.empty(K * K)
        r3 = np.empty(K * K)
        n1 = np.empty(K)
        n2 = np.empty(K)
        _reduce_pose(T1, zi[b], zw[b], znz[b], r1)
        _reduce_pose(T2, zi[b], zw[b], znz[b], r2)
        _reduce_pose(N1, zi[b], zw[b], znz[b], n1)
        _reduce_pose(T3, zi[b], zw[b], znz[b], r3)
        _reduce_pose(N2, zi[b], zw[b], znz[b], n2)
        for i in range(K):
            for j in range(K):
                r2[i * K + j] = (r2[i * K + j] + pseudo) / (n1[i] + K * pseudo)
                r3[i * K + j] = (r3[i * K + j] + pseudo) / (n2[i] + K * pseudo)
            r1[i] += pseudo
        f = np.ones((3, K))           # re-entering joint estimates f_theta_n
        old = np.full((3, K), 1.0 / K)
        a = np.empty((3, K))
        bk = np.empty((3, K))
        bel = np.empty((3, K))
        it = 0
        kl = np.inf
        while it < max_iter:
            it += 1
            # forward phase
            s = 0.0
            for i in range(K):
                a[0, i] = r1[i] * f[0, i]
                s += a[0, i]
            for i in range(K):
                a[0, i] /= s
            for n in range(1, 3):
                R = r2 if n == 1 else r3
                s = 0.0
                for j in range(K):
                    acc = 0.0
                    for i in range(K):
                        acc += a[n - 1, i] * R[i * K + j]
                    a[n, j] = acc * f[n, j]
                    s += a[n, j]
                for j in range(K):
                    a[n, j] /= s
            # backward phase
            for j in range(K):
                bk[2, j] = 1.0
            for n in range(1, -1, -1):
                R = r2 if n == 0 else r3
                s = 0.0
                for i in range(K):
                    acc = 0.0
                    for j in range(K):
                        acc += R[i * K + j] * f[n + 1, j] * bk[n + 1, j]
                    bk[n, i] = acc
                    s += acc
                for i in range(K):
                    bk[n, i] /= s
            # belief update and divergence from the previous beliefs
            kl = 0.0
            for n in range(3):
                s = 0.0
                for i in range(K):
                    bel[n, i] = a[n, i] * bk[n, i]
                    s += bel[n, i]
                for i in range(K):
                    bel[n, i] /= s
                    if bel[n, i] > 0:
                        kl += bel[n, i] * np.log(bel[n, i] / max(old[n, i], 1e-300))
            for n in range(3):
                for i in range(K):
                    old[n, i] = bel[n, i]
            # re-entry of the estimated joints
            for n in range(3):
                estimates[b, n] = _peak_decode(bel[n], centres[n])
                _encode_one(estimates[b, n], centres[n], widths[n], tail, f[n])
            if kl < threshold:
                break
        iters[b] = it
        divergence[b] = kl
        for n in range(3):
            for i in range(K):
                beliefs[b, n, i] = bel[n, i]
