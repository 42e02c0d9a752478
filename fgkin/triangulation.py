"""Greedy elimination orders (triangulations) for exact inference.

Each heuristic eliminates, one at a time, the variable that minimises a cost
of its current neighbourhood, connecting its neighbours (the fill-in). The
criteria:

``min-fill``
    number of fill edges; ties by clique cells.
``weighted-min-fill``
    sum over fill edges (a, b) of ``card[a] * card[b]``; ties by clique cells.
``min-weight``
    cells of the clique the elimination creates (the variable and its neighbours).
``min-degree``
    number of neighbours; ties by clique cells.

Ties left after that are broken by variable index, or at random with a seeded
generator (the ``rng`` argument). :func:`best_order` runs several criteria and
tie-breaks and keeps the order with the smallest total clique cells.

Every run stops as soon as one clique exceeds ``max_clique`` cells or the
cells held at once exceed ``max_held`` (the largest clique so far plus twice
the separators so far: one table at a time and the messages both ways), so
an impossible problem is refused after a few eliminations, not after a
complete order. ``max_work`` stops a run whose total of maximal-clique cells
already exceeds the best order found.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numba import njit

__all__ = ["greedy_order", "best_order", "CRITERIA", "TooLarge"]

CRITERIA = ("min-fill", "weighted-min-fill", "min-weight", "min-degree")


class TooLarge(Exception):
    """Internal: a greedy run crossed a size bound (caught by the callers).

    Parameters
    ----------
    clique : tuple of int
        Variable indices of the clique that crossed the bound.
    cells : int
        Cells of that clique.
    total : int
        Running total, that clique included.
    eliminated : int
        How many variables had been eliminated before it.
    criterion : str
        The heuristic.
    held : int
        Largest clique plus twice the separators so far.
    """

    def __init__(self, clique, cells, total, eliminated, criterion, held=0):
        super().__init__(f"clique of {cells} cells")
        self.clique, self.cells, self.total, self.held = clique, cells, total, held
        self.eliminated, self.criterion = eliminated, criterion


def _adjacency(n_vars, scopes):
    adj = [set() for _ in range(n_vars)]
    for sc in scopes:
        for a in sc:
            adj[a].update(sc)
    for a in range(n_vars):
        adj[a].discard(a)
    return adj


def greedy_order_python(n_vars, scopes, cards, criterion="min-fill", rng=None, max_clique=math.inf,
                        max_held=math.inf, max_work=math.inf):
    """One greedy elimination order, plain Python (the twin of :func:`greedy_order`, for tests).

    Parameters
    ----------
    n_vars : int
    scopes : sequence of tuple of int
        Variable indices of each factor.
    cards : sequence of int
        Cardinality of each variable.
    criterion : str
        One of :data:`CRITERIA`.
    rng : numpy.random.Generator, optional
        Random tie-breaking (deterministic by index without it).
    max_clique, max_held, max_work : int or float
        Stop (raising :class:`TooLarge`) when a clique exceeds ``max_clique``
        cells, the largest clique plus twice the separators so far exceeds
        ``max_held``, or the running total of maximal-clique cells exceeds ``max_work``.

    Returns
    -------
    order : list of int
    cliques : list of tuple of int
        ``cliques[i]`` is ``order[i]`` followed by its neighbours (sorted) when it is eliminated.
    total : int
        Sum of the cells of the maximal cliques (a clique inside an earlier one adds nothing).
    held : int
        Largest clique plus twice the sum of the separators (an upper bound on
        the cells an inference holds at once when it keeps one clique table at a time).
    """
    if criterion not in CRITERIA:
        raise ValueError(f"unknown triangulation criterion {criterion!r}; expected one of {CRITERIA}")
    adj = _adjacency(n_vars, scopes)
    cards = [int(c) for c in cards]
    tie = rng.random(n_vars).tolist() if rng is not None else [0.0] * n_vars

    def weight(v, nb):
        w = float(cards[v])
        for b in nb:
            w *= cards[b]
        return w

    def key(v):
        nb = adj[v]
        if criterion == "min-weight":
            return (weight(v, nb), tie[v], v)
        if criterion == "min-degree":
            return (len(nb), weight(v, nb), tie[v], v)
        lst = list(nb)
        fill = 0
        for i, a in enumerate(lst):
            aa = adj[a]
            for b in lst[i + 1:]:
                if b not in aa:
                    fill += cards[a] * cards[b] if criterion == "weighted-min-fill" else 1
        return (fill, weight(v, nb), tie[v], v)

    current = [key(v) for v in range(n_vars)]
    heap = list(current)
    heapq.heapify(heap)
    alive = [True] * n_vars
    order, cliques, total, biggest, msg, held = [], [], 0, 0, 0, 0
    seps = []  # (set of live separator members) of each clique, to tell maximal cliques
    fill_based = criterion in ("min-fill", "weighted-min-fill")
    while heap:
        k = heapq.heappop(heap)
        v = k[-1]
        if not alive[v] or current[v] != k:
            continue
        nb = adj[v]
        cells = cards[v]
        for b in nb:
            cells *= cards[b]
        if not any(v in sp and len(sp) == len(nb) + 1 for sp in seps):
            total += cells
        biggest = max(biggest, cells)
        msg += cells // cards[v]
        held = biggest + 2 * msg
        for sp in seps:
            sp.discard(v)
        seps.append(set(nb))
        clique = (v,) + tuple(sorted(nb))
        if cells > max_clique or held > max_held or total > max_work:
            raise TooLarge(clique, cells, total, len(order), criterion, held)
        order.append(v)
        cliques.append(clique)
        alive[v] = False
        for a in nb:
            s = adj[a]
            s.discard(v)
            s.update(nb)
            s.discard(a)
        adj[v] = set()
        touched = set(nb)
        if fill_based:  # fill counts of the neighbours' neighbours change too
            for a in nb:
                touched.update(adj[a])
        for a in touched:
            if alive[a]:
                ka = key(a)
                if ka != current[a]:
                    current[a] = ka
                    heapq.heappush(heap, ka)
    return order, cliques, total, held


def _csr(n_vars, scopes):
    """Adjacency of the interaction graph in CSR form (neighbours of a: idx[ptr[a]:ptr[a + 1]])."""
    by_arity = {}
    for sc in scopes:
        if len(sc) > 1:
            by_arity.setdefault(len(sc), []).append(sc)
    src, dst = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for k, group in by_arity.items():
        a = np.asarray(group, dtype=np.int64)
        i, j = np.nonzero(~np.eye(k, dtype=bool))
        src.append(a[:, i].ravel())
        dst.append(a[:, j].ravel())
    key = np.unique(np.concatenate(src) * n_vars + np.concatenate(dst))
    src, dst = key // n_vars, key % n_vars
    ptr = np.zeros(n_vars + 1, np.int64)
    np.cumsum(np.bincount(src, minlength=n_vars), out=ptr[1:])
    return ptr, dst.astype(np.int64)


def greedy_order(n_vars, scopes, cards, criterion="min-fill", rng=None, max_clique=math.inf, max_held=math.inf,
                 max_work=math.inf, _csr_cache=None):
    """One greedy elimination order (numba kernel).

    Parameters
    ----------
    n_vars : int
    scopes : sequence of tuple of int
        Variable indices of each factor.
    cards : sequence of int
        Cardinality of each variable.
    criterion : str
        One of :data:`CRITERIA`.
    rng : numpy.random.Generator, optional
        Random tie-breaking (deterministic by index without it).
    max_clique, max_held, max_work : int or float
        Stop (raising :class:`TooLarge`) when a clique exceeds ``max_clique``
        cells, the largest clique plus twice the separators so far exceeds
        ``max_held``, or the running total of maximal-clique cells exceeds ``max_work``.
    _csr_cache : dict, optional
        Internal: the factor-to-variable index arrays, shared between the
        runs of :func:`best_order`.

    Returns
    -------
    order : list of int
    cliques : list of tuple of int
        ``cliques[i]`` is ``order[i]`` followed by its neighbours (sorted) when it is eliminated.
    total : int
        Sum of the cells of the maximal cliques (a clique inside an earlier one adds nothing).
    held : int
        Largest clique plus twice the sum of the separators (an upper bound on
        the cells an inference holds at once when it keeps one clique table at a time).

    Raises
    ------
    TooLarge
        When a bound is crossed (after as few eliminations as the heuristic allows).
    """
    if criterion not in CRITERIA:
        raise ValueError(f"unknown triangulation criterion {criterion!r}; expected one of {CRITERIA}")
    ptr, idx = _csr_cache if _csr_cache is not None else _csr(n_vars, scopes)
    tie = rng.random(n_vars) if rng is not None else np.zeros(n_vars)
    status, order, cptr, cidx, total, cells, held = _greedy_kernel(
        n_vars, ptr, idx, np.asarray(cards, np.int64), CRITERIA.index(criterion), tie,
        float(max_clique), float(max_held), float(max_work))
    cidx = cidx.tolist()
    cptr = cptr.tolist()
    cliques = [tuple(cidx[cptr[i]:cptr[i + 1]]) for i in range(len(cptr) - 1)]
    if status:
        raise TooLarge(cliques[-1], int(cells), int(total), len(order) - 1, criterion, int(held))
    return order.tolist(), cliques, int(total), int(held)


def best_order(n_vars, scopes, cards, *, max_clique=math.inf, max_held=math.inf, n_random=4, seed=0,
               random_above=0):
    """The order with the smallest total clique cells over several heuristics.

    Runs every criterion of :data:`CRITERIA` with deterministic ties, then
    ``n_random`` runs of min-fill and weighted-min-fill with seeded random
    tie-breaks (only if a deterministic run succeeded: they refine a feasible
    order, and skipping them keeps refusals fast; and only if the best
    deterministic order holds more than ``random_above`` cells). A run stops
    as soon as it exceeds the size bounds or the best total found so far.

    Parameters
    ----------
    n_vars : int
        Number of variables.
    scopes : sequence of tuple of int
        Variable indices of each factor.
    cards : sequence of int
        Cardinality of each variable.
    max_clique, max_held : int or float
        Bounds as in :func:`greedy_order`.
    n_random : int
        Seeded random-tie runs of each randomised heuristic.
    seed : int
        Seed of those runs.
    random_above : int or float
        Skip the random-tie runs when the best deterministic order's total is
        at most this many cells (a search that costs more than the smaller
        tables would save).

    Returns
    -------
    order : list of int
        The best run's elimination order (smallest total).
    cliques : list of tuple of int
        Its cliques.
    total : int
        Its total clique cells.
    criterion : str
        The heuristic that found it.
    held : int
        Its largest clique plus twice the separators.

    Raises
    ------
    TooLarge
        If every run exceeded the bounds (the exception of the first run).
    """
    best, first_fail = None, None
    rng = np.random.default_rng(seed)
    runs = [(c, None) for c in CRITERIA]
    runs += [(c, np.random.default_rng(rng.integers(2**63))) for _ in range(n_random)
             for c in ("min-fill", "weighted-min-fill")]
    csr = _csr(n_vars, scopes)
    for crit, r in runs:
        if r is not None and (best is None or best[2] <= random_above):
            break  # every deterministic criterion failed (random ties only refine a feasible order), or small enough
        work = math.inf if best is None else best[2]
        try:
            order, cliques, total, held = greedy_order(n_vars, scopes, cards, crit, r, max_clique, max_held, work,
                                                       _csr_cache=csr)
        except TooLarge as exc:
            if first_fail is None and exc.total <= work:
                first_fail = exc
            continue
        if best is None or total < best[2]:
            best = (order, cliques, total, crit if r is None else crit + " (random ties)", held)
    if best is None:
        raise first_fail
    return best


# -- the numba kernel ----------------------------------------------------------------------------------------------
# Adjacency lives in one pool: vertex a's neighbours are pool[start[a]:start[a] + deg[a]], with room for cap[a];
# a full list moves to the end of the pool with twice the room. Membership tests use a stamped marker array.
# The heap holds (k1, k2, k3, v) with lazy deletion: an entry is stale once its vertex is eliminated or re-keyed.

@njit(cache=True)
def _heap_less(h1, h2, h3, hv, i, j):
    if h1[i] != h1[j]:
        return h1[i] < h1[j]
    if h2[i] != h2[j]:
        return h2[i] < h2[j]
    if h3[i] != h3[j]:
        return h3[i] < h3[j]
    return hv[i] < hv[j]


@njit(cache=True)
def _heap_swap(h1, h2, h3, hv, i, j):
    h1[i], h1[j] = h1[j], h1[i]
    h2[i], h2[j] = h2[j], h2[i]
    h3[i], h3[j] = h3[j], h3[i]
    hv[i], hv[j] = hv[j], hv[i]


@njit(cache=True)
def _heap_sift_up(h1, h2, h3, hv, i):
    while i > 0:
        p = (i - 1) // 2
        if _heap_less(h1, h2, h3, hv, i, p):
            _heap_swap(h1, h2, h3, hv, i, p)
            i = p
        else:
            break


@njit(cache=True)
def _heap_sift_down(h1, h2, h3, hv, i, size):
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        m = left
        if left + 1 < size and _heap_less(h1, h2, h3, hv, left + 1, left):
            m = left + 1
        if _heap_less(h1, h2, h3, hv, m, i):
            _heap_swap(h1, h2, h3, hv, i, m)
            i = m
        else:
            break


@njit(cache=True)
def _key(x, crit, pool, start, deg, cards, tie, mark, stamp):
    """(k1, k2, k3) of vertex x under criterion ``crit``; ``stamp`` is a fresh marker value base."""
    s0, d = start[x], deg[x]
    w = float(cards[x])
    for i in range(d):
        w *= cards[pool[s0 + i]]
    if crit == 2:
        return w, tie[x], 0.0, stamp
    if crit == 3:
        return float(d), w, tie[x], stamp
    fill = 0.0
    for i in range(d):
        a = pool[s0 + i]
        stamp += 1
        sa = start[a]
        for k in range(deg[a]):
            mark[pool[sa + k]] = stamp
        for j in range(i + 1, d):
            b = pool[s0 + j]
            if mark[b] != stamp:
                fill += cards[a] * cards[b] if crit == 1 else 1.0
    return fill, w, tie[x], stamp


@njit(cache=True)
def _greedy_kernel(n, adj_ptr, adj_idx, cards, crit, tie, max_clique, max_held, max_work):
    """Returns (status, order, clique_ptr, clique_idx, total, fail_cells, held); status 1 = stopped at a bound
    (the last clique recorded is the offending one)."""
    cap = np.empty(n, np.int64)
    start = np.empty(n, np.int64)
    deg = np.empty(n, np.int64)
    size = 0
    for a in range(n):
        deg[a] = adj_ptr[a + 1] - adj_ptr[a]
        cap[a] = max(4, 2 * deg[a])
        start[a] = size
        size += cap[a]
    pool = np.empty(max(size * 2, 16), np.int64)
    for a in range(n):
        pool[start[a]:start[a] + deg[a]] = adj_idx[adj_ptr[a]:adj_ptr[a + 1]]
    end = size
    mark = np.zeros(n, np.int64)
    stamp = 0
    alive = np.ones(n, np.bool_)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    hcap = 2 * n + 16
    h1 = np.empty(hcap)
    h2 = np.empty(hcap)
    h3 = np.empty(hcap)
    hv = np.empty(hcap, np.int64)
    hs = 0
    for x in range(n):
        a1, a2, a3, stamp = _key(x, crit, pool, start, deg, cards, tie, mark, stamp)
        k1[x], k2[x], k3[x] = a1, a2, a3
        h1[hs], h2[hs], h3[hs], hv[hs] = a1, a2, a3, x
        hs += 1
        _heap_sift_up(h1, h2, h3, hv, hs - 1)
    order = np.empty(n, np.int64)
    cl_ptr = np.zeros(n + 1, np.int64)
    cl_idx = np.empty(4 * n + 16, np.int64)
    n_done = 0
    total = 0.0
    biggest = 0.0
    msg = 0.0
    held = 0.0
    nb = np.empty(n, np.int64)
    touched = np.empty(n, np.int64)
    # maximality: clique j's separator members that are still alive (sep_alive[j]); each vertex links the cliques
    # whose separator holds it through rev_next over clique-entry positions (rev_head[x] = first position or -1)
    sep_alive = np.zeros(n, np.int64)
    rev_head = np.full(n, -1, np.int64)
    rev_next = np.empty(cl_idx.shape[0], np.int64)
    rev_of = np.empty(cl_idx.shape[0], np.int64)
    ea = np.empty(16, np.int64)
    eb = np.empty(16, np.int64)
    in_n = np.zeros(n, np.int64)
    stamp_n = 0
    delta = np.zeros(n)
    while hs > 0:
        v = hv[0]
        e1, e2, e3 = h1[0], h2[0], h3[0]
        hs -= 1
        if hs > 0:
            _heap_swap(h1, h2, h3, hv, 0, hs)
            _heap_sift_down(h1, h2, h3, hv, 0, hs)
        if not alive[v] or e1 != k1[v] or e2 != k2[v] or e3 != k3[v]:
            continue
        d = deg[v]
        cells = float(cards[v])
        for i in range(d):
            nb[i] = pool[start[v] + i]
            cells *= cards[nb[i]]
        # the clique is inside an earlier one iff an earlier separator holding v keeps d + 1 live members
        maximal = True
        p = rev_head[v]
        while p >= 0:
            j = rev_of[p]
            if sep_alive[j] == d + 1:
                maximal = False
            sep_alive[j] -= 1
            p = rev_next[p]
        if maximal:
            total += cells
        biggest = max(biggest, cells)
        msg += cells / cards[v]
        held = biggest + 2.0 * msg
        # record the clique (v, sorted neighbours)
        lo = cl_ptr[n_done]
        if lo + d + 1 > cl_idx.shape[0]:
            m = 2 * (lo + d + 1)
            grown = np.empty(m, np.int64)
            grown[:lo] = cl_idx[:lo]
            cl_idx = grown
            g1 = np.empty(m, np.int64)
            g1[:lo] = rev_next[:lo]
            rev_next = g1
            g2 = np.empty(m, np.int64)
            g2[:lo] = rev_of[:lo]
            rev_of = g2
        cl_idx[lo] = v
        cl_idx[lo + 1:lo + 1 + d] = np.sort(nb[:d])
        cl_ptr[n_done + 1] = lo + 1 + d
        sep_alive[n_done] = d
        for q in range(lo + 1, lo + 1 + d):
            x = cl_idx[q]
            rev_of[q] = n_done
            rev_next[q] = rev_head[x]
            rev_head[x] = q
        order[n_done] = v
        if cells > max_clique or held > max_held or total > max_work:
            return 1, order[:n_done + 1], cl_ptr[:n_done + 2], cl_idx[:lo + 1 + d], total, cells, held
        n_done += 1
        alive[v] = False
        # drop v from its neighbours' lists
        for i in range(d):
            a = nb[i]
            sa = start[a]
            for k in range(deg[a]):
                if pool[sa + k] == v:
                    pool[sa + k] = pool[sa + deg[a] - 1]
                    deg[a] -= 1
                    break
        # connect the neighbours, keeping the new edges
        nf = 0
        if ea.shape[0] < d * d:
            ea = np.empty(d * d, np.int64)
            eb = np.empty(d * d, np.int64)
        for i in range(d):
            a = nb[i]
            stamp += 1
            sa = start[a]
            for k in range(deg[a]):
                mark[pool[sa + k]] = stamp
            for j in range(i + 1, d):
                b = nb[j]
                if mark[b] == stamp:
                    continue
                ea[nf] = a
                eb[nf] = b
                nf += 1
                for (x, y) in ((a, b), (b, a)):
                    if deg[x] == cap[x]:
                        need = 2 * cap[x]
                        if end + need > pool.shape[0]:
                            grown = np.empty(2 * (end + need), np.int64)
                            grown[:end] = pool[:end]
                            pool = grown
                        pool[end:end + deg[x]] = pool[start[x]:start[x] + deg[x]]
                        start[x] = end
                        cap[x] = need
                        end += need
                    pool[start[x] + deg[x]] = y
                    deg[x] += 1
        deg[v] = 0
        # new keys: the neighbours' from scratch; under the fill criteria, a vertex outside the clique loses
        # the fill of each new edge between two of its neighbours (its own neighbourhood is unchanged)
        stamp_n += 1
        for i in range(d):
            in_n[nb[i]] = stamp_n
        nt = 0
        if crit <= 1:
            for e in range(nf):
                a, b = ea[e], eb[e]
                stamp += 1
                sb = start[b]
                for k in range(deg[b]):
                    mark[pool[sb + k]] = stamp
                w = cards[a] * cards[b] if crit == 1 else 1.0
                sa = start[a]
                for k in range(deg[a]):
                    x = pool[sa + k]
                    if mark[x] == stamp and in_n[x] != stamp_n:
                        if delta[x] == 0.0:
                            touched[nt] = x
                            nt += 1
                        delta[x] += w
        for t in range(nt + d):
            if t < nt:
                x = touched[t]
                a1, a2, a3 = k1[x] - delta[x], k2[x], k3[x]
                delta[x] = 0.0
            else:
                x = nb[t - nt]
                a1, a2, a3, stamp = _key(x, crit, pool, start, deg, cards, tie, mark, stamp + 1)
            if a1 != k1[x] or a2 != k2[x] or a3 != k3[x]:
                k1[x], k2[x], k3[x] = a1, a2, a3
                if hs == h1.shape[0]:
                    g1 = np.empty(2 * hs)
                    g2 = np.empty(2 * hs)
                    g3 = np.empty(2 * hs)
                    gv = np.empty(2 * hs, np.int64)
                    g1[:hs], g2[:hs], g3[:hs], gv[:hs] = h1[:hs], h2[:hs], h3[:hs], hv[:hs]
                    h1, h2, h3, hv = g1, g2, g3, gv
                h1[hs], h2[hs], h3[hs], hv[hs] = a1, a2, a3, x
                hs += 1
                _heap_sift_up(h1, h2, h3, hv, hs - 1)
    return 0, order[:n_done], cl_ptr[:n_done + 1], cl_idx[:cl_ptr[n_done]], total, 0.0, held
