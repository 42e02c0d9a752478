"""numba kernels of the MTRNN: the forward pass and hand-written back-propagation through time.

The computation is laid out as a forest of *nodes*, one per network state. A
root holds a sequence's initial state (fast units 0, slow units learned); every
other node is one step of Eq. 2 from its parent. Node ``n`` receives the input
``XIN[n]``: the coded demonstration row ``in_row[n]`` (open loop) or, where
``fb[n]`` is set, for the dimensions marked ``closed`` the re-encoded
prediction of its parent (Fig. 11B: inverse softmax transform, then softmax
transform) and for the others the demonstration row (the environment-given
inputs of the semi-closed loop). Every non-root node emits a softmax per
dimension over the fast units (Eqs. 6-7); where ``tgt[n] >= 0`` it is scored
against coded row ``tgt[n]`` by the KL divergence of Eq. 8, computed in log
space as ``sum x (log x - log_softmax(a))``.

Open-loop training with ``l``-step-ahead prediction (Fig. 11A) is a teacher-forced
main chain with a branch of ``l - 1`` fed-back steps hanging off every state;
closed-loop generation is a single chain from the root; both are just node
tables (see :mod:`fgkin_robots.mtrnn.network`). Parents precede children, so the forward pass
runs over the nodes in order and the backward pass in reverse order.

Shapes: ``N = nf + ns`` context units (fast first), ``I = D * K`` coded units.
``W`` (N, N) context -> context, ``Win`` (nf, I) input -> fast, ``b`` (N,),
``Wout`` (I, nf) fast -> output, ``bout`` (I,), ``u0`` (S, ns) learned slow
initial states, ``tau`` (N,) time constants.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fgkin._numba import JIT

__all__ = ["forward", "backward", "A_OUT", "A_IN"]

A_OUT = 1.7159  # activation 1.7159 tanh(0.667 u)
A_IN = 0.667


@njit(**JIT)
def _reencode(y_p, xin, d0, K, refs, sigma):
    """xin[d0:d0+K] = softmax code of the expectation of y_p[d0:d0+K]."""
    v = 0.0
    for j in range(K):
        v += y_p[d0 + j] * refs[j]
    m = -1e300
    for j in range(K):
        a = -(refs[j] - v) * (refs[j] - v) / sigma
        xin[d0 + j] = a
        if a > m:
            m = a
    s = 0.0
    for j in range(K):
        e = np.exp(xin[d0 + j] - m)
        xin[d0 + j] = e
        s += e
    for j in range(K):
        xin[d0 + j] /= s
    return v


@njit(**JIT)
def forward(W, Win, b, Wout, bout, u0, tau, refs, sigma, D, K, nf, X, logX,
            parent, in_row, fb, tgt, seq, closed, U, C, XIN, LOGY, Y):
    """Run every node; fill U, C (n_nodes, N), XIN, LOGY, Y = exp(LOGY) (n_nodes, I); return the summed KL loss."""
    n_nodes = parent.shape[0]
    N = W.shape[0]
    n_in = D * K
    loss = 0.0
    acc = np.empty(N)
    for n in range(n_nodes):
        p = parent[n]
        if p < 0:
            for i in range(nf):
                U[n, i] = 0.0
            for i in range(nf, N):
                U[n, i] = u0[seq[n], i - nf]
            for i in range(N):
                C[n, i] = A_OUT * np.tanh(A_IN * U[n, i])
            continue
        r = in_row[n]
        for d in range(D):
            d0 = d * K
            if fb[n] and closed[d]:
                _reencode(Y[p], XIN[n], d0, K, refs, sigma)
            else:
                for j in range(K):
                    XIN[n, d0 + j] = X[r, d0 + j]
        # Eq. 2: u' = (1 - 1/tau) u + (W c + Win x + b) / tau
        for i in range(N):
            s = b[i]
            for j in range(N):
                s += W[i, j] * C[p, j]
            acc[i] = s
        for i in range(nf):
            s = 0.0
            for j in range(n_in):
                s += Win[i, j] * XIN[n, j]
            acc[i] += s
        for i in range(N):
            U[n, i] = (1.0 - 1.0 / tau[i]) * U[p, i] + acc[i] / tau[i]
            C[n, i] = A_OUT * np.tanh(A_IN * U[n, i])
        # Eqs. 6-7: a softmax per dimension over the fast units, kept as log-softmax
        for i in range(n_in):
            s = bout[i]
            for j in range(nf):
                s += Wout[i, j] * C[n, j]
            LOGY[n, i] = s
        for d in range(D):
            d0 = d * K
            m = -1e300
            for j in range(K):
                if LOGY[n, d0 + j] > m:
                    m = LOGY[n, d0 + j]
            s = 0.0
            for j in range(K):
                e = np.exp(LOGY[n, d0 + j] - m)
                Y[n, d0 + j] = e
                s += e
            lse = m + np.log(s)
            for j in range(K):
                LOGY[n, d0 + j] -= lse
                Y[n, d0 + j] /= s
        t = tgt[n]
        if t >= 0:
            for i in range(n_in):
                loss += X[t, i] * (logX[t, i] - LOGY[n, i])
    return loss


@njit(**JIT)
def backward(W, Win, b, Wout, bout, u0, tau, refs, sigma, D, K, nf, X, logX,
             parent, in_row, fb, tgt, seq, closed, U, C, XIN, LOGY, Y,
             du0, dU, dC, dZ):
    """Back-propagate the loss of :func:`forward` (run first, same arguments) through the nodes.

    On return ``dU[n] / tau`` is the gradient with respect to the drive of node n's
    step (Eq. 2) and ``dZ[n]`` the gradient with respect to its output logits (both 0
    on roots), from which the weight and bias gradients are matrix products
    (see :func:`fgkin_robots.mtrnn.network.loss_and_grad`); the initial-state gradient
    is accumulated into ``du0`` here. dU, dC (n_nodes, N) and dZ (n_nodes, I) are overwritten.
    """
    n_nodes = parent.shape[0]
    N = W.shape[0]
    n_in = D * K
    dU[:, :] = 0.0
    dC[:, :] = 0.0
    dZ[:, :] = 0.0
    a = np.empty(N)
    dx = np.empty(n_in)
    for n in range(n_nodes - 1, -1, -1):
        p = parent[n]
        if p < 0:
            for i in range(N):
                th = np.tanh(A_IN * U[n, i])
                dU[n, i] += dC[n, i] * A_OUT * A_IN * (1.0 - th * th)
            for i in range(nf, N):
                du0[seq[n], i - nf] += dU[n, i]
            for i in range(N):
                dU[n, i] = 0.0
            continue
        # output: d loss / d logits = softmax - target (each dimension's target sums to 1)
        t = tgt[n]
        for i in range(n_in):
            g = dZ[n, i]
            if t >= 0:
                g += Y[n, i] - X[t, i]
            dZ[n, i] = g
            for j in range(nf):
                dC[n, j] += Wout[i, j] * g
        for i in range(N):
            th = np.tanh(A_IN * U[n, i])
            dU[n, i] += dC[n, i] * A_OUT * A_IN * (1.0 - th * th)
            a[i] = dU[n, i] / tau[i]
        for i in range(N):
            ai = a[i]
            dU[p, i] += (1.0 - 1.0 / tau[i]) * dU[n, i]
            for j in range(N):
                dC[p, j] += W[i, j] * ai
        if fb[n]:
            for j in range(n_in):
                dx[j] = 0.0
            for i in range(nf):
                ai = a[i]
                for j in range(n_in):
                    dx[j] += Win[i, j] * ai
            for d in range(D):
                if not closed[d]:
                    continue
                d0 = d * K
                v = 0.0
                for j in range(K):
                    v += Y[p, d0 + j] * refs[j]
                # x'_j = softmax_j(-(k_j - v)^2 / sigma): dx'_j/dv = x'_j (g_j - sum_m x'_m g_m),
                # with g_j = 2 (k_j - v) / sigma
                gbar = 0.0
                for j in range(K):
                    gbar += XIN[n, d0 + j] * 2.0 * (refs[j] - v) / sigma
                dv = 0.0
                for j in range(K):
                    dv += dx[d0 + j] * XIN[n, d0 + j] * (2.0 * (refs[j] - v) / sigma - gbar)
                # v = sum_j y_j k_j, y = softmax(z): dv/dz_j = y_j (k_j - v)
                for j in range(K):
                    dZ[p, d0 + j] += dv * Y[p, d0 + j] * (refs[j] - v)
