"""Sum-product exact inference that does only the work the evidence leaves.

Built on an :class:`~fgkin.exact.EliminationTree` (the elimination order is
chosen once per graph), each evidence *pattern* (which variables are observed
hard, which carry soft evidence, which are queried) gets its own plan, cached:

1. Pruning. In a :class:`~fgkin.BayesianNetwork` with a query, only the
   ancestors of the query and evidence variables are kept (the rest are
   barren: their CPDs sum to 1). In any graph, hard evidence cuts the graph
   into parts; without ``compute_log_z`` the parts holding no queried variable
   (d-separated from the query by the evidence) are dropped.
2. Absorption. Hard evidence slices every table at the observed state, so the
   observed variables leave every clique (each evidence set of a batch is
   sliced at its own states).
3. Junction tree. The elimination order restricted to the remaining
   variables gives cliques (subsets of the evidence-free ones); cliques
   inside a neighbour are merged into it.

Tables are in linear space, each factor scaled to a maximum of 1 and every
message divided by its maximum (the logarithms of the scales add up to log Z),
so nothing overflows; a query whose messages underflow to zero is answered
again by the log-space engine, which also decides whether the evidence has
zero probability. Tables whose entries span more than 1e250 use the
log-space engine directly.
"""

from __future__ import annotations

from math import prod

import numpy as np

from ._jtree_kernel import _c_strides
from .evidence import UNOBSERVED  # the marker of an unobserved variable in a batch of hard states
from .triangulation import TooLarge, best_order

__all__ = ["JunctionEngine", "UNOBSERVED", "hard_rows"]



def hard_rows(states, cardinality: int) -> np.ndarray:
    """Likelihood rows of a batch of hard states in which some evidence sets do not observe the variable.

    Parameters
    ----------
    states : array_like of int, shape (B,)
        A state per evidence set, or :data:`UNOBSERVED` (-1) where that set leaves the variable unobserved.
    cardinality : int

    Returns
    -------
    ndarray of float64, shape (B, cardinality): one-hot rows, and rows of ones for the unobserved entries
    (which the exact engine reads as "not observed" and groups by pattern).

    Raises
    ------
    EvidenceError
        A state outside ``-1 .. cardinality - 1``.
    """
    from .errors import EvidenceError

    s = np.asarray(states)
    if s.ndim != 1 or s.dtype.kind not in "iu":
        raise EvidenceError(f"hard states must be a 1-D integer array, got dtype {s.dtype} and shape {s.shape}")
    bad = (s < UNOBSERVED) | (s >= cardinality)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise EvidenceError(f"state {s[i]} (row {i}) outside 0..{cardinality - 1} (or {UNOBSERVED} for unobserved)")
    rows = np.zeros((s.shape[0], cardinality))
    seen = s != UNOBSERVED
    rows[np.flatnonzero(seen), s[seen]] = 1.0
    rows[~seen] = 1.0
    return rows

_RETRIANGULATE_CELLS = 2**14  # plans with more cells than this try a new order of the evidence-reduced graph
_RANDOM_TIES_CELLS = 2**22  # a new order of a reduced graph tries random tie-breaks only above this many cells:
#   below, the four deterministic heuristics' best is what they find in nearly every pattern of the BN repository
#   and the extra runs (about 3 ms on andes or pigs) cost more than the smaller tables save in one query
_ROWS_WORK_CELLS = 2**24  # the shared program's workspace for a chunk of evidence sets stays within this (128 MiB)
#: a batch answers its sets with new patterns of their own by the evidence-free program when its workspace holds
#: at most this many cells per variable of the network: about 12 ns per cell and set in that program against
#: about 40-50 us per variable for a pattern's plan, program and run (measured on the BN repository: andes, pigs,
#: pathfinder at 2,500 per variable take 0.40-0.72 of the per-pattern time, munin3 at 4,000 the same, munin2 at
#: 5,200 1.14 times it)
_SHARED_CELLS_PER_VAR = 3500
_STATIC_CELLS = 2**16  # networks whose evidence-free cliques hold at most this run one program for every evidence
_KERNEL_LARGEST = 2**20  # plans whose largest clique is at most this run as one numba program (fgkin._jtree_kernel),
_KERNEL_CELLS = 2**24    # and whose cliques hold at most this (its workspace); beyond, numpy (pairwise sums)
_CHUNK_CELLS = 2**20  # evidence sets per chunk: chunk x largest batched clique stays under this (8 MiB)


def _pattern_key(status, query, need_logz):
    """The cache key of an evidence pattern's plan (and of its record in ``JunctionEngine.sighted``)."""
    return status.tobytes(), query, need_logz


def _merged_cells(U, cliques, pos, cards):
    """Cells of the maximal cliques of an elimination (``cliques[v]`` = v and its later neighbours)."""
    total, inner = 0, set()
    for v in U:
        sc = cliques[v]
        if len(sc) > 1:
            p = min(sc[1:], key=pos.__getitem__)
            if len(cliques[p]) == len(sc) - 1:
                inner.add(p)
    for v in U:
        if v not in inner:
            total += prod([cards[x] for x in cliques[v]])
    return total


def _premultiply(ops, full):
    """Multiply small tables together (first fit, smallest first) while each product stays under an eighth of
    the clique: many small factors then cost a few passes over the clique, not one each."""
    limit = max(full // 8, 1)
    groups = []   # [shape, [tables]]
    for o in sorted(ops, key=lambda a: a.size):
        for g in groups:
            shape = tuple(max(x, y) for x, y in zip(g[0], o.shape))
            size = 1
            for x in shape:
                size *= x
            if size <= limit:
                g[0] = shape
                g[1].append(o)
                break
        else:
            groups.append([o.shape, [o]])
    out = []
    for _, tabs in groups:
        t = tabs[0]
        for o in tabs[1:]:
            t = t * o
        out.append(t)
    return out


class _Node:
    __slots__ = ("scope", "shape", "elim", "sep", "parent", "children", "fixed", "batched", "soft",
                 "child_align", "sum_axes", "down_align", "child_sum", "marg_axes", "sep_axes", "static",
                 "batched_ids", "fixed_ids")


class JunctionEngine:
    """Exact sum-product answers for batches of evidence on one graph.

    Parameters
    ----------
    tree : EliminationTree
        The evidence-free elimination structure (its order is reused).
    graph : FactorGraph
    compiled : CompiledGraph
    """

    def __init__(self, tree, graph, compiled):
        self.tree = tree
        self.cards = [int(c) for c in compiled.var_card]
        self.var_off = compiled.var_off
        self.n_states = int(self.var_off[-1])
        self.n_vars = len(self.cards)
        self.pos = [0] * self.n_vars
        for i, v in enumerate(tree.order):
            self.pos[v] = i
        self.clique_of = [None] * self.n_vars
        for c in tree.cliques:
            self.clique_of[c[0]] = c
        self.largest_clique = max((prod(self.cards[x] for x in c) for c in tree.cliques), default=1)
        self.scopes = [sc for sc, _ in tree.log_tables]
        self.tables, self.log_scale = [], np.zeros(len(graph.factors))
        self.linear = True
        for i, f in enumerate(graph.factors):
            m = float(f.values.max())
            t = f.values / m
            pos = t[t > 0]
            if pos.size and pos.min() < 1e-250:
                self.linear = False
            self.tables.append(t)
            self.log_scale[i] = np.log(m)
        self.table_off = np.cumsum([0] + [t.size for t in self.tables]).tolist()
        # each table's C-order stride per variable (the numba programs address the tables through them)
        self.factor_strides = [dict(zip(sc, _c_strides(t.shape))) for sc, t in zip(self.scopes, self.tables)]
        self.flat = np.concatenate([t.ravel() for t in self.tables]) if self.tables else np.zeros(1)   # C order
        self.factors_of = [[] for _ in range(self.n_vars)]
        for fi, sc in enumerate(self.scopes):
            for v in sc:
                self.factors_of[v].append(fi)
        # directed structure: the CPD of each variable, parents as indices
        self.cpd_of = None
        bn_parents = getattr(graph, "parents", None)
        if bn_parents is not None and getattr(graph, "is_complete", False):
            idx = {n: i for i, n in enumerate(compiled.var_names)}
            self.cpd_of = [graph._cpd_index[n] for n in compiled.var_names]
            self.parents_of = [[idx[p] for p in bn_parents[n]] for n in compiled.var_names]
        self.plans = {}
        self.sighted = set()   # patterns the shared program answered once (their plan is built the next time)
        self.max_cells = tree.max_cells
        self.static, self._static_cells = {}, 0
        self.static_limit = max(tree.total_cells, 2**16)   # cells of evidence-free tables kept across queries

    def forget(self) -> None:
        """Drop the per-pattern plans and the evidence-free tables kept across queries (their memory too).

        The elimination order and the programs serving every pattern are kept;
        the next query of each pattern meets it as on its first use (a single
        query builds its plan again; a batch's set with a pattern of its own
        goes to the shared program again).
        """
        self.plans = {k: p for k, p in self.plans.items() if k[0] == "static"}
        self.sighted.clear()
        self.static.clear()
        self._static_cells = 0

    def static_program(self, query, need_logz):
        """The program of the evidence-free cliques with every variable's likelihood row as an operand.

        No absorption and no pruning: one program serves every evidence
        pattern, built once per query and cached.

        Parameters
        ----------
        query : tuple of int or None
            Variables whose marginals are wanted (None: all).
        need_logz : bool
            Whether log Z is wanted.

        Returns
        -------
        fgkin._jtree_kernel.Program
            The flat arrays the numba program runs on.
        """
        from ._jtree_kernel import build_program

        key = ("static", query, need_logz)
        prog = self.plans.get(key)
        if prog is None:
            soft = np.full(self.n_vars, 2, np.int8)
            prog = self.plans[key] = build_program(self, self._build_plan(soft, query, need_logz), soft)
        return prog

    def is_new(self, status, query, need_logz) -> bool:
        """Whether this evidence pattern has neither a cached plan nor been answered before by the shared
        program (the second time a pattern comes, in any call, it gets its plan: :meth:`plan`; the record
        keeps up to 4,096 patterns, then starts again).

        Parameters
        ----------
        status : ndarray of int, shape (V,)
            One row of :func:`fgkin._jtree_kernel.classify_rows`' status.
        query : tuple of int or None
            Variables whose marginals are wanted (None: all).
        need_logz : bool
            Whether log Z is wanted.

        Returns
        -------
        bool
            True the first time.
        """
        key = _pattern_key(status, query, need_logz)
        return key not in self.plans and key not in self.sighted

    def sight(self, patterns, query, need_logz) -> None:
        """Record patterns answered by the shared program (see :meth:`is_new`).

        Parameters
        ----------
        patterns : iterable of ndarray of int, shape (V,)
            Rows of :func:`fgkin._jtree_kernel.classify_rows`' status.
        query : tuple of int or None
            Variables whose marginals are wanted (None: all).
        need_logz : bool
            Whether log Z is wanted.
        """
        if len(self.sighted) > 4096:
            self.sighted.clear()
        self.sighted.update(_pattern_key(p, query, need_logz) for p in patterns)

    def shares_rows(self, query, need_logz, max_cells) -> bool:
        """Whether a batch's sets with new patterns are better answered together by the evidence-free program
        (:meth:`static_program`, run by :meth:`fgkin._jtree_kernel.Program.run_rows`) than by a plan each.

        The program's workspace must hold at most ``_SHARED_CELLS_PER_VAR`` cells per variable, 2^24 cells and
        ``max_cells``, and its largest clique at most ``_KERNEL_LARGEST`` cells (beyond, numpy's pairwise sums
        serve it). The program is built, once, only for networks whose evidence-free cliques pass the first
        bound (its workspace holds at least their cells).

        Parameters
        ----------
        query : tuple of int or None
            Variables whose marginals are wanted (None: all).
        need_logz : bool
            Whether log Z is wanted.
        max_cells : int
            The query's table limit (cells per evidence set).

        Returns
        -------
        bool
            True when the shared program is the cheaper way.
        """
        bound = min(_SHARED_CELLS_PER_VAR * self.n_vars, max_cells, _ROWS_WORK_CELLS)
        if self.tree.total_cells > bound or self.largest_clique > _KERNEL_LARGEST:
            return False   # (a clique past _KERNEL_LARGEST is summed by numpy's pairwise sums, not in one pass)
        return self.static_program(query, need_logz).w_size <= bound

    # -- plans ---------------------------------------------------------------------------------------------------
    def plan(self, status, query, need_logz):
        """The pruned plan for one evidence pattern (cached).

        Parameters
        ----------
        status : ndarray of int, shape (V,)
            One row of :func:`fgkin._jtree_kernel.classify_rows`' status.
        query : tuple of int or None
            Variables whose marginals are wanted (None: all).
        need_logz : bool
            Whether log Z is wanted.

        Returns
        -------
        object
            The plan :meth:`run` takes.
        """
        key = _pattern_key(status, query, need_logz)
        p = self.plans.get(key)
        if p is None:
            if len(self.plans) > 256:   # the per-pattern plans; the evidence-free programs stay
                self.plans = {k: v for k, v in self.plans.items() if k[0] == "static"}
            p = self.plans[key] = self._build_plan(status, query, need_logz)
        return p

    def _build_plan(self, status, query, need_logz):
        n = self.n_vars
        st = status.tolist()
        # 1. barren variables (networks with a query)
        if self.cpd_of is not None and query is not None:
            keep_var = [False] * n
            stack = list(query) + [v for v in range(n) if st[v] != 0]
            while stack:
                v = stack.pop()
                if not keep_var[v]:
                    keep_var[v] = True
                    stack.extend(self.parents_of[v])
            factors = [self.cpd_of[v] for v in range(n) if keep_var[v]]
        else:
            keep_var = [True] * n
            factors = list(range(len(self.scopes)))
        free = [keep_var[v] and st[v] != 1 for v in range(n)]
        reduced = {fi: tuple(v for v in self.scopes[fi] if free[v]) for fi in factors}
        # 2. parts cut off from the query by the hard evidence
        if query is not None and not need_logz:
            root = list(range(n))

            def find(x):
                while root[x] != x:
                    root[x] = root[root[x]]
                    x = root[x]
                return x
            for r in reduced.values():
                for v in r[1:]:
                    a, b = find(r[0]), find(v)
                    if a != b:
                        root[a] = b
            wanted = {find(q) for q in query if free[q]}
            factors = [fi for fi in factors if reduced[fi] and find(reduced[fi][0]) in wanted]
            free = [free[v] and find(v) in wanted for v in range(n)]
        consts = [fi for fi in factors if not reduced[fi]]
        live = [fi for fi in factors if reduced[fi]]
        # 3. cliques: the evidence-free order restricted to the free variables, or (when the evidence makes a
        #    better one possible and the work is worth it) a new order of the reduced graph; non-maximal cliques
        #    merged into a child
        U = sorted((v for v in range(n) if free[v]), key=self.pos.__getitem__)
        cliques = {v: tuple(x for x in self.clique_of[v] if free[x]) for v in U}
        pos = self.pos
        cost = _merged_cells(U, cliques, pos, self.cards)
        if cost > _RETRIANGULATE_CELLS and U and len(U) < n:   # the evidence or the pruning changed the graph
            idx = {v: i for i, v in enumerate(U)}
            red = [tuple(idx[v] for v in reduced[fi]) for fi in live]
            try:
                order, cl, total, _, _ = best_order(len(U), red, [self.cards[v] for v in U], max_clique=self.max_cells,
                                                    max_held=self.max_cells, n_random=2,
                                                    random_above=_RANDOM_TIES_CELLS)
            except TooLarge:
                total = cost
            if total < cost:
                cliques = {U[i]: tuple(U[j] for j in c) for i, c in zip(order, cl)}
                U = [U[i] for i in order]
                pos = {v: i for i, v in enumerate(U)}
        scope_of, pvar, node_of, nodes, top = {}, {}, {}, [], []
        child_len = {}
        for v in U:
            sc = cliques[v]
            scope_of[v] = sc
            pvar[v] = min(sc[1:], key=pos.__getitem__) if len(sc) > 1 else None
            u = child_len.get(v)
            if u is not None and len(scope_of[u]) == len(sc) + 1:   # this clique lies inside u's
                k = node_of[u]
                nodes[k].elim.append(v)
                top[k] = v
            else:
                k = len(nodes)
                nd = _Node()
                nd.scope, nd.elim = tuple(sorted(sc)), [v]   # axes in variable order everywhere
                nodes.append(nd)
                top.append(v)
            node_of[v] = k
            p = pvar[v]
            if p is not None and (p not in child_len or len(scope_of[child_len[p]]) < len(sc)):
                child_len[p] = v
        # nodes, children before parents (by the position of their last eliminated variable)
        rank = sorted(range(len(nodes)), key=lambda k: pos[top[k]])
        renum = {k: i for i, k in enumerate(rank)}
        nodes = [nodes[k] for k in rank]
        top = [top[k] for k in rank]
        node_of = {v: renum[k] for v, k in node_of.items()}
        for i, nd in enumerate(nodes):
            t = top[i]
            nd.sep = tuple(sorted(scope_of[t][1:]))
            nd.parent = node_of[pvar[t]] if pvar[t] is not None else -1
            nd.children, nd.fixed, nd.batched, nd.soft, nd.batched_ids, nd.fixed_ids = [], None, None, [], [], []
            nd.shape = tuple(self.cards[v] for v in nd.scope)
        for i, nd in enumerate(nodes):
            if nd.parent >= 0:
                nodes[nd.parent].children.append(i)
        # operands: each live factor at the node of its first eliminated free variable (the numpy engine's
        # sliced and premultiplied tables are made on its first use of the plan: _numpy_operands)
        for fi in live:
            nd = nodes[node_of[min(reduced[fi], key=pos.__getitem__)]]
            if any(st[v] == 1 for v in self.scopes[fi]):
                nd.batched_ids.append(fi)
            else:
                nd.fixed_ids.append(fi)
        for v in U:
            if st[v] == 2:
                nd = nodes[node_of[v]]
                nd.soft.append(v)
        # a node whose subtree holds no evidence has the same table and message for every query: key it by
        # its structure (scope, eliminated variables, factors, children's keys) to reuse them
        if query is None:
            for nd in nodes:
                kids = [nodes[j].static for j in nd.children]
                free_of_evidence = not nd.batched_ids and not nd.soft and all(k is not None for k in kids)
                nd.static = (nd.scope, tuple(nd.elim), tuple(nd.fixed_ids), tuple(kids)) if free_of_evidence else None
        else:
            for nd in nodes:
                nd.static = None
        const = [(self.tables[fi], list(self.scopes[fi])) for fi in consts]
        log_scale = float(sum(self.log_scale[fi] for fi in factors))
        if query is None:
            need = set(range(len(nodes)))
        else:
            need = set()
            for q in query:
                if q in node_of:
                    k = node_of[q]
                    while k >= 0 and k not in need:
                        need.add(k)
                        k = nodes[k].parent
        wanted_vars = set(range(n)) if query is None else set(query)
        sizes = [prod(nd.shape) for nd in nodes]
        return dict(nodes=nodes, const=const, const_ids=consts, log_scale=log_scale, status=st, need=need,
                    wanted=wanted_vars, cells=sum(sizes), largest=max(sizes, default=1))

    def _numpy_operands(self, plan):
        """Each node's tables for the numpy engine: factors without hard evidence transposed to the clique's
        axes and premultiplied, the others kept with their observed axes first (sliced per evidence set)."""
        st, nodes = plan["status"], plan["nodes"]
        for nd in nodes:
            nd.sum_axes = tuple(1 + nd.scope.index(v) for v in nd.elim)
            nd.child_align = []
            for j in nd.children:
                sj = nodes[j].sep
                nd.child_align.append((j, [self.cards[x] if x in sj else 1 for x in nd.scope]))
            if nd.parent >= 0:
                par = nodes[nd.parent]
                nd.child_sum = tuple(1 + a for a, x in enumerate(par.scope) if x not in nd.sep)
                nd.down_align = [self.cards[x] if x in nd.sep else 1 for x in nd.scope]
            # marginals: sum the separator out once, then each eliminated variable from the small table
            nd.sep_axes = tuple(1 + a for a, x in enumerate(nd.scope) if x in nd.sep)
            rest = [x for x in nd.scope if x not in nd.sep]
            nd.marg_axes = {v: tuple(1 + a for a, x in enumerate(rest) if x != v) for v in nd.elim}
            nd.fixed, nd.batched = [], []
            for fi in nd.fixed_ids + nd.batched_ids:
                sc = self.scopes[fi]
                h = [a for a, v in enumerate(sc) if st[v] == 1]
                free_axes = sorted((a for a in range(len(sc)) if st[sc[a]] != 1), key=lambda a: nd.scope.index(sc[a]))
                shape = [self.cards[v] if v in sc and st[v] != 1 else 1 for v in nd.scope]
                t = self.tables[fi].transpose(h + free_axes)
                if h:
                    nd.batched.append((t, [sc[a] for a in h], shape))
                else:
                    nd.fixed.append(np.ascontiguousarray(t).reshape([1] + shape))
            nd.fixed = _premultiply(nd.fixed, int(np.prod(nd.shape, dtype=np.int64)))
        plan["numpy"] = True

    # -- numbers -------------------------------------------------------------------------------------------------
    def _table(self, nd, ev, states, up):
        """The product of a node's factors, evidence and children's messages, shape (B or 1,) + node shape."""
        B = ev.shape[0]
        off = self.var_off
        ops = list(nd.fixed)
        for t, hv, shape in nd.batched:
            ops.append(t[tuple(states[:, v] for v in hv)].reshape([B] + shape))
        for v in nd.soft:
            ops.append(ev[:, off[v]:off[v + 1]].reshape([B] + [self.cards[x] if x == v else 1 for x in nd.scope]))
        for j, shape in nd.child_align:
            ops.append(up[j].reshape([-1] + shape))
        full = (max((o.shape[0] for o in ops), default=1),) + nd.shape
        p = np.empty(full)
        if not ops:
            p.fill(1.0)
        elif len(ops) == 1:
            np.copyto(p, ops[0])
        else:
            ops.sort(key=lambda a: -a.size)
            np.multiply(ops[0], ops[1], out=p)   # broadcasting straight into the clique table
            for o in ops[2:]:
                p *= o
        return p

    def run(self, plan, ev, states, lw, need_logz, keep_tables=True):
        """Answers for evidence sets sharing one plan.

        With ``keep_tables=False`` only the messages are kept between the two
        passes and each clique table is computed again on the way down (half
        the speed, a fraction of the memory).

        Parameters
        ----------
        plan : object
            From :meth:`plan`.
        ev : ndarray of shape (B, n_states)
            Likelihood matrix of the sets.
        states, lw : ndarray of shape (B, V)
            From :func:`fgkin._jtree_kernel.classify_rows`.
        need_logz : bool
            Whether log Z is wanted.
        keep_tables : bool
            Keep the clique tables between the passes.

        Returns
        -------
        log_z : ndarray of shape (B,)
            Log partition function under each set's evidence.
        marginals : dict of int to ndarray of shape (B, K)
            Variable index -> marginal.
        ok : ndarray of bool, shape (B,)
            False for evidence of probability zero.
        """
        with np.errstate(divide="ignore", invalid="ignore"):   # zeros are flagged in ``ok``, never raised
            return self._run(plan, ev, states, lw, need_logz, keep_tables)

    def _run(self, plan, ev, states, lw, need_logz, keep_tables):
        if "numpy" not in plan:
            self._numpy_operands(plan)
        B = ev.shape[0]
        nodes = plan["nodes"]
        log_z = np.full(B, plan["log_scale"]) + lw.sum(axis=1)
        ok = np.ones(B, bool)
        for t, sc in plan["const"]:
            val = t[tuple(states[:, v] for v in sc)]
            ok &= val > 0
            log_z += np.log(val)
        psi, up = [None] * len(nodes), [None] * len(nodes)
        static = self.static if keep_tables else {}
        for i, nd in enumerate(nodes):
            if nd.static is not None and nd.static in static:
                psi[i], up[i], lmx = static[nd.static]
                log_z += lmx
                continue
            p = self._table(nd, ev, states, up)
            m = p.sum(axis=nd.sum_axes) if nd.sum_axes else p
            lead = m.shape[0]
            mx = m.reshape(lead, -1).max(axis=1)
            zero = ~(mx > 0)
            if zero.any():
                ok &= ~zero
                mx = np.where(zero, 1.0, mx)
            lmx = np.log(mx)
            log_z += lmx
            up[i] = m / mx.reshape((-1,) + (1,) * (m.ndim - 1))
            if keep_tables:
                psi[i] = p
                if nd.static is not None and self._static_cells + p.size <= self.static_limit:
                    static[nd.static] = (p, up[i], lmx)
                    self._static_cells += p.size
        marg = {}
        need, wanted = plan["need"], plan["wanted"]
        down = [None] * len(nodes)
        for i in range(len(nodes) - 1, -1, -1):
            if i not in need:
                continue
            nd = nodes[i]
            bel = psi[i]
            if bel is None:   # tables not kept: compute it again, and multiply the message in place
                bel = self._table(nd, ev, states, up)
                if down[i] is not None:
                    d = down[i].reshape([-1] + nd.down_align)
                    if d.shape[0] <= bel.shape[0]:
                        bel *= d
                    else:
                        bel = bel * d
            elif down[i] is not None:
                d = down[i].reshape([-1] + nd.down_align)
                if nd.static is None and d.shape[0] <= bel.shape[0]:
                    bel *= d   # this query's own table, not needed after: in place
                else:
                    bel = bel * d
            for j, _ in nd.child_align:
                if j not in need:
                    continue
                c = nodes[j]
                s = bel.sum(axis=c.child_sum) if c.child_sum else bel
                u = up[j]
                d = np.where(u > 0, s / u, 0.0)
                mx = d.reshape(d.shape[0], -1).max(axis=1)
                mx = np.where(mx > 0, mx, 1.0)
                down[j] = d / mx.reshape((-1,) + (1,) * (d.ndim - 1))
            if any(v in wanted for v in nd.elim):
                small = bel.sum(axis=nd.sep_axes) if nd.sep_axes else bel
                for v in nd.elim:
                    if v in wanted:
                        mv = small.sum(axis=nd.marg_axes[v]) if nd.marg_axes[v] else small
                        tot = mv.sum(axis=1, keepdims=True)
                        marg[v] = mv / tot
        return log_z, marg, ok
