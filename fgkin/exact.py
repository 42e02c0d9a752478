"""Exact inference by variable elimination on a min-fill elimination tree.

An independent reference for BP: plain numpy in log space, sharing no code
with the numba kernels. The elimination order gives one clique per variable;
messages flow up the elimination tree (giving log Z, or the MAP value in max
mode) and back down (giving every marginal), so all marginals cost two passes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .errors import TableSizeError
from .triangulation import CRITERIA, TooLarge, best_order, greedy_order

__all__ = ["EliminationTree", "min_fill_order", "plan_order", "DEFAULT_MAX_CELLS"]

DEFAULT_MAX_CELLS = 2**28  # 2 GiB of float64: bound on each clique and on the tables held at once


def min_fill_order(n_vars, scopes, cards):
    """Greedy min-fill elimination order (ties broken by clique cells, then index).

    Parameters
    ----------
    n_vars : int
        Number of variables.
    scopes : sequence of tuple of int
        Variable indices of each factor.
    cards : sequence of int
        Cardinality of each variable.

    Returns
    -------
    order : list of int
        The elimination order.
    cliques : list of tuple of int
        Each variable's clique (it and its neighbours when it is eliminated).
    """
    order, cliques, _, _ = greedy_order(n_vars, scopes, cards, "min-fill")
    return order, cliques


def available_memory():
    """Bytes of memory available to this process.

    Returns
    -------
    int or None
        MemAvailable on Linux, else physical memory; None if unknown.
    """
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        return None


def _gib(cells):
    return f"{cells * 8 / 2**30:.3g} GiB"


def plan_order(names, scopes, cards, max_cells):
    """The elimination order with the smallest total table size among those within ``max_cells``.

    See :func:`fgkin.triangulation.best_order`. The limit bounds each clique
    and the cells held at once: the largest clique plus the messages both ways
    (the sum-product engine keeps one clique table at a time when all of them
    do not fit; max mode and factor beliefs keep them all and are refused at
    run time when they exceed the limit).

    Parameters
    ----------
    names : sequence of str
        Variable names (for error messages).
    scopes : sequence of tuple of int
        Variable indices of each factor.
    cards : sequence of int
        Cardinality of each variable.
    max_cells : int
        The bound.

    Returns
    -------
    order : list of int
        The elimination order.
    cliques : list of tuple of int
        Each variable's clique.
    total : int
        Cells of all maximal cliques.
    held : int
        Largest clique plus twice the separators.

    Raises
    ------
    TableSizeError
        As soon as every heuristic has crossed the bound (each stops at its
        first clique over the limit), or when the tables, within the limit,
        would not fit in the machine's memory.
    """
    try:
        order, cliques, total, crit, held = best_order(len(names), scopes, cards, max_clique=max_cells,
                                                       max_held=max_cells)
    except TooLarge as exc:
        shown = [names[v] for v in exc.clique]
        more = f" and {len(shown) - 12} more" if len(shown) > 12 else ""
        what = (f"a clique of {exc.cells:,} cells" if exc.cells > max_cells else
                f"{exc.held:,} cells at once (its largest clique and the messages; this clique: {exc.cells:,})")
        err = TableSizeError(
            f"exact inference refused: with the best of {len(CRITERIA)} elimination heuristics it needs {what} "
            f"when eliminating {names[exc.clique[0]]!r} (clique {shown[:12]}{more}), after {exc.eliminated} of "
            f"{len(names)} variables; the limit is {max_cells:,} cells (max_cells, {_gib(max_cells)} of float64) "
            f"for each clique and for all tables held at once (raise max_cells, or use method='bp')")
        err.cells, err.total, err.held, err.eliminated, err.n_vars = (exc.cells, exc.total, exc.held, exc.eliminated,
                                                                      len(names))
        raise err from None
    avail = available_memory()
    if avail is not None and held * 8 > avail:
        err = TableSizeError(
            f"exact inference needs {held:,} cells ({_gib(held)}) at once for its tables, within "
            f"max_cells={max_cells:,} but more than the {avail / 2**30:.3g} GiB of memory available "
            f"(lower max_cells to refuse earlier, or use method='bp')")
        err.cells = max(int(np.prod([cards[v] for v in c], dtype=float)) for c in cliques)
        err.total, err.held, err.eliminated, err.n_vars = total, held, len(order), len(names)
        raise err
    return order, cliques, total, held


def _lse(a, axes):
    if not axes:
        return a
    m = np.max(a, axis=axes, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out = np.log(np.sum(np.exp(a - m), axis=axes, keepdims=True)) + m
    return np.squeeze(out, axis=axes)


def _reduce(a, axes, mode):
    if mode == "max":
        return np.max(a, axis=axes) if axes else a
    return _lse(a, axes)


def _align(src_vars, arr, dst_vars, batched=True):
    """Broadcastable view of ``arr`` (axes: batch, then ``src_vars``) over (batch, ``dst_vars``).

    With ``batched=False`` the array has no batch axis (a factor table).
    """
    off = 1 if batched else 0
    perm = [src_vars.index(v) + off for v in dst_vars if v in src_vars]
    shape = [arr.shape[src_vars.index(v) + off] if v in src_vars else 1 for v in dst_vars]
    lead = [arr.shape[0]] if batched else [1]
    return np.transpose(arr, list(range(off)) + perm).reshape(lead + shape)


@dataclass
class EliminationTree:
    """Cliques, tree and factor assignment of an elimination order, evidence-free.

    Every table carries a leading batch axis, so B evidence sets are answered
    together by the same numpy operations. Built by :meth:`build` (through
    :func:`elimination_tree`, which caches it).

    Attributes
    ----------
    cards : ndarray of int64
        Cardinality of each variable.
    order : list of int
        The elimination order.
    cliques : list of tuple of int
        ``cliques[i]`` is ``order[i]`` followed by its neighbours.
    parent : list of int
        Index of each clique's parent, or -1.
    children : list of list of int
        Children of each clique.
    assigned : list of list of int
        Factor indices assigned to each clique.
    log_tables : list of (tuple, ndarray)
        (scope, log-table) per factor.
    total_cells : int
        Cells of all maximal cliques, per evidence set.
    held_cells : int
        Largest clique plus twice the separators: what the sum-product
        engine needs at least.
    log_cells : int
        Cells of every clique: what this log-space engine holds per evidence set.
    max_cells : int
        The bound the tree was built under.
    """

    cards: np.ndarray
    order: list
    cliques: list          # cliques[i] is a tuple of variable indices, cliques[i][0] = order[i]
    parent: list           # index of the parent clique or -1
    children: list
    assigned: list         # factor indices assigned to each clique
    log_tables: list       # (scope, log-table) per factor
    total_cells: int = 0   # cells of all maximal cliques, per evidence set
    held_cells: int = 0    # largest clique + 2 x separators: what the sum-product engine needs at least
    log_cells: int = 0     # cells of every clique: what this log-space engine holds per evidence set
    max_cells: int = DEFAULT_MAX_CELLS

    @classmethod
    def build(cls, compiled, graph, max_cells=DEFAULT_MAX_CELLS):
        """Plan an elimination order and build the tree.

        Parameters
        ----------
        compiled : CompiledGraph
            The compiled graph.
        graph : FactorGraph
            The graph (its factor tables).
        max_cells : int
            Bound on each clique and on the cells held at once.

        Returns
        -------
        EliminationTree
            The tree.

        Raises
        ------
        TableSizeError
            No order within the bound, or the tables would not fit in memory.
        """
        names = compiled.var_names
        cards = np.asarray(compiled.var_card)
        ev, ptr = compiled.edge_var.tolist(), compiled.fac_edge_ptr.tolist()
        scopes = [tuple(ev[ptr[i]:ptr[i + 1]]) for i in range(len(ptr) - 1)]
        order, cliques, total, held = plan_order(names, scopes, cards, max_cells)  # refuses before any table work
        with np.errstate(divide="ignore"):
            tabs = [(sc, np.log(f.values)) for sc, f in zip(scopes, graph.factors)]
        pos = {v: i for i, v in enumerate(order)}
        parent = []
        for c in cliques:
            rest = c[1:]
            parent.append(min(pos[v] for v in rest) if rest else -1)
        children = [[] for _ in cliques]
        for i, p in enumerate(parent):
            if p >= 0:
                children[p].append(i)
        assigned = [[] for _ in cliques]
        for fi, sc in enumerate(scopes):
            assigned[min(pos[v] for v in sc)].append(fi)
        unmerged = int(sum(np.prod([cards[v] for v in c], dtype=float) for c in cliques))
        return cls(cards, order, cliques, parent, children, assigned, tabs, int(total), int(held), unmerged,
                   int(max_cells))

    def _upward(self, log_ev, mode):
        psi, up = [], []
        B = log_ev[0].shape[0] if log_ev else 1
        for i, c in enumerate(self.cliques):
            t = np.zeros([B] + [self.cards[v] for v in c])
            v0 = c[0]
            t = t + _align((v0,), log_ev[v0], c)
            for fi in self.assigned[i]:
                sc, lt = self.log_tables[fi]
                t = t + _align(sc, lt, c, batched=False)
            for j in self.children[i]:
                t = t + _align(self.cliques[j][1:], up[j], c)
            psi.append(t)
            up.append(_reduce(t, (1,), mode))
        return psi, up

    def run(self, log_ev, mode="sum", factor_beliefs=False):
        """Exact answers for B evidence sets.

        Parameters
        ----------
        log_ev : list of ndarray
            Log-likelihood array (B, K) per variable (0 for no evidence).
        mode : {"sum", "max"}
        factor_beliefs : bool
            Also return each factor's normalised posterior, shape (B,) + table shape.

        Returns
        -------
        dict with ``log_z`` (B,) and ``marginals`` (list of (B, K) arrays) in sum
        mode, or ``log_max`` (B,) and ``map`` (B, V) int array in max mode.
        """
        try:
            return self._run(log_ev, mode, factor_beliefs)
        except MemoryError as exc:
            if isinstance(exc, TableSizeError):
                raise
            B = log_ev[0].shape[0] if log_ev else 1
            raise TableSizeError(
                f"exact inference ran out of memory for {B} evidence set(s) x {self.log_cells:,} clique cells "
                f"({_gib(B * self.log_cells)}; {available_memory() or 0:,} bytes available): lower max_cells "
                f"or the batch size") from None

    def _run(self, log_ev, mode, factor_beliefs):
        B = log_ev[0].shape[0] if log_ev else 1
        if B * self.log_cells > self.max_cells:
            raise TableSizeError(
                f"exact inference in {mode} mode{' with factor beliefs' if factor_beliefs else ''} keeps every "
                f"clique table: {B} x {self.log_cells:,} cells, over the limit of {self.max_cells:,} "
                f"(max_cells; sum-product marginals need only {self.held_cells:,}); raise max_cells or use "
                f"method='bp'")
        psi, up = self._upward(log_ev, mode)
        roots = [i for i, p in enumerate(self.parent) if p < 0]
        B = psi[0].shape[0] if psi else 1
        total = np.zeros(B)
        for i in roots:
            total = total + up[i]
        if mode == "max":
            state = np.zeros((B, len(self.cards)), dtype=np.int64)
            rows = np.arange(B)
            for i in range(len(self.cliques) - 1, -1, -1):
                c = self.cliques[i]
                # advanced indices around a slice: numpy puts the batch axis first, (B, K0)
                index = (rows, slice(None)) + tuple(state[:, v] for v in c[1:])
                state[:, c[0]] = np.argmax(psi[i][index], axis=-1)
            return {"log_max": total, "map": state}
        marg = [None] * len(self.cards)
        fbel = [None] * len(self.log_tables) if factor_beliefs else None
        down = [None] * len(self.cliques)
        for i in range(len(self.cliques) - 1, -1, -1):
            c = self.cliques[i]
            bel = psi[i]
            if down[i] is not None:
                bel = bel + _align(c[1:], down[i], c)
            for j in self.children[i]:
                sj = self.cliques[j][1:]
                m = _align(sj, up[j], c)
                with np.errstate(invalid="ignore"):
                    d = np.where(np.isneginf(m), -np.inf, bel - m)
                keep = [a for a, v in enumerate(c) if v in sj]
                red = _lse(d, tuple(a + 1 for a in range(len(c)) if a not in keep))
                down[j] = _align(tuple(c[a] for a in keep), red, sj)
            lm = _lse(bel, tuple(range(2, len(c) + 1)))
            with np.errstate(invalid="ignore"):
                marg[c[0]] = np.exp(lm - _lse(lm, (1,))[:, None])
            if factor_beliefs:
                for fi in self.assigned[i]:
                    sc = self.log_tables[fi][0]
                    red = _lse(bel, tuple(a + 1 for a, v in enumerate(c) if v not in sc))
                    kept = tuple(v for v in c if v in sc)
                    lb = _align(kept, red, sc)
                    norm = _lse(lb, tuple(range(1, len(sc) + 1)))
                    with np.errstate(invalid="ignore"):
                        fbel[fi] = np.exp(lb - norm.reshape((-1,) + (1,) * len(sc)))
        out = {"log_z": total, "marginals": marg}
        if factor_beliefs:
            out["factor_beliefs"] = fbel
        return out


def elimination_tree(graph, compiled, max_cells=DEFAULT_MAX_CELLS):
    """The cached :class:`EliminationTree` of a compiled graph (built, or refused, once per ``max_cells``).

    Parameters
    ----------
    graph : FactorGraph
        The graph.
    compiled : CompiledGraph
        Its compiled form (holds the cache).
    max_cells : int
        Bound on each clique and on the cells held at once.

    Returns
    -------
    EliminationTree
        The tree.

    Raises
    ------
    TableSizeError
        No order within the bound (the refusal is cached too).
    """
    key = ("elimination", max_cells)
    if key not in compiled.cache:
        compiled.cache[key] = EliminationTree.build(compiled, graph, max_cells)
    return compiled.cache[key]


def _unit_rows(ev, off):
    """Each evidence set's likelihood row of every variable divided by its maximum, and the sum of the logs of
    those maxima per set (None when every maximum is 1: nothing to scale).

    Every path then multiplies likelihoods of at most 1 into tables of at most 1, so no product overflows and
    hard evidence of any weight has weight 1 (its log goes into log Z). A row of zeros (impossible evidence)
    stays as it is and gives its set a log scale of -inf.
    """
    mx = np.maximum.reduceat(ev, off[:-1], axis=1)
    if (mx == 1.0).all():
        return ev, None
    with np.errstate(divide="ignore"):
        scale = np.log(mx).sum(axis=1)
    return ev / np.repeat(np.where(mx > 0.0, mx, 1.0), np.diff(off), axis=1), scale


def _rows_chunk(w_size, max_cells):
    """Evidence sets per chunk of the shared program (:meth:`fgkin._jtree_kernel.Program.run_rows`): up to 8,
    their (w_size, chunk) workspace within 2^24 cells (128 MiB) and ``max_cells``."""
    from .jtree import _ROWS_WORK_CELLS

    return int(max(1, min(8, _ROWS_WORK_CELLS // max(1, w_size), max_cells // max(1, w_size))))


def exact_sum(graph, compiled, ev, *, query_idx=None, compute_log_z=True, max_cells=DEFAULT_MAX_CELLS):
    """Exact sum-product marginals and log Z for a batch of likelihood rows, doing only the work the evidence leaves.

    Parameters
    ----------
    graph : FactorGraph (a :class:`~fgkin.BayesianNetwork` also prunes barren variables)
    compiled : CompiledGraph
    ev : ndarray, shape (B, n_states)
        Likelihood of each state per evidence set: a variable's block of ones is
        unobserved (the marker -1 of a batch of hard states becomes such a
        block), a block with one non-zero entry is hard evidence (absorbed
        into the tables), anything else is soft evidence.
    query_idx : sequence of int, optional
        Only these variables' marginals are computed (the others are None).
    compute_log_z : bool
        False: log Z is NaN, and with a query the parts of the graph the
        evidence separates from it may be skipped (the per-pattern plans skip
        them; the evidence-free programs of small networks run the whole graph),
        so evidence there may go unchecked for probability zero.
    max_cells : int
        The limit of :class:`EliminationTree` (each clique and all cliques together, per evidence set).

    Returns
    -------
    log_z : ndarray (B,)
        NaN with ``compute_log_z=False``.
    beliefs : ndarray (B, n_states)
        Each queried variable's marginal in its block of columns (``compiled.var_off``), zeros elsewhere.

    Raises
    ------
    TableSizeError
        When the elimination does not fit ``max_cells``.
    EvidenceError
        When an evidence set has zero probability.

    Notes
    -----
    Paths, every one exact: networks whose evidence-free cliques hold at most
    2^16 cells run one numba program for every evidence pattern (a batch's sets
    side by side in chunks of up to 8); elsewhere each pattern gets its own plan
    (hard evidence absorbed, cached), and a batch's sets whose pattern is new
    and their own in the batch are answered together by the evidence-free
    program when that costs less (its workspace at most about 3,500 cells per
    variable; the pattern is planned when it comes again). Tables spanning more
    than 1e250, zero-probability and underflowing sets go to the log-space
    elimination.
    """
    from ._jtree_kernel import build_program, classify_rows
    from .errors import EvidenceError
    from .jtree import _CHUNK_CELLS, _KERNEL_CELLS, _KERNEL_LARGEST, _STATIC_CELLS, JunctionEngine

    tree = elimination_tree(graph, compiled, max_cells)
    key = ("junction", max_cells)
    if key not in compiled.cache:
        compiled.cache[key] = JunctionEngine(tree, graph, compiled)
    eng = compiled.cache[key]
    B, V = ev.shape[0], eng.n_vars
    off = compiled.var_off
    ev, ev_log_scale = _unit_rows(ev, off)
    query = None if query_idx is None else tuple(sorted(set(int(q) for q in query_idx)))
    need_logz = bool(compute_log_z) or query is None
    wanted = range(V) if query is None else query
    log_z = np.full(B, np.nan)
    beliefs = np.zeros((B, eng.n_states))

    def log_engine(rows):
        out = tree.run([np.log(ev[rows, off[i]:off[i + 1]]) for i in range(V)], "sum")
        log_z[rows] = out["log_z"]
        for v in wanted:
            beliefs[rows, off[v]:off[v + 1]] = out["marginals"][v]

    if not eng.linear:
        chunk = max(1, min(B, max_cells // max(1, tree.log_cells)))
        with np.errstate(divide="ignore"):
            for lo in range(0, B, chunk):
                log_engine(np.arange(lo, min(B, lo + chunk)))
    elif tree.total_cells <= _STATIC_CELLS:   # small network: one program, the evidence as likelihood rows
        prog = eng.static_program(query, need_logz)
        ok = np.empty(B, np.bool_)
        if B > 1:   # the sets side by side, each clique cell's operands found once for a chunk of them
            prog.run_rows(ev, beliefs, log_z, ok, np.arange(B), _rows_chunk(prog.w_size, max_cells))
        else:
            prog.run(ev, np.zeros((B, 0), np.int64), np.zeros((B, 0)), beliefs, log_z, ok)
        if not need_logz:
            log_z[:] = np.nan
        if not ok.all():   # underflow or zero probability: the log-space engine decides
            with np.errstate(divide="ignore"):
                log_engine(np.flatnonzero(~ok))
    else:
        status, states, lw = classify_rows(ev, eng.var_off)
        if B == 1:
            groups = [(status[0], np.zeros(1, np.int64))]
        else:   # rows grouped by pattern in O(B log B), the groups in the order of their first row
            uniq, inv = np.unique(status, axis=0, return_inverse=True)
            by = np.argsort(inv.reshape(-1), kind="stable")
            groups = sorted(zip(uniq, np.split(by, np.flatnonzero(np.diff(inv.reshape(-1)[by])) + 1)),
                            key=lambda g: g[1][0])
        work, ok = None, np.ones(B, np.bool_)
        # sets whose pattern is new (never planned, never answered before) and their own in the batch: answered
        # together by the evidence-free program (their evidence as likelihood rows, no plan built) where that
        # costs less than a plan per pattern; a pattern that comes again gets its plan then
        # (with log Z only: a plan without it skips parts cut off from the query, the shared program cannot)
        fresh = [B > 1 and need_logz and len(r) == 1 and eng.is_new(p, query, need_logz) for p, r in groups]
        if sum(fresh) > 1 and eng.shares_rows(query, need_logz, max_cells):
            prog = eng.static_program(query, need_logz)
            shared = np.array([r[0] for (_, r), f in zip(groups, fresh) if f], np.int64)
            prog.run_rows(ev, beliefs, log_z, ok, shared, _rows_chunk(prog.w_size, max_cells))
            eng.sight([p for (p, _), f in zip(groups, fresh) if f], query, need_logz)
            groups = [g for g, f in zip(groups, fresh) if not f]
        # every other group exactly as a single query of its pattern would run (same plan, same program, same
        # order), with what calls would each pay shared: classification, one answer array, one numba workspace
        for pattern, rows in groups:
            plan = eng.plan(pattern, query, need_logz)
            if plan["largest"] <= _KERNEL_LARGEST and plan["cells"] <= _KERNEL_CELLS:   # one numba call
                prog = plan.get("program")
                if prog is None:   # the cached plan keeps only its program: its Python structures (nodes, lists
                    prog = build_program(eng, plan, pattern)   # and sets) would be walked by every full GC
                    largest, cells = plan["largest"], plan["cells"]
                    plan.clear()
                    plan.update(largest=largest, cells=cells, program=prog)
                if work is None or work.size < prog.w_size:
                    work = None
                    work = np.empty(prog.w_size)
                prog.run(ev, states, lw, beliefs, log_z, ok, rows, work)
                continue
            # a numpy group runs as its single query would, with no numba workspace held: a workspace kept from
            # an earlier group (up to _KERNEL_CELLS cells, touched) would make the clique tables below take fresh
            # pages (page faults, sys time) that a single query does not pay
            work = None
            chunk = max(1, min(len(rows), _CHUNK_CELLS // max(1, plan["largest"]),
                               max_cells // max(1, plan["cells"])))
            # keep every clique table between the passes when they fit (with the evidence-free ones cached
            # across queries), else one at a time: within max_cells either way (see plan_order)
            keep = chunk * plan["cells"] + eng._static_cells <= max_cells
            for lo in range(0, len(rows), chunk):
                r = rows[lo:lo + chunk]
                lz, mg, ok[r] = eng.run(plan, ev[r], states[r], lw[r], need_logz, keep_tables=keep)
                log_z[r] = lz
                for v in wanted:
                    if v in mg:
                        beliefs[r, off[v]:off[v + 1]] = mg[v]
                    elif pattern[v] == 1:
                        beliefs[r, off[v] + states[r, v]] = 1.0
        del work
        if not need_logz:
            log_z[:] = np.nan
        if not ok.all():   # underflow or zero probability: the log-space engine decides
            with np.errstate(divide="ignore"):
                log_engine(np.flatnonzero(~ok))
    if ev_log_scale is not None:
        log_z += ev_log_scale
    bad = np.isneginf(log_z) | (np.isnan(log_z) & need_logz)
    if bad.any():
        b = int(np.flatnonzero(bad)[0])
        raise EvidenceError(f"evidence{'' if B == 1 else f' set {b}'} has zero probability under the model")
    if not compute_log_z:   # whether or not a path computed it
        log_z[:] = np.nan
    return log_z, beliefs
