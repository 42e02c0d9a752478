"""Two-pass BP for one query on a forest of unary and pairwise factors, variable to variable.

The generic kernel (:func:`fgkin.kernels.bp_single`) runs the tree plan one
edge message at a time: a variable-to-factor message, its normalisation, the
factor-to-variable message, its normalisation, each looked up through the
edge arrays. At small cardinalities (K = 15) that bookkeeping costs as much
as the arithmetic. On forests whose factors are all unary or pairwise (chains,
HMMs, the kinematic trees) this kernel instead walks the variables in
breadth-first order, as a hand-written forward-backward does: the upward pass
multiplies each variable's evidence, unary tables and its children's messages
in one pass and sends one message to its parent (a dot product or an axpy
over the pairwise table's contiguous rows), and the downward pass one per
variable to each child, with the parent's other children's messages
multiplied in. Every message's normaliser is summed in log space (upward
messages are scaled by it where they are used, downward ones normalised to
sum 1), so log Z is exact and nothing underflows on long chains; a product
whose message leaves a safe range is normalised first. Each variable's
evidence is read at an offset, so one query passes only its observed
variables' likelihoods (:class:`fgkin.evidence.SparseEvidence`) and a
variable with no evidence, no unary table and one child sends its downward
message on without a product. Answers equal the generic kernel's to rounding
(same semiring switch ``maxprod``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from numba import uint64 as U

from ._numba import JIT, accumulate_log

#: Nodes with more children than this take the generic kernel (the downward
#: pass multiplies the other children's messages per child: degree^2 work).
MAX_CHILDREN = 16


class PairPlan(NamedTuple):
    """Breadth-first walk of a pairwise forest.

    The kernel takes ``packed``, one int64 array that every other field is a
    view of (numba types a named tuple of arrays field by field on every
    call, which costs microseconds; one array costs nothing). The layout is
    fixed by V: see :func:`_unpack`.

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
    packed : ndarray of int64
        All of the above, end to end, in the order order, parent, ptab,
        child_first, ch_ptr, un_ptr, upo, ch, un_tab.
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
    packed: np.ndarray     # all of the above end to end (what the kernel takes)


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
    packed = np.concatenate([np.array(order, dtype=np.int64), parent, ptab, child_first, ch_ptr, un_ptr, upo, ch,
                             un_tab]).astype(np.int64)
    return PairPlan(*_unpack_py(packed, V), packed)


def _unpack_py(packed, V):
    """The fields of :class:`PairPlan` as views of ``packed`` (in the class's field order)."""
    order, parent, ptab, child_first = (packed[i * V:(i + 1) * V] for i in range(4))
    o = 4 * V
    ch_ptr, un_ptr, upo = (packed[o + i * (V + 1):o + (i + 1) * (V + 1)] for i in range(3))
    o += 3 * (V + 1)
    ch = packed[o:o + ch_ptr[V]]
    un_tab = packed[o + ch_ptr[V]:o + ch_ptr[V] + un_ptr[V]]
    return order, parent, ptab, child_first, ch_ptr, ch, un_ptr, un_tab, upo


@njit(inline="always", **JIT)
def _unpack(packed, V):
    """:func:`_unpack_py` in the kernel."""
    order = packed[0:V]
    parent = packed[V:2 * V]
    ptab = packed[2 * V:3 * V]
    child_first = packed[3 * V:4 * V]
    o = 4 * V
    ch_ptr = packed[o:o + V + 1]
    un_ptr = packed[o + V + 1:o + 2 * V + 2]
    upo = packed[o + 2 * V + 2:o + 3 * V + 3]
    o += 3 * V + 3
    ch = packed[o:o + ch_ptr[V]]
    un_tab = packed[o + ch_ptr[V]:o + ch_ptr[V] + un_ptr[V]]
    return order, parent, ptab, child_first, ch_ptr, ch, un_ptr, un_tab, upo


# Every array access in the loops below is ``a[U(offset + k)]``: an unsigned index, which numba does not
# wrap around, so LLVM sees a plain contiguous access and vectorises the inner loops. A signed flat index
# keeps a wrap-around select per access (half the speed); a slice view per row or message costs a
# reference-count increment and decrement each (about 20% of the kernel at K = 15).
@njit(inline="always", **JIT)
def _norm(b, o, K):
    """Scale b[o:o + K] to sum 1; return the sum before scaling (nothing done when it is 0)."""
    s = 0.0
    for k in range(K):
        s += b[U(o + k)]
    if s > 0.0:
        inv = 1.0 / s
        for k in range(K):
            b[U(o + k)] *= inv
    return s


@njit(inline="always", **JIT)
def _send_sum(tables, toff, src_first, x, xo, Ks, out, oo, Kd):
    """out[oo:oo + Kd] = sum over the source state of table * x[xo:xo + Ks]; the table at ``toff`` is
    (Ks, Kd) when ``src_first`` else (Kd, Ks), C order. Returns the sum of the message."""
    s = 0.0
    if src_first:   # rows are source states: axpy over contiguous rows
        for q in range(Kd):
            out[U(oo + q)] = 0.0
        for j in range(Ks):
            w = x[U(xo + j)]
            if w == 0.0:   # (not ``if w != 0.0:`` around the loop, which numba does not vectorise: 3x slower)
                continue
            b = toff + j * Kd
            for q in range(Kd):
                out[U(oo + q)] += tables[U(b + q)] * w
        for q in range(Kd):
            s += out[U(oo + q)]
    else:           # rows are destination states: a dot product per state
        for q in range(Kd):
            b = toff + q * Ks
            acc = 0.0
            for j in range(Ks):
                acc += tables[U(b + j)] * x[U(xo + j)]
            out[U(oo + q)] = acc
            s += acc
    return s


@njit(inline="always", **JIT)
def _send_max(tables, toff, src_first, x, xo, Ks, out, oo, Kd):
    """:func:`_send_sum` with max in place of the sum (max-product)."""
    s = 0.0
    if src_first:
        for q in range(Kd):
            out[U(oo + q)] = 0.0
        for j in range(Ks):
            w = x[U(xo + j)]
            if w == 0.0:
                continue
            b = toff + j * Kd
            for q in range(Kd):
                out[U(oo + q)] = max(out[U(oo + q)], tables[U(b + q)] * w)
        for q in range(Kd):
            s += out[U(oo + q)]
    else:
        for q in range(Kd):
            b = toff + q * Ks
            acc = 0.0
            for j in range(Ks):
                acc = max(acc, tables[U(b + j)] * x[U(xo + j)])
            out[U(oo + q)] = acc
            s += acc
    return s


@njit(inline="always", **JIT)
def _send(tables, toff, src_first, x, xo, Ks, out, oo, Kd, maxprod):
    """One message through a pairwise table, the semiring chosen once per message; returns its sum."""
    if maxprod:
        return _send_max(tables, toff, src_first, x, xo, Ks, out, oo, Kd)
    return _send_sum(tables, toff, src_first, x, xo, Ks, out, oo, Kd)


#: The upward pass sends each variable's product of evidence and incoming messages unnormalised; when a
#: message's sum leaves [1/SAFE, SAFE] the product is normalised first and the message sent again, so
#: nothing loses range (in the common case that saves a pass per variable).
SAFE = 1e30


@njit(inline="always", **JIT)
def _times_unary(tables, un_ptr, un_tab, v, out, oo, K):
    """out[oo:oo + K] *= each unary table of variable v."""
    for i in range(un_ptr[v], un_ptr[v + 1]):
        t = un_tab[i]
        for k in range(K):
            out[U(oo + k)] *= tables[U(t + k)]


@njit(**JIT)
def pair_tree(ev, ev_at, ones_at, plan, var_off, tables, log_scale, maxprod, want_logz):
    """Beliefs and log Z of a pairwise forest for one query.

    Parameters
    ----------
    ev : ndarray of float64
        Likelihoods, each variable's K values contiguous: a dense row over
        all states, or the observed variables' rows after a block of ones
        that every unobserved variable shares (:class:`fgkin.evidence.SparseEvidence`).
    ev_at : ndarray of int64, shape (V,)
        Offset of each variable's likelihood in ``ev`` (``var_off[:-1]`` for
        a dense row).
    ones_at : int
        Offset of the shared block of ones (products with it are skipped),
        or -1.
    plan : ndarray of int64
        ``PairPlan.packed``, from :func:`plan`.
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

    Returns
    -------
    log_z : float
        NaN unless ``want_logz``.
    bad : int
        The first variable whose belief is all zero (evidence of
        probability zero), or -1.
    belief : ndarray of float64, shape (n_states,)
        Normalised beliefs, written over the upward products (one array
        fewer to allocate and touch).
    """
    V = var_off.shape[0] - 1
    order, parent, ptab, child_first, ch_ptr, ch, un_ptr, un_tab, upo = _unpack(plan, V)
    S = var_off[V]
    acc = np.empty(S)        # evidence x unary tables x the children's (normalised) upward messages
    dn = np.empty(S)         # downward message into each variable, normalised (ones at roots)
    up = np.empty(upo[V])  # upward message of each variable to its parent, unnormalised
    inv = np.empty(V)        # 1 / the sum of that message
    maxk = 1
    for v in range(V):
        maxk = max(maxk, var_off[v + 1] - var_off[v])
    ex = np.empty(maxk)      # the product a downward message is sent from
    tmp = np.empty(maxk)     # a scratch target: accumulating into dn itself runs 2-3x slower
    prod_c = 1.0
    log_c = 0.0
    zero = False
    # upward: children before parents
    for i in range(V - 1, -1, -1):
        c = order[i]
        lo = var_off[c]
        K = var_off[c + 1] - lo
        eo = ev_at[c]
        j0 = ch_ptr[c]
        j1 = ch_ptr[c + 1]
        if j1 - j0 == 1 and un_ptr[c + 1] == un_ptr[c]:   # one child, no unary table (chains): one pass
            u = ch[j0]
            mo = upo[u]
            w = inv[u]
            for k in range(K):
                acc[U(lo + k)] = ev[U(eo + k)] * (up[U(mo + k)] * w)
        else:
            for k in range(K):
                acc[U(lo + k)] = ev[U(eo + k)]
            _times_unary(tables, un_ptr, un_tab, c, acc, lo, K)
            for j in range(j0, j1):
                u = ch[j]
                mo = upo[u]
                w = inv[u]
                for k in range(K):
                    acc[U(lo + k)] *= up[U(mo + k)] * w
        p = parent[c]
        if p < 0:
            for k in range(K):
                dn[U(lo + k)] = 1.0
            s = _norm(acc, lo, K)
            if s > 0.0:
                prod_c, log_c = accumulate_log(prod_c, log_c, s)
            else:
                zero = True
            continue
        o = upo[c]
        Kp = var_off[p + 1] - var_off[p]
        s = _send(tables, ptab[c], child_first[c] == 1, acc, lo, K, up, o, Kp, maxprod)
        if not (s > 1.0 / SAFE and s < SAFE):   # out of the safe range (or underflowed to 0): normalise, resend
            sa = _norm(acc, lo, K)
            if sa > 0.0:
                prod_c, log_c = accumulate_log(prod_c, log_c, sa)
                s = _send(tables, ptab[c], child_first[c] == 1, acc, lo, K, up, o, Kp, maxprod)
        if s > 0.0:
            prod_c, log_c = accumulate_log(prod_c, log_c, s)
            inv[c] = 1.0 / s
        else:
            zero = True
            inv[c] = 0.0
    # downward: parents before children
    for i in range(V):
        v = order[i]
        lo = var_off[v]
        K = var_off[v + 1] - lo
        eo = ev_at[v]
        j0 = ch_ptr[v]
        j1 = ch_ptr[v + 1]
        # one child and nothing local (chains): the product is the downward message itself (sum 1, or K)
        alone = j1 - j0 == 1 and eo == ones_at and un_ptr[v + 1] == un_ptr[v]
        for j in range(j0, j1):
            c = ch[j]
            co = var_off[c]
            Kc = var_off[c + 1] - co
            if alone:
                s = _send(tables, ptab[c], child_first[c] == 0, dn, lo, K, tmp, 0, Kc, maxprod)
            else:
                for k in range(K):
                    ex[U(k)] = ev[U(eo + k)]
                _times_unary(tables, un_ptr, un_tab, v, ex, 0, K)
                for k in range(K):
                    ex[U(k)] *= dn[U(lo + k)]
                for j2 in range(j0, j1):
                    if j2 != j:
                        u = ch[j2]
                        mo = upo[u]
                        w = inv[u]
                        for k in range(K):
                            ex[U(k)] *= up[U(mo + k)] * w
                s = 0.0
                for k in range(K):
                    s += ex[U(k)]
                if s > 0.0 and (s < 1e-150 or s > 1e150):   # keep the range; the child's message is normalised
                    r = 1.0 / s
                    for k in range(K):
                        ex[U(k)] *= r
                s = _send(tables, ptab[c], child_first[c] == 0, ex, 0, K, tmp, 0, Kc, maxprod)
            r = 1.0 / s if s > 0.0 else 0.0
            for k in range(Kc):
                dn[U(co + k)] = tmp[U(k)] * r
    bad = -1
    for v in range(V):
        lo = var_off[v]
        K = var_off[v + 1] - lo
        s = 0.0
        for k in range(K):
            b = acc[U(lo + k)] * dn[U(lo + k)]
            acc[U(lo + k)] = b
            s += b
        if s > 0.0:
            r = 1.0 / s
            for k in range(K):
                acc[U(lo + k)] *= r
        elif bad < 0:
            bad = v
    log_z = np.nan
    if want_logz and bad < 0 and not zero:
        log_z = log_c + np.log(prod_c)
        for f in range(log_scale.shape[0]):
            log_z += log_scale[f]
    return log_z, bad, acc
