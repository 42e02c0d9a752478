"""Numba kernels for belief propagation over a compiled factor graph.

Plain functions over flat arrays, passed as one typed structure ``G``
(:class:`fgkin.graph.GraphArrays`, a namedtuple numba reads field by field;
see :class:`fgkin.graph.CompiledGraph` for the layout). Messages live in probability space and are normalised after
every update, so long chains and large cardinalities cannot underflow; the
table scales are carried in log space for log Z. ``maxprod`` switches the
reduction from sum to max, so one kernel serves both semirings.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ._numba import JIT, PJIT, accumulate_log, advance


@njit(inline="always", **JIT)
def _normalise(buf, lo, hi):
    """Scale buf[lo:hi] to sum 1; return the sum before scaling (0 if all zero)."""
    b = buf[lo:hi]
    s = 0.0
    for k in range(b.shape[0]):
        s += b[k]
    if s > 0.0:
        inv = 1.0 / s
        for k in range(b.shape[0]):
            b[k] *= inv
    return s


@njit(inline="always", **JIT)
def var_to_factor(e, ev, f2v, v2f, G):
    """Message from the variable of edge ``e`` to its factor; returns its normaliser (0 if all zero).

    Parameters
    ----------
    e : int
        The edge.
    ev : ndarray of float64, shape (n_states,)
        Evidence likelihoods of every variable's states, flat (``G.var_off``).
    f2v : ndarray of float64, shape (n_msg,)
        All factor-to-variable messages, flat (edge ``e`` at ``G.edge_off[e]:G.edge_off[e + 1]``); read.
    v2f : ndarray of float64, shape (n_msg,)
        All variable-to-factor messages; the slice of edge ``e`` is overwritten with the new message,
        normalised to sum 1 (all zeros if it has no mass).
    G : GraphArrays
        The compiled graph (:class:`fgkin.graph.GraphArrays`): index arrays, scaled tables, log scales.

    Returns
    -------
    float
        The sum of the message before normalisation (0 if all zero).
    """
    var_off = G.var_off
    var_edge_ptr = G.var_edge_ptr
    var_edges = G.var_edges
    edge_var = G.edge_var
    edge_off = G.edge_off
    v = edge_var[e]
    o = edge_off[e]
    K = edge_off[e + 1] - o
    out = v2f[o:o + K]
    src = ev[var_off[v]:var_off[v] + K]
    first = True
    for i in range(var_edge_ptr[v], var_edge_ptr[v + 1]):
        e2 = var_edges[i]
        if e2 != e:
            inc = f2v[edge_off[e2]:edge_off[e2] + K]
            if first:   # the copy of the evidence fused with the first product
                for k in range(K):
                    out[k] = src[k] * inc[k]
                first = False
            else:
                for k in range(K):
                    out[k] *= inc[k]
    if first:
        for k in range(K):
            out[k] = src[k]
    return _normalise(v2f, o, o + K)


@njit(**JIT)
def _gather_nonzero(f, skip, v2f, G, nz, cnt, sstride, soff):
    """Nonzero states of the incoming messages of factor f (all slots but ``skip``)."""
    fac_edge_ptr = G.fac_edge_ptr
    edge_off = G.edge_off
    edge_stride = G.edge_stride
    m = 0
    for e in range(fac_edge_ptr[f], fac_edge_ptr[f + 1]):
        if e == skip:
            continue
        o = edge_off[e]
        c = 0
        for k in range(edge_off[e + 1] - o):
            if v2f[o + k] != 0.0:
                nz[m, c] = k
                c += 1
        cnt[m] = c
        sstride[m] = edge_stride[e]
        soff[m] = o
        m += 1
    return m


@njit(inline="always", **JIT)
def _pairwise_dense(f, t, v2f, out, maxprod, G):
    """Message of a pairwise factor f along edge t into ``out[:K_t]`` when the
    incoming message is mostly non-zero: a contiguous, vectorisable loop (dot
    products or axpys over table rows). Returns False (nothing written) for
    other factors, which :func:`factor_to_var` handles. Inlined into the
    drivers: at small K a function call costs as much as the message."""
    fac_edge_ptr = G.fac_edge_ptr
    fac_tab_off = G.fac_tab_off
    edge_off = G.edge_off
    edge_stride = G.edge_stride
    tables = G.tables
    e0 = fac_edge_ptr[f]
    if fac_edge_ptr[f + 1] - e0 != 2:
        return False
    Kt = edge_off[t + 1] - edge_off[t]
    toff = fac_tab_off[f]
    e = e0 if e0 != t else e0 + 1
    o = edge_off[e]
    Ko = edge_off[e + 1] - o
    so = edge_stride[e]
    n_nz = 0
    msg = v2f[o:o + Ko]
    for j in range(Ko):
        if msg[j] != 0.0:
            n_nz += 1
    if 4 * n_nz < Ko:
        return False
    res = out[:Kt]
    if so == 1:   # target is the first axis: a dot product per target state
        tab = tables[toff:toff + Kt * Ko].reshape((Kt, Ko))
        for x in range(Kt):
            acc = 0.0
            if maxprod:
                for j in range(Ko):
                    val = tab[x, j] * msg[j]
                    if val > acc:
                        acc = val
            else:
                for j in range(Ko):
                    acc += tab[x, j] * msg[j]
            res[x] = acc
    else:         # target is the last axis: axpy over contiguous rows
        tab = tables[toff:toff + Kt * Ko].reshape((Ko, Kt))
        for x in range(Kt):
            res[x] = 0.0
        for j in range(Ko):
            w = msg[j]
            if w == 0.0:
                continue
            if maxprod:
                for x in range(Kt):
                    val = tab[j, x] * w
                    if val > res[x]:
                        res[x] = val
            else:
                for x in range(Kt):
                    res[x] += tab[j, x] * w
    return True


@njit(**JIT)
def factor_to_var(f, t, v2f, out, maxprod, G, nz, cnt, pos, sstride, soff):
    """Message from factor f along edge t into ``out[:K_t]`` (unnormalised).

    Only configurations whose incoming messages are non-zero are visited, so
    hard or population-coded evidence makes the cost proportional to the
    number of active states rather than to the table size. Drivers call
    :func:`_factor_message`, which tries the dense pairwise path first.

    Parameters
    ----------
    f : int
        The factor.
    t : int
        The target edge (one of ``f``'s).
    v2f : ndarray of float64, shape (n_msg,)
        All variable-to-factor messages, flat (edge ``e`` at ``G.edge_off[e]:G.edge_off[e + 1]``); read.
    out : ndarray of float64, shape (>= K_t,)
        Output: its first ``K_t`` entries (the target variable's cardinality) are overwritten with the
        unnormalised message.
    maxprod : bool
        Max-product (maximum over configurations) instead of sum-product.
    G : GraphArrays
        The compiled graph (:class:`fgkin.graph.GraphArrays`): index arrays, scaled tables, log scales.
    nz : ndarray of int64, shape (max_arity, max_card)
        Scratch: the nonzero states of each incoming message.
    cnt, pos, sstride, soff : ndarray of int64, shape (max_arity,)
        Scratch: per incoming slot, its number of nonzero states, the current position among them, its
        table stride and its message offset.
    """
    fac_edge_ptr = G.fac_edge_ptr
    fac_tab_off = G.fac_tab_off
    edge_off = G.edge_off
    edge_stride = G.edge_stride
    tables = G.tables
    Kt = edge_off[t + 1] - edge_off[t]
    st = edge_stride[t]
    toff = fac_tab_off[f]
    for x in range(Kt):
        out[x] = 0.0
    m = _gather_nonzero(f, t, v2f, G, nz, cnt, sstride, soff)
    for j in range(m):
        if cnt[j] == 0:
            return
        pos[j] = 0
    # Innermost loop: the contiguous slot (stride 1) when the target is not the
    # last axis, as a dot product; otherwise the target itself, as an axpy.
    inner = -1
    if st != 1 and m > 0 and sstride[m - 1] == 1:
        inner = m - 1
    n_outer = m if inner < 0 else m - 1
    while True:
        base = toff
        w = 1.0
        for j in range(n_outer):
            s = nz[j, pos[j]]
            base += s * sstride[j]
            w *= v2f[soff[j] + s]
        if inner >= 0:
            K_in = cnt[inner]
            o_in = soff[inner]
            dense = K_in == edge_off[fac_edge_ptr[f + 1]] - o_in
            for x in range(Kt):
                row0 = base + x * st
                acc = 0.0
                if dense:
                    row = tables[row0:row0 + K_in]
                    msg = v2f[o_in:o_in + K_in]
                    if maxprod:
                        for k in range(K_in):
                            acc = max(acc, row[k] * msg[k])
                    else:
                        for k in range(K_in):
                            acc += row[k] * msg[k]
                else:
                    for c in range(K_in):
                        k = nz[inner, c]
                        val = tables[row0 + k] * v2f[o_in + k]
                        if maxprod:
                            acc = max(acc, val)
                        else:
                            acc += val
                if maxprod:
                    out[x] = max(out[x], acc * w)
                else:
                    out[x] += acc * w
        elif maxprod:
            for x in range(Kt):
                val = tables[base + x * st] * w
                if val > out[x]:
                    out[x] = val
        else:
            for x in range(Kt):
                out[x] += tables[base + x * st] * w
        if not advance(pos, cnt, n_outer):
            break


@njit(inline="always", **JIT)
def _scratch(max_arity, max_card):
    """Work buffers of one message computation: (nz, cnt, pos, sstride, soff, new)."""
    return (np.empty((max_arity, max_card), np.int64), np.empty(max_arity, np.int64),
            np.empty(max_arity, np.int64), np.empty(max_arity, np.int64), np.empty(max_arity, np.int64),
            np.empty(max_card))


@njit(inline="always", **JIT)
def _factor_message(f, t, v2f, out, maxprod, G, nz, cnt, pos, sstride, soff):
    """Factor-to-variable message into ``out``: the dense pairwise path
    (inlined) when it applies, else :func:`factor_to_var`."""
    if not _pairwise_dense(f, t, v2f, out, maxprod, G):
        factor_to_var(f, t, v2f, out, maxprod, G, nz, cnt, pos, sstride, soff)


@njit(inline="always", **JIT)
def _store_message(new, msg, damping, track):
    """Normalise ``new`` into ``msg`` (damped towards the old message when
    ``damping > 0``); returns (normaliser, largest change, or 0 if not ``track``)."""
    K = msg.shape[0]
    s = 0.0
    for k in range(K):
        s += new[k]
    change = 0.0
    if s <= 0.0:
        msg[:] = 0.0
        return s, change
    inv = 1.0 / s
    if damping > 0.0:
        for k in range(K):
            val = (1.0 - damping) * new[k] * inv + damping * msg[k]
            change = max(change, abs(val - msg[k]))
            msg[k] = val
    elif track:
        for k in range(K):
            val = new[k] * inv
            change = max(change, abs(val - msg[k]))
            msg[k] = val
    else:
        for k in range(K):
            msg[k] = new[k] * inv
    return s, change


@njit(**JIT)
def factor_energy(f, v2f, G, nz, cnt, pos, sstride, soff, logbuf):
    """(s1, s2) = (sum psi*w, sum psi*w*log w), w the product of incoming messages.

    The last slot is the inner loop; logs of message entries are taken once
    per entry (``logbuf``), never per table cell.

    Parameters
    ----------
    f : int
        The factor.
    v2f : ndarray of float64, shape (n_msg,)
        All variable-to-factor messages, flat (edge ``e`` at ``G.edge_off[e]:G.edge_off[e + 1]``); read.
    G : GraphArrays
        The compiled graph (:class:`fgkin.graph.GraphArrays`): index arrays, scaled tables, log scales.
    nz : ndarray of int64, shape (max_arity, max_card)
        Scratch: the nonzero states of each incoming message.
    cnt, pos, sstride, soff : ndarray of int64, shape (max_arity,)
        Scratch: per incoming slot, its number of nonzero states, the current position among them, its
        table stride and its message offset.
    logbuf : ndarray of float64, shape (>= max_card,)
        Scratch: logs of the last slot's message entries.

    Returns
    -------
    s1, s2 : float
        ``sum psi * w`` and ``sum psi * w * log w`` over the table's cells (``psi`` the scaled table of
        ``G.tables``); both 0 if an incoming message is all zero.
    """
    fac_edge_ptr = G.fac_edge_ptr
    fac_tab_off = G.fac_tab_off
    edge_off = G.edge_off
    tables = G.tables
    m = _gather_nonzero(f, -1, v2f, G, nz, cnt, sstride, soff)
    for j in range(m):
        if cnt[j] == 0:
            return 0.0, 0.0
        pos[j] = 0
    last = m - 1
    o_last = soff[last]
    K_last = edge_off[fac_edge_ptr[f + 1]] - o_last
    for k in range(K_last):
        val = v2f[o_last + k]
        logbuf[k] = np.log(val) if val > 0.0 else 0.0
    s_last = sstride[last]
    toff = fac_tab_off[f]
    s1 = 0.0
    s2 = 0.0
    while True:
        base = toff
        w = 1.0
        lw = 0.0
        for j in range(last):
            s = nz[j, pos[j]]
            base += s * sstride[j]
            val = v2f[soff[j] + s]
            w *= val
            lw += np.log(val)
        for c in range(cnt[last]):
            s = nz[last, c]
            pw = tables[base + s * s_last] * w * v2f[o_last + s]
            s1 += pw
            s2 += pw * (lw + logbuf[s])
        if not advance(pos, cnt, last):
            break
    return s1, s2


@njit(**JIT)
def factor_belief(f, v2f, out, G, nz, cnt, pos, sstride, soff):
    """Normalised belief psi_f * prod(incoming) of factor f, written into ``out`` (its table layout).

    Parameters
    ----------
    f : int
        The factor.
    v2f : ndarray of float64, shape (n_msg,)
        All variable-to-factor messages, flat (edge ``e`` at ``G.edge_off[e]:G.edge_off[e + 1]``); read.
    out : ndarray of float64, shape (n_cells_f,)
        Output, overwritten: the belief over the factor's table cells in C order (its slice
        ``G.fac_tab_off[f]:G.fac_tab_off[f + 1]`` of a flat factor-belief vector), normalised to sum 1,
        all zeros if it has no mass.
    G : GraphArrays
        The compiled graph (:class:`fgkin.graph.GraphArrays`): index arrays, scaled tables, log scales.
    nz : ndarray of int64, shape (max_arity, max_card)
        Scratch: the nonzero states of each incoming message.
    cnt, pos, sstride, soff : ndarray of int64, shape (max_arity,)
        Scratch: per incoming slot, its number of nonzero states, the current position among them, its
        table stride and its message offset.
    """
    fac_tab_off = G.fac_tab_off
    tables = G.tables
    m = _gather_nonzero(f, -1, v2f, G, nz, cnt, sstride, soff)
    out[:] = 0.0
    for j in range(m):
        if cnt[j] == 0:
            return
        pos[j] = 0
    toff = fac_tab_off[f]
    total = 0.0
    while True:
        base = 0
        w = 1.0
        for j in range(m):
            s = nz[j, pos[j]]
            base += s * sstride[j]
            w *= v2f[soff[j] + s]
        val = tables[toff + base] * w
        out[base] = val
        total += val
        if not advance(pos, cnt, m):
            break
    if total > 0.0:
        out /= total


@njit(**JIT)
def bp_single(ev, f2v, v2f, belief, fbel, plan, n_iter, tol, damping, maxprod, want_logz, tree_roots, n_up, G,
              max_arity, max_card):
    """Run BP for one evidence vector ``ev`` (length n_states).

    ``tree_roots`` (non-empty only for the exact two-pass tree plan, whose
    first ``n_up`` updates are the upward pass) lists one root variable per component: log
    Z is then the sum of the logs of the upward messages' normalisers plus
    the log of each root's unnormalised belief mass, exact and nearly free.
    Otherwise log Z is the Bethe estimate.

    Returns (iterations, max_change, bad_variable, log_z): ``bad_variable`` is
    -1 unless some variable's belief is all zero (evidence of probability 0).

    Parameters
    ----------
    ev : ndarray of float64, shape (n_states,)
        Evidence likelihoods of every variable's states, flat (``G.var_off``).
    f2v : ndarray of float64, shape (n_msg,)
        The starting factor-to-variable messages (each edge's normalised); updated in place to the final ones.
    v2f : ndarray of float64, shape (n_msg,)
        Scratch: the variable-to-factor messages (left holding the last ones computed).
    belief : ndarray of float64, shape (n_states,)
        Output, overwritten: the normalised beliefs of every variable.
    fbel : ndarray of float64, shape (n_cells,) or (0,)
        Output: the normalised factor beliefs in the flat layout of ``G.tables`` (written only if the
        evidence has nonzero probability); empty for none.
    plan : ndarray of int64, shape (2, U)
        The message schedule, rows (kind, edge): kind 0 a variable-to-factor update, 1 factor-to-variable
        (``CompiledGraph.tree_sched``, ``seq_sched`` or ``flood_sched``, or a pruned tree plan).
    n_iter : int
        Largest number of sweeps through ``plan`` (1 for the exact tree plan; 0 computes beliefs and log Z
        from the starting messages).
    tol : float
        Stop when the largest change of a factor-to-variable message in a sweep is below it.
    damping : float
        Weight of the old message in each factor-to-variable update, in [0, 1).
    maxprod : bool
        Max-product instead of sum-product.
    want_logz : bool
        Compute log Z (exact on the tree plan, else the Bethe estimate).
    tree_roots : ndarray of int64, shape (R,)
        One root variable per connected component for the exact two-pass tree plan; empty for loopy BP.
    n_up : int
        Number of updates of the upward pass (the first half of the tree plan); used only with
        ``tree_roots``.
    G : GraphArrays
        The compiled graph (:class:`fgkin.graph.GraphArrays`): index arrays, scaled tables, log scales.
    max_arity, max_card : int
        Largest factor arity and variable cardinality of the graph (sizes of the scratch buffers).

    Returns
    -------
    iterations : int
        The sweeps run.
    max_change : float
        The largest message change of the last sweep (0 on the tree plan without damping: not tracked).
    bad_variable : int
        The first variable whose belief has zero mass, -1 if none.
    log_z : float
        log Z, NaN if not ``want_logz`` or ``bad_variable >= 0``.
    """
    var_off = G.var_off
    var_edge_ptr = G.var_edge_ptr
    var_edges = G.var_edges
    fac_edge_ptr = G.fac_edge_ptr
    fac_tab_off = G.fac_tab_off
    edge_var = G.edge_var
    edge_fac = G.edge_fac
    edge_off = G.edge_off
    log_scale = G.log_scale
    tree = tree_roots.shape[0] > 0
    log_c = 0.0
    prod_c = 1.0
    nz, cnt, pos, sstride, soff, new = _scratch(max_arity, max_card)
    E = edge_var.shape[0]
    belief_mass = np.empty(var_off.shape[0] - 1)
    U = plan.shape[1]
    it = 0
    change = np.inf
    while it < n_iter:
        it += 1
        change = 0.0
        for u in range(U):
            e = plan[1, u]
            if plan[0, u] == 0:
                c = var_to_factor(e, ev, f2v, v2f, G)
                if tree and u < n_up and c > 0.0:
                    prod_c, log_c = accumulate_log(prod_c, log_c, c)
            else:
                _factor_message(edge_fac[e], e, v2f, new, maxprod, G, nz, cnt, pos, sstride, soff)
                o = edge_off[e]
                s, c = _store_message(new, f2v[o:o + edge_off[e + 1] - o], damping, not tree)
                change = max(change, c)
                if tree and u < n_up and s > 0.0:
                    prod_c, log_c = accumulate_log(prod_c, log_c, s)
        if change < tol:
            break
    log_c += np.log(prod_c)
    # beliefs
    bad = -1
    V = var_off.shape[0] - 1
    for v in range(V):
        lo = var_off[v]
        hi = var_off[v + 1]
        bv = belief[lo:hi]
        src = ev[lo:hi]
        for k in range(hi - lo):
            bv[k] = src[k]
        for i in range(var_edge_ptr[v], var_edge_ptr[v + 1]):
            inc = f2v[edge_off[var_edges[i]]:edge_off[var_edges[i]] + hi - lo]
            for k in range(hi - lo):
                bv[k] *= inc[k]
        mass = _normalise(belief, lo, hi)
        if mass <= 0.0 and bad < 0:
            bad = v
        if tree:
            belief_mass[v] = mass
    log_z = np.nan
    if fbel.shape[0] > 0 or (want_logz and not tree):
        for e in range(E):
            var_to_factor(e, ev, f2v, v2f, G)
    if fbel.shape[0] > 0 and bad < 0:
        for f in range(fac_edge_ptr.shape[0] - 1):
            factor_belief(f, v2f, fbel[fac_tab_off[f]:fac_tab_off[f + 1]], G, nz, cnt, pos, sstride, soff)
    if want_logz and bad < 0 and tree:
        log_z = log_c
        for f in range(log_scale.shape[0]):
            log_z += log_scale[f]
        for i in range(tree_roots.shape[0]):
            log_z += np.log(belief_mass[tree_roots[i]])
    elif want_logz and bad < 0:
        log_z = 0.0
        for f in range(fac_edge_ptr.shape[0] - 1):
            s1, s2 = factor_energy(f, v2f, G, nz, cnt, pos, sstride, soff, new)
            if s1 <= 0.0:
                log_z = -np.inf
                break
            log_z += log_scale[f] + np.log(s1) - s2 / s1
        if np.isfinite(log_z):
            for v in range(V):
                d = var_edge_ptr[v + 1] - var_edge_ptr[v]
                for k in range(var_off[v], var_off[v + 1]):
                    b = belief[k]
                    if b > 0.0:
                        log_z += (d - 1) * b * np.log(b) + b * np.log(ev[k])
    return it, change, bad, log_z


@njit(**PJIT)
def flood_parallel(ev, f2v, n_iter, tol, damping, maxprod, n_chunks, G, max_arity, max_card):
    """Flooding BP for one evidence vector with every sweep split across threads.

    Each sweep computes all variable-to-factor messages from the current
    factor-to-variable ones, then all factor-to-variable messages in
    ``n_chunks`` contiguous blocks of edges run in parallel (each edge writes
    only its own slice; each block has its own scratch buffers). Updates
    ``f2v`` in place; returns (iterations, largest change of the last sweep).

    Parameters
    ----------
    ev : ndarray of float64, shape (n_states,)
        Evidence likelihoods of every variable's states, flat (``G.var_off``).
    f2v : ndarray of float64, shape (n_msg,)
        The starting factor-to-variable messages (each edge's normalised); updated in place to the final ones.
    n_iter : int
        Largest number of sweeps.
    tol : float
        Stop when the largest message change of a sweep is below it.
    damping : float
        Weight of the old message in each update, in [0, 1).
    maxprod : bool
        Max-product instead of sum-product.
    n_chunks : int
        Number of blocks of edges the factor-to-variable half of a sweep is split into.
    G : GraphArrays
        The compiled graph (:class:`fgkin.graph.GraphArrays`): index arrays, scaled tables, log scales.
    max_arity, max_card : int
        Largest factor arity and variable cardinality of the graph (sizes of the scratch buffers).

    Returns
    -------
    iterations : int
        The sweeps run.
    change : float
        The largest message change of the last sweep.
    """
    edge_var = G.edge_var
    edge_fac = G.edge_fac
    edge_off = G.edge_off
    E = edge_var.shape[0]
    M = edge_off[E]
    v2f = np.empty(M)
    ch = np.zeros(E)
    it = 0
    change = np.inf
    while it < n_iter:
        it += 1
        for e in prange(E):
            var_to_factor(e, ev, f2v, v2f, G)
        for c in prange(n_chunks):
            nz, cnt, pos, sstride, soff, new = _scratch(max_arity, max_card)
            for e in range(c * E // n_chunks, (c + 1) * E // n_chunks):
                _factor_message(edge_fac[e], e, v2f, new, maxprod, G, nz, cnt, pos, sstride, soff)
                o = edge_off[e]
                ch[e] = _store_message(new, f2v[o:o + edge_off[e + 1] - o], damping, True)[1]
        change = 0.0
        for e in range(E):
            change = max(change, ch[e])
        if change < tol:
            break
    return it, change


@njit(inline="always", **JIT)
def _bp_query(b, evidence, plan, n_iter, tol, damping, maxprod, want_logz, tree_roots, n_up, G, max_arity, max_card,
              beliefs, fbel, log_z, iters, change, bad, init_f2v):
    """BP for evidence set b of a batch (the body shared by :func:`bp_batch` and :func:`bp_serial`)."""
    edge_var = G.edge_var
    edge_off = G.edge_off
    M = edge_off[edge_off.shape[0] - 1]
    f2v = np.empty(M)
    if init_f2v.shape[0] > 0:
        f2v[:] = init_f2v[b]
    else:
        for e in range(edge_var.shape[0]):
            o = edge_off[e]
            K = edge_off[e + 1] - o
            for k in range(K):
                f2v[o + k] = 1.0 / K
    v2f = np.empty(M)
    it, ch, bv, lz = bp_single(evidence[b], f2v, v2f, beliefs[b], fbel[b], plan, n_iter, tol, damping,
                               maxprod, want_logz, tree_roots, n_up, G, max_arity, max_card)
    iters[b] = it
    change[b] = ch
    bad[b] = bv
    log_z[b] = lz


@njit(**PJIT)
def bp_batch(evidence, plan, n_iter, tol, damping, maxprod, want_logz, tree_roots, n_up, G, max_arity, max_card,
             beliefs, fbel, log_z, iters, change, bad, init_f2v):
    """BP for B evidence vectors at once, the batch dimension in parallel.

    ``init_f2v`` (B, n_msg) gives starting factor-to-variable messages (with
    ``n_iter = 0``: final ones, for beliefs and log Z); empty means uniform.

    Parameters
    ----------
    evidence : ndarray of float64, shape (B, n_states)
        Evidence likelihoods, one row per evidence set over the flat states of all variables (``G.var_off``).
    plan : ndarray of int64, shape (2, U)
        The message schedule, rows (kind, edge): kind 0 a variable-to-factor update, 1 factor-to-variable
        (``CompiledGraph.tree_sched``, ``seq_sched`` or ``flood_sched``, or a pruned tree plan).
    n_iter : int
        Largest number of sweeps through ``plan`` (1 for the exact tree plan; 0 computes beliefs and log Z
        from the starting messages).
    tol : float
        Stop when the largest change of a factor-to-variable message in a sweep is below it.
    damping : float
        Weight of the old message in each factor-to-variable update, in [0, 1).
    maxprod : bool
        Max-product instead of sum-product.
    want_logz : bool
        Compute log Z (exact on the tree plan, else the Bethe estimate).
    tree_roots : ndarray of int64, shape (R,)
        One root variable per connected component for the exact two-pass tree plan; empty for loopy BP.
    n_up : int
        Number of updates of the upward pass (the first half of the tree plan); used only with
        ``tree_roots``.
    G : GraphArrays
        The compiled graph (:class:`fgkin.graph.GraphArrays`): index arrays, scaled tables, log scales.
    max_arity, max_card : int
        Largest factor arity and variable cardinality of the graph (sizes of the scratch buffers).
    beliefs : ndarray of float64, shape (B, n_states)
        Output, written in place: the normalised variable beliefs of each set.
    fbel : ndarray of float64, shape (B, n_cells) or (B, 0)
        Output, written in place: each set's normalised factor beliefs in the flat layout of ``G.tables``
        (left unwritten for a set with zero-probability evidence); width 0 for none.
    log_z : ndarray of float64, shape (B,)
        Output: log Z of each set (NaN if not ``want_logz`` or the evidence has probability zero).
    iters : ndarray of int64, shape (B,)
        Output: the sweeps run.
    change : ndarray of float64, shape (B,)
        Output: the largest message change of the last sweep.
    bad : ndarray of int64, shape (B,)
        Output: the first variable whose belief has zero mass (evidence of probability 0), -1 if none.
    init_f2v : ndarray of float64, shape (B, n_msg) or (0, n_msg)
        Starting factor-to-variable messages of each set (read only); no rows for uniform ones.
    """
    for b in prange(evidence.shape[0]):
        _bp_query(b, evidence, plan, n_iter, tol, damping, maxprod, want_logz, tree_roots, n_up, G, max_arity,
                  max_card, beliefs, fbel, log_z, iters, change, bad, init_f2v)


@njit(**JIT)
def bp_serial(evidence, plan, n_iter, tol, damping, maxprod, want_logz, tree_roots, n_up, G, max_arity, max_card,
              beliefs, fbel, log_z, iters, change, bad, init_f2v):
    """:func:`bp_batch` on the calling thread: for a single query, where waking
    the thread pool for one iteration costs more than a short chain (and much
    more on a loaded machine).

    Parameters
    ----------
    evidence : ndarray of float64, shape (B, n_states)
        Evidence likelihoods, one row per evidence set over the flat states of all variables (``G.var_off``).
    plan : ndarray of int64, shape (2, U)
        The message schedule, rows (kind, edge): kind 0 a variable-to-factor update, 1 factor-to-variable
        (``CompiledGraph.tree_sched``, ``seq_sched`` or ``flood_sched``, or a pruned tree plan).
    n_iter : int
        Largest number of sweeps through ``plan`` (1 for the exact tree plan; 0 computes beliefs and log Z
        from the starting messages).
    tol : float
        Stop when the largest change of a factor-to-variable message in a sweep is below it.
    damping : float
        Weight of the old message in each factor-to-variable update, in [0, 1).
    maxprod : bool
        Max-product instead of sum-product.
    want_logz : bool
        Compute log Z (exact on the tree plan, else the Bethe estimate).
    tree_roots : ndarray of int64, shape (R,)
        One root variable per connected component for the exact two-pass tree plan; empty for loopy BP.
    n_up : int
        Number of updates of the upward pass (the first half of the tree plan); used only with
        ``tree_roots``.
    G : GraphArrays
        The compiled graph (:class:`fgkin.graph.GraphArrays`): index arrays, scaled tables, log scales.
    max_arity, max_card : int
        Largest factor arity and variable cardinality of the graph (sizes of the scratch buffers).
    beliefs : ndarray of float64, shape (B, n_states)
        Output, written in place: the normalised variable beliefs of each set.
    fbel : ndarray of float64, shape (B, n_cells) or (B, 0)
        Output, written in place: each set's normalised factor beliefs in the flat layout of ``G.tables``
        (left unwritten for a set with zero-probability evidence); width 0 for none.
    log_z : ndarray of float64, shape (B,)
        Output: log Z of each set (NaN if not ``want_logz`` or the evidence has probability zero).
    iters : ndarray of int64, shape (B,)
        Output: the sweeps run.
    change : ndarray of float64, shape (B,)
        Output: the largest message change of the last sweep.
    bad : ndarray of int64, shape (B,)
        Output: the first variable whose belief has zero mass (evidence of probability 0), -1 if none.
    init_f2v : ndarray of float64, shape (B, n_msg) or (0, n_msg)
        Starting factor-to-variable messages of each set (read only); no rows for uniform ones.
    """
    for b in range(evidence.shape[0]):
        _bp_query(b, evidence, plan, n_iter, tol, damping, maxprod, want_logz, tree_roots, n_up, G, max_arity,
                  max_card, beliefs, fbel, log_z, iters, change, bad, init_f2v)


@njit(**JIT)
def argmax_states(beliefs, var_off, idx):
    """Each query's most probable state of each variable in ``idx``, in one pass.

    ``np.argmax`` over every variable's columns (the first maximum; a NaN
    counts as the maximum, as in numpy), without a numpy call per variable.

    Parameters
    ----------
    beliefs : ndarray of float64, shape (B, n_states)
        (Max-)marginals of all variables side by side.
    var_off : ndarray of int64, shape (V + 1,)
        Offsets of each variable's states.
    idx : ndarray of int64, shape (n,)
        The variables wanted.

    Returns
    -------
    ndarray of int64, shape (B, n)
        The state index of each wanted variable per query.
    """
    B = beliefs.shape[0]
    out = np.empty((B, idx.shape[0]), np.int64)
    for b in range(B):
        row = beliefs[b]
        for j in range(idx.shape[0]):
            lo = var_off[idx[j]]
            hi = var_off[idx[j] + 1]
            best = 0
            top = row[lo]
            if top == top:
                for k in range(1, hi - lo):
                    x = row[lo + k]
                    if x != x:   # NaN: numpy's argmax returns the first one
                        best = k
                        break
                    if x > top:
                        best = k
                        top = x
            out[b, j] = best
    return out
