"""Belief propagation in log space, for graphs with tables whose entries span more than float64's range.

The probability-space kernels (:mod:`fgkin.kernels`, :mod:`fgkin.pair_tree`)
scale each table to a maximum of 1, so an entry below about 1e-308 of its
table's maximum becomes an exact zero (the compiled graph lists such factors
in ``lossy``), and a message whose entries differ by more than that ratio
cannot be held either. This kernel keeps the tables (the logs of the
factors' own values, no scaling) and every message in log space, normalised
to log-sum 0 after each update, so it is exact on forests (two-pass
schedule, log Z from the upward normalisers) whatever the tables' range, and
finite on graphs with cycles (loopy BP, the Bethe estimate of log Z). It
visits every cell of a table for every message (no sparsity shortcuts) and
takes a logarithm per cell, which is why :func:`fgkin.inference.run_bp`
takes it only for graphs with a lossy factor: the check is made per factor
when the graph is compiled, so normal graphs never pay for it.

Zero probabilities are -inf; damping mixes old and new messages in
probability space (``log((1 - d) e^new + d e^old)``), and the largest change
is measured in probability space, as in the probability-space kernels, so
``tol`` means the same in both.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ._numba import JIT


@njit(inline="always", **JIT)
def _logaddexp(a, b):
    if a == -np.inf:
        return b
    if b == -np.inf:
        return a
    if a > b:
        return a + np.log1p(np.exp(b - a))
    return b + np.log1p(np.exp(a - b))


@njit(inline="always", **JIT)
def _log_normalise(m):
    """Shift the log message ``m`` to log-sum 0; return the log-sum (-inf, message all -inf, when it is zero)."""
    top = -np.inf
    for k in range(m.shape[0]):
        top = max(top, m[k])
    if top == -np.inf:
        return top
    s = 0.0
    for k in range(m.shape[0]):
        s += np.exp(m[k] - top)
    lse = top + np.log(s)
    for k in range(m.shape[0]):
        m[k] -= lse
    return lse


@njit(**JIT)
def _var_to_factor(e, lev, f2v, v2f, G):
    """Log message from the variable of edge ``e`` to its factor, normalised; returns its log normaliser."""
    v = G.edge_var[e]
    o = G.edge_off[e]
    K = G.edge_off[e + 1] - o
    out = v2f[o:o + K]
    lo = G.var_off[v]
    for k in range(K):
        out[k] = lev[lo + k]
    for i in range(G.var_edge_ptr[v], G.var_edge_ptr[v + 1]):
        e2 = G.var_edges[i]
        if e2 != e:
            o2 = G.edge_off[e2]
            for k in range(K):
                out[k] += f2v[o2 + k]
    return _log_normalise(out)


@njit(**JIT)
def _cell_weight(f, c, skip, lt, v2f, G):
    """log table + the incoming log messages (all slots but ``skip``) at cell ``c`` of factor f."""
    val = lt[G.fac_tab_off[f] + c]
    if val == -np.inf:
        return val
    for e in range(G.fac_edge_ptr[f], G.fac_edge_ptr[f + 1]):
        if e != skip:
            o = G.edge_off[e]
            val += v2f[o + (c // G.edge_stride[e]) % (G.edge_off[e + 1] - o)]
    return val


@njit(**JIT)
def _factor_to_var(f, t, lt, v2f, out, maxprod, G):
    """Unnormalised log message from factor f along edge t into ``out`` (length K_t)."""
    Kt = out.shape[0]
    st = G.edge_stride[t]
    out[:] = -np.inf
    for c in range(G.fac_tab_off[f + 1] - G.fac_tab_off[f]):
        val = _cell_weight(f, c, t, lt, v2f, G)
        if val == -np.inf:
            continue
        x = (c // st) % Kt
        out[x] = max(out[x], val) if maxprod else _logaddexp(out[x], val)


@njit(**JIT)
def _store(new, msg, damping, track):
    """Normalise the log message ``new`` into ``msg`` (damped in probability space);
    returns (log normaliser, largest change in probability space, or 0 if not ``track``)."""
    lse = _log_normalise(new)
    change = 0.0
    if lse == -np.inf:
        msg[:] = -np.inf
        return lse, change
    if damping > 0.0:
        a = np.log(1.0 - damping)
        b = np.log(damping)
        for k in range(msg.shape[0]):
            val = _logaddexp(a + new[k], b + msg[k])
            change = max(change, abs(np.exp(val) - np.exp(msg[k])))
            msg[k] = val
    else:
        for k in range(msg.shape[0]):
            if track:
                change = max(change, abs(np.exp(new[k]) - np.exp(msg[k])))
            msg[k] = new[k]
    return lse, change


@njit(**JIT)
def _one(lev, lt, plan, n_iter, tol, damping, maxprod, want_logz, roots, n_up, G, max_card, belief, fbel):
    """Log-space BP for one evidence vector (log likelihoods ``lev``); see :func:`bp_log`."""
    E = G.edge_var.shape[0]
    V = G.var_off.shape[0] - 1
    M = G.edge_off[E]
    tree = roots.shape[0] > 0
    f2v = np.empty(M)
    v2f = np.empty(M)
    for e in range(E):
        o = G.edge_off[e]
        K = G.edge_off[e + 1] - o
        for k in range(K):
            f2v[o + k] = -np.log(K)
            v2f[o + k] = -np.log(K)
    new = np.empty(max_card)
    log_c = 0.0
    it = 0
    change = np.inf
    while it < n_iter:
        it += 1
        change = 0.0
        for u in range(plan.shape[1]):
            e = plan[1, u]
            if plan[0, u] == 0:
                c = _var_to_factor(e, lev, f2v, v2f, G)
                if tree and u < n_up and c > -np.inf:
                    log_c += c
            else:
                o = G.edge_off[e]
                K = G.edge_off[e + 1] - o
                _factor_to_var(G.edge_fac[e], e, lt, v2f, new[:K], maxprod, G)
                s, ch = _store(new[:K], f2v[o:o + K], damping, not tree)
                change = max(change, ch)
                if tree and u < n_up and s > -np.inf:
                    log_c += s
        if change < tol:
            break
    bad = -1
    lmass = np.empty(V)
    lb = np.empty(max_card)
    for v in range(V):
        lo = G.var_off[v]
        K = G.var_off[v + 1] - lo
        b = lb[:K]
        for k in range(K):
            b[k] = lev[lo + k]
        for i in range(G.var_edge_ptr[v], G.var_edge_ptr[v + 1]):
            o = G.edge_off[G.var_edges[i]]
            for k in range(K):
                b[k] += f2v[o + k]
        lmass[v] = _log_normalise(b)
        if lmass[v] == -np.inf:
            belief[lo:lo + K] = 0.0
            if bad < 0:
                bad = v
        else:
            for k in range(K):
                belief[lo + k] = np.exp(b[k])
    log_z = np.nan
    if bad >= 0:
        return it, change, bad, log_z
    if fbel.shape[0] > 0 or (want_logz and not tree):
        for e in range(E):
            _var_to_factor(e, lev, f2v, v2f, G)
    F = G.fac_edge_ptr.shape[0] - 1
    if fbel.shape[0] > 0:
        for f in range(F):
            toff = G.fac_tab_off[f]
            n = G.fac_tab_off[f + 1] - toff
            out = fbel[toff:toff + n]
            top = -np.inf
            for c in range(n):
                out[c] = _cell_weight(f, c, -1, lt, v2f, G)
                top = max(top, out[c])
            s = 0.0
            for c in range(n):
                out[c] = np.exp(out[c] - top) if top > -np.inf else 0.0
                s += out[c]
            if s > 0.0:
                out /= s
    if want_logz and tree:
        log_z = log_c
        for i in range(roots.shape[0]):
            log_z += lmass[roots[i]]
    elif want_logz:
        # Bethe estimate: sum_f (L_f - E_bf[sum of incoming log messages]) + variable terms, as in
        # fgkin.kernels.bp_single, with L_f the log-sum of table times incoming messages
        log_z = 0.0
        for f in range(F):
            n = G.fac_tab_off[f + 1] - G.fac_tab_off[f]
            top = -np.inf
            for c in range(n):
                top = max(top, _cell_weight(f, c, -1, lt, v2f, G))
            if top == -np.inf:
                return it, change, bad, -np.inf
            s1 = 0.0
            s2 = 0.0
            for c in range(n):
                w = _cell_weight(f, c, -1, lt, v2f, G)
                if w == -np.inf:
                    continue
                p = np.exp(w - top)
                lw = w - lt[G.fac_tab_off[f] + c]   # the incoming messages' part
                s1 += p
                s2 += p * lw
            log_z += top + np.log(s1) - s2 / s1
        for v in range(V):
            d = G.var_edge_ptr[v + 1] - G.var_edge_ptr[v]
            for k in range(G.var_off[v], G.var_off[v + 1]):
                b = belief[k]
                if b > 0.0:
                    log_z += (d - 1) * b * np.log(b) + b * lev[k]
    return it, change, bad, log_z


@njit(**JIT)
def bp_log(lev, lt, plan, n_iter, tol, damping, maxprod, want_logz, roots, n_up, G, max_card,
           beliefs, fbel, log_z, iters, change, bad):
    """Log-space BP for B evidence sets: ``lev`` (B, n_states) log likelihoods, ``lt`` the flat log tables
    (the layout of ``G.tables``, unscaled). ``plan``, ``roots``, ``n_up`` as in
    :func:`fgkin.kernels.bp_single`. Writes beliefs (B, n_states) in probability space, factor beliefs
    (B, n_cells, or (B, 0) for none), log Z, iterations, last change and the first variable of zero
    belief mass (-1 if none) per set.

    Parameters
    ----------
    lev : ndarray of float64, shape (B, n_states)
        Log evidence likelihoods, one row per evidence set over the flat states of all variables
        (``G.var_off``); -inf for an impossible state.
    lt : ndarray of float64, shape (n_cells,)
        The logs of the factors' own tables (unscaled, -inf for a zero), flat in the layout of ``G.tables``.
    plan : ndarray of int64, shape (2, U)
        The message schedule, rows (kind, edge): kind 0 a variable-to-factor update, 1 factor-to-variable.
    n_iter : int
        Largest number of sweeps through ``plan`` (1 for the exact tree plan).
    tol : float
        Stop when the largest change (in probability space) of a factor-to-variable message in a sweep is
        below it.
    damping : float
        Weight of the old message in each factor-to-variable update, in [0, 1), mixed in probability space.
    maxprod : bool
        Max-product instead of sum-product.
    want_logz : bool
        Compute log Z (exact on the tree plan, else the Bethe estimate).
    roots : ndarray of int64, shape (R,)
        One root variable per connected component for the exact two-pass tree plan; empty for loopy BP.
    n_up : int
        Number of updates of the upward pass (the first half of the tree plan); used only with ``roots``.
    G : GraphArrays
        The compiled graph (:class:`fgkin.graph.GraphArrays`); its index arrays are read, its scaled
        tables are not (``lt`` replaces them).
    max_card : int
        Largest variable cardinality of the graph (size of the scratch buffers).
    beliefs : ndarray of float64, shape (B, n_states)
        Output, written in place: the normalised variable beliefs of each set (in probability space).
    fbel : ndarray of float64, shape (B, n_cells) or (B, 0)
        Output, written in place: each set's normalised factor beliefs in the flat layout of ``lt``
        (left unwritten for a set with zero-probability evidence); width 0 for none.
    log_z : ndarray of float64, shape (B,)
        Output: log Z of each set (NaN if not ``want_logz`` or the evidence has probability zero).
    iters : ndarray of int64, shape (B,)
        Output: the sweeps run.
    change : ndarray of float64, shape (B,)
        Output: the largest message change of the last sweep.
    bad : ndarray of int64, shape (B,)
        Output: the first variable whose belief has zero mass (evidence of probability 0), -1 if none.
    """
    for b in range(lev.shape[0]):
        it, ch, bv, lz = _one(lev[b], lt, plan, n_iter, tol, damping, maxprod, want_logz, roots, n_up, G,
                              max_card, beliefs[b], fbel[b])
        iters[b] = it
        change[b] = ch
        bad[b] = bv
        log_z[b] = lz
