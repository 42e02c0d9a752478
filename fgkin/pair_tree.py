"""Two-pass BP for one query on a forest of unary and pairwise factors, variable to variable.

The generic kernel (:func:`fgkin.kernels.bp_single`) runs the tree plan one
edge message at a time: a variable-to-factor message, its normalisation, the
factor-to-variable message, its normalisation, each looked up through the
edge arrays. At small cardinalities (K = 15) that bookkeeping costs as much
as the arithmetic. On forests whose factors are all unary or pairwise (chains,
HMMs, the kinematic trees) this kernel instead walks the variables in
breadth-first order, as a hand-written forward-backward does: unary tables
are folded into each variable's local potential once, the upward pass sends
one message per variable to its parent (a dot product or an axpy over the
pairwise table's contiguous rows), and the downward pass one per variable to
each child, with the parent's other children's messages multiplied in.
Messages are normalised to sum 1 and the normalisers summed in log space, so
log Z is exact and nothing underflows on long chains. Answers equal the
generic kernel's (same normalisation, same semiring switch ``maxprod``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ._numba import JIT, accumulate_log

#: Nodes with more children than this take the generic kernel (the downward
#: pass multiplies the other children's messages per child: degree^2 work).
MAX_CHILDREN = 16


class PairPlan(NamedTuple):
    """Breadth-first walk of a pairwise forest (one typed argument for the kernel).

    Attributes
    ----------
    order : ndarray of int64, shape (V,)
        Variables, parents before children, component by component.
    parent : ndarray of int64, shape (V,)
        Parent variable, or -1 for roots.
    ptab : ndarray of int64, shape (V,)
        Offset in the tables of the pairwise factor to the parent.
    child_first : ndarray of int64, shape (V,)
        1 if the variable is axis 0 of that table, (K_v, K_parent).
    ch_ptr, ch : ndarray of int64
        CSR list of the children of each variable.
    un_ptr, un_tab : ndarray of int64
        CSR list of the table offsets of each variable's unary factors.
    upo : ndarray of int64, shape (V + 1,)
        Offsets of each variable's upward message (length K_parent).
    """

    order: np.ndarray      # (V,) variables, parents before children, component by component
    parent: np.ndarray     # (V,) parent variable or -1 for roots
    ptab: np.ndarray       # (V,) offset in tables of the pairwise factor to the parent
    child_first: np.ndarray  # (V,) 1 if the variable is axis 0 of that table, (K_v, K_parent)
    ch_ptr: np.ndarray     # (V+1,) CSR over ch: children of each variable
    ch: np.ndarray
    un_ptr: np.ndarray     # (V+1,) CSR over un_tab: unary factors of each variable
    un_tab: np.ndarray     # offsets in tables of those unary factors
    upo: np.ndarray        # (V+1,) offsets of each variable's upward message (length K_parent)


def plan(cg):
    """The fast pairwise-tree plan of a compiled graph.

    Parameters
    ----------
    cg : CompiledGraph
        The compiled graph.

    Returns
    -------
    PairPlan or None
        None when the fast path does not apply (cycles, a factor of arity
        > 2, a variable with more than :data:`MAX_CHILDREN` children).
    """
    if not cg.is_forest:
        return None
    arity = np.diff(cg.fac_edge_ptr)
    if np.any(arity > 2):
        return None
    V = cg.n_vars
    card = cg.var_card
    nbrs = [[] for _ in range(V)]
    unary = [[] for _ in range(V)]
    for f in range(len(arity)):
        e0 = cg.fac_edge_ptr[f]
        off = int(cg.fac_tab_off[f])
        if arity[f] == 1:
            unary[int(cg.edge_var[e0])].append(off)
        else:
            a, b = int(cg.edge_var[e0]), int(cg.edge_var[e0 + 1])   # table (K_a, K_b) in C order
            nbrs[a].append((b, off, 1))   # (neighbour, table offset, 1 if this variable is axis 0)
            nbrs[b].append((a, off, 0))
    order, parent = [], np.full(V, -1, np.int64)
    ptab = np.zeros(V, np.int64)
    child_first = np.zeros(V, np.int64)
    children = [[] for _ in range(V)]
    seen = np.zeros(V, bool)
    for r in range(V):
        if seen[r]:
            continue
        seen[r] = True
        queue = [r]
        head = 0
        while head < len(queue):
            v = queue[head]
            head += 1
            order.append(v)
            for u, off, v_is_axis0 in nbrs[v]:
                if not seen[u]:
                    seen[u] = True
                    parent[u] = v
                    ptab[u] = off
                    child_first[u] = 1 - v_is_axis0
                    children[v].append(u)
                    queue.append(u)
    if max((len(c) for c in children), default=0) > MAX_CHILDREN:
        return None
    ch_ptr = np.concatenate([[0], np.cumsum([len(c) for c in children])]).astype(np.int64)
    ch = np.array([u for c in children for u in c], dtype=np.int64)
    un_ptr = np.concatenate([[0], np.cumsum([len(u) for u in unary])]).astype(np.int64)
    un_tab = np.array([o for u in unary for o in u], dtype=np.int64)
    upk = np.array([card[parent[v]] if parent[v] >= 0 else 0 for v in range(V)], dtype=np.int64)
    upo = np.concatenate([[0], np.cumsum(upk)]).astype(np.int64)
    return PairPlan(np.array(order, dtype=np.int64), parent, ptab, child_first, ch_ptr, ch, un_ptr, un_tab, upo)


@njit(inline="always", **JIT)
def _norm(buf, lo, hi):
    s = 0.0
    for k in range(lo, hi):
        s += buf[k]
    if s > 0.0:
        inv = 1.0 / s
        for k in range(lo, hi):
            buf[k] *= inv
    return s


@njit(inline="always", **JIT)
def _send_sum(tables, toff, src_first, Ks, Kd, src, so, dst, do):
    """dst[do:do+Kd] = sum over the source state of table * src[so:so+Ks]; the table is
    (Ks, Kd) when ``src_first`` else (Kd, Ks), C order."""
    x_in = src[so:so + Ks]
    out = dst[do:do + Kd]
    if src_first:   # rows are source states: axpy over contiguous rows
        tab = tables[toff:toff + Ks * Kd].reshape((Ks, Kd))
        out[:] = 0.0
        for j in range(Ks):
            w = x_in[j]
            if w != 0.0:
                row = tab[j]
                for x in range(Kd):
                    out[x] += row[x] * w
    else:           # rows are destination states: a dot product per state
        tab = tables[toff:toff + Ks * Kd].reshape((Kd, Ks))
        for x in range(Kd):
            row = tab[x]
            acc = 0.0
            for j in range(Ks):
                acc += row[j] * x_in[j]
            out[x] = acc


@njit(inline="always", **JIT)
def _send_max(tables, toff, src_first, Ks, Kd, src, so, dst, do):
    """:func:`_send_sum` with max in place of the sum (max-product)."""
    x_in = src[so:so + Ks]
    out = dst[do:do + Kd]
    if src_first:
        tab = tables[toff:toff + Ks * Kd].reshape((Ks, Kd))
        out[:] = 0.0
        for j in range(Ks):
            w = x_in[j]
            if w != 0.0:
                row = tab[j]
                for x in range(Kd):
                    out[x] = max(out[x], row[x] * w)
    else:
        tab = tables[toff:toff + Ks * Kd].reshape((Kd, Ks))
        for x in range(Kd):
            row = tab[x]
            acc = 0.0
            for j in range(Ks):
                acc = max(acc, row[j] * x_in[j])
            out[x] = acc


@njit(inline="always", **JIT)
def _send(tables, toff, src_first, Ks, Kd, src, so, dst, do, maxprod):
    """One message through a pairwise table, the semiring chosen once per message."""
    if maxprod:
        _send_max(tables, toff, src_first, Ks, Kd, src, so, dst, do)
    else:
        _send_sum(tables, toff, src_first, Ks, Kd, src, so, dst, do)


@njit(**JIT)
def pair_tree(ev, P, var_off, tables, log_scale, maxprod, want_logz, belief):
    """Beliefs and log Z of a pairwise forest for one evidence vector.

    Parameters
    ----------
    ev : ndarray of float64, shape (n_states,)
        Likelihood of every state of every variable.
    P : PairPlan
        From :func:`plan`.
    var_off : ndarray of int64, shape (V + 1,)
        Offsets of each variable's states.
    tables : ndarray of float64
        The compiled graph's flat tables.
    log_scale : ndarray of float64, shape (F,)
        Log of each table's scale.
    maxprod : bool
        Max-product instead of sum-product.
    want_logz : bool
        Compute log Z.
    belief : ndarray of float64, shape (n_states,)
        Output: normalised beliefs.

    Returns
    -------
    log_z : float
        NaN unless ``want_logz``.
    bad : int
        The first variable whose belief is all zero (evidence of
        probability zero), or -1.
    """
    V = P.order.shape[0]
    S = var_off[V]
    local = np.empty(S)      # evidence times unary tables
    acc = np.empty(S)        # local times the children's upward messages, normalised
    dn = np.empty(S)         # downward message into each variable (ones at roots)
    up = np.empty(P.upo[V])
    maxk = 1
    for v in range(V):
        maxk = max(maxk, var_off[v + 1] - var_off[v])
    excl = np.empty(maxk)
    prod_c = 1.0
    log_c = 0.0
    zero = False
    for v in range(V):
        lo = var_off[v]
        hi = var_off[v + 1]
        u0 = P.un_ptr[v]
        u1 = P.un_ptr[v + 1]
        if u1 == u0:
            for k in range(lo, hi):
                local[k] = ev[k]
                acc[k] = ev[k]
        else:
            t = P.un_tab[u0] - lo
            for k in range(lo, hi):
                local[k] = ev[k] * tables[t + k]
            for i in range(u0 + 1, u1):
                t = P.un_tab[i] - lo
                for k in range(lo, hi):
                    local[k] *= tables[t + k]
            for k in range(lo, hi):
                acc[k] = local[k]
        if P.parent[v] < 0:
            for k in range(lo, hi):
                dn[k] = 1.0
    # upward: children before parents
    for i in range(V - 1, -1, -1):
        c = P.order[i]
        lo = var_off[c]
        hi = var_off[c + 1]
        s = _norm(acc, lo, hi)
        if s > 0.0:
            prod_c, log_c = accumulate_log(prod_c, log_c, s)
        else:
            zero = True
        p = P.parent[c]
        if p < 0:
            continue
        plo = var_off[p]
        Kp = var_off[p + 1] - plo
        o = P.upo[c]
        _send(tables, P.ptab[c], P.child_first[c] == 1, hi - lo, Kp, acc, lo, up, o, maxprod)
        s = 0.0
        for k in range(o, o + Kp):
            s += up[k]
        if s > 0.0:
            prod_c, log_c = accumulate_log(prod_c, log_c, s)
            inv = 1.0 / s
            for k in range(Kp):   # normalise the message and multiply it into the parent, one pass
                m = up[o + k] * inv
                up[o + k] = m
                acc[plo + k] *= m
        else:
            zero = True
            for k in range(Kp):
                acc[plo + k] = 0.0
    # downward: parents before children
    for i in range(V):
        v = P.order[i]
        lo = var_off[v]
        hi = var_off[v + 1]
        K = hi - lo
        for j in range(P.ch_ptr[v], P.ch_ptr[v + 1]):
            c = P.ch[j]
            for k in range(K):
                excl[k] = local[lo + k] * dn[lo + k]
            for j2 in range(P.ch_ptr[v], P.ch_ptr[v + 1]):
                if j2 != j:
                    o2 = P.upo[P.ch[j2]]
                    for k in range(K):
                        excl[k] *= up[o2 + k]
            s = 0.0
            for k in range(K):
                s += excl[k]
            if s > 0.0 and (s < 1e-150 or s > 1e150):   # keep the range; the child's message is normalised anyway
                inv = 1.0 / s
                for k in range(K):
                    excl[k] *= inv
            clo = var_off[c]
            _send(tables, P.ptab[c], P.child_first[c] == 0, K, var_off[c + 1] - clo, excl, 0, dn, clo, maxprod)
            _norm(dn, clo, var_off[c + 1])
    bad = -1
    for v in range(V):
        lo = var_off[v]
        hi = var_off[v + 1]
        s = 0.0
        for k in range(lo, hi):
            b = acc[k] * dn[k]
            belief[k] = b
            s += b
        if s > 0.0:
            inv = 1.0 / s
            for k in range(lo, hi):
                belief[k] *= inv
        elif bad < 0:
            bad = v
    log_z = np.nan
    if want_logz and bad < 0 and not zero:
        log_z = log_c + np.log(prod_c)
        for f in range(log_scale.shape[0]):
            log_z += log_scale[f]
    return log_z, bad
