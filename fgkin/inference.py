"""The user-facing inference entry point, :func:`infer`."""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import numba
import numpy as np

from . import batch_major, kernels
from .errors import EvidenceError
from .evidence import evidence_matrix
from .exact import DEFAULT_MAX_CELLS, elimination_tree, exact_sum

__all__ = ["infer", "InferenceResult", "ConvergenceWarning", "Marginals"]


class ConvergenceWarning(UserWarning):
    """Loopy BP stopped at its iteration cap before reaching its tolerance."""


@dataclass
class InferenceResult:
    """What :func:`infer` returns.

    Attributes
    ----------
    marginals : Mapping of str -> ndarray
        Per variable (for BP a read-only :class:`Marginals` view of one
        belief array, for exact inference a dict), the normalised marginal
        (sum mode); in max mode the normalised max-marginal (BP) or the
        indicator of the MAP state (exact).
        Shape (K,), or (B, K) for a batched query.
    log_z : float or ndarray of shape (B,)
        Natural log of the partition function under the evidence: exact for
        ``method="exact"`` and for BP on trees, the Bethe estimate for loopy
        BP; in max mode the log of the MAP score (exact) or NaN (BP).
    map_state : dict of str -> int (or ndarray of shape (B,)), or None
        Most probable joint state (max mode only).
    converged : bool or ndarray of shape (B,)
        Whether BP met its tolerance (always True for exact inference and BP on trees).
    iterations : int or ndarray of shape (B,)
        BP sweeps run (1 on trees, 0 for exact inference).
    max_change : float or ndarray
        Largest message change in the last BP sweep.
    """

    marginals: dict
    log_z: object
    map_state: dict | None
    converged: object
    iterations: object
    max_change: object = 0.0
    method: str = "bp"
    mode: str = "sum"
    batched: bool = False
    extra: dict = field(default_factory=dict)

    def marginal_frame(self):
        """Marginals of an unbatched query as a long pandas DataFrame
        (columns ``variable, state, probability``)."""
        import pandas as pd

        rows = [(v, k, float(p)) for v, m in self.marginals.items() for k, p in enumerate(np.atleast_1d(m))]
        return pd.DataFrame(rows, columns=["variable", "state", "probability"])


class Marginals(Mapping):
    """Read-only mapping variable name -> marginal, slicing one flat belief
    array on access (building a dict of views for every variable of a long
    chain costs more than the inference itself).

    ``beliefs`` is (B, n_states) or (n_states,); ``index`` maps each exposed
    name to its (start, stop) columns.
    """

    __slots__ = ("_beliefs", "_index")

    def __init__(self, beliefs, index):
        self._beliefs = beliefs
        self._index = index

    def __getitem__(self, name):
        lo, hi = self._index[name]
        return self._beliefs[..., lo:hi]

    def __iter__(self):
        return iter(self._index)

    def __len__(self):
        return len(self._index)

    def __repr__(self):
        return f"Marginals({len(self)} variables: {', '.join(list(self._index)[:5])}{', ...' if len(self) > 5 else ''})"


def _schedule(cg, schedule):
    if schedule == "auto":
        schedule = "tree" if cg.is_forest else "sequential"
    if schedule == "tree":
        if not cg.is_forest:
            raise ValueError("schedule='tree' needs a graph without cycles; use 'sequential' or 'flooding'")
        return cg.tree_sched, cg.tree_roots
    none = np.zeros(0, np.int64)
    if schedule == "sequential":
        return cg.seq_sched, none
    if schedule == "flooding":
        return cg.flood_sched, none
    raise ValueError(f"schedule must be 'auto', 'tree', 'sequential' or 'flooding', got {schedule!r}")


def _pruned_tree_plan(cg, query_idx):
    """The tree plan without the downward messages that lead to no queried variable."""
    plan = cg.tree_sched
    half = plan.shape[1] // 2
    need = set(("v", int(v)) for v in query_idx)
    keep = np.ones(plan.shape[1], bool)
    for u in range(plan.shape[1] - 1, half - 1, -1):
        kind, e = int(plan[0, u]), int(plan[1, u])
        v, f = ("v", int(cg.edge_var[e])), ("f", int(cg.edge_fac[e]))
        parent, child = (f, v) if kind == 1 else (v, f)
        if child in need:
            need.add(parent)
        else:
            keep[u] = False
    return np.ascontiguousarray(plan[:, keep])


def _raise_bad(cg, bad, B):
    if np.any(bad >= 0):
        b = int(np.flatnonzero(bad >= 0)[0])
        raise EvidenceError(
            f"evidence{'' if B == 1 else f' set {b}'} has zero probability under the model: "
            f"no state of variable {cg.var_names[bad[b]]!r} is consistent with it")


def run_bp(graph, ev, *, mode="sum", max_iter=1000, tol=1e-9, damping=0.0, schedule="auto",
           compute_log_z=True, query_idx=None, factor_beliefs=False):
    """Run the BP kernel on a likelihood matrix ``ev`` (B, n_states); low-level.

    With ``query_idx`` (variable indices) on a tree, only the beliefs of those
    variables are valid: downward messages towards other variables are skipped.
    """
    cg = graph.compile()
    sched, roots = _schedule(cg, schedule)
    exact_tree = roots.shape[0] > 0
    if exact_tree and query_idx is not None:
        key = ("plan", tuple(sorted(query_idx)))
        if key not in cg.cache:
            cg.cache[key] = _pruned_tree_plan(cg, key[1])
        sched = cg.cache[key]
    if not 0.0 <= damping < 1.0:
        raise ValueError(f"damping must be in [0, 1), got {damping}")
    B = ev.shape[0]
    beliefs = np.empty((B, cg.n_states))
    log_z = np.empty(B)
    iters = np.empty(B, np.int64)
    change = np.empty(B)
    bad = np.empty(B, np.int64)
    fbel = np.empty((B, cg.tables.shape[0] if factor_beliefs else 0))
    max_arity = int(np.max(np.diff(cg.fac_edge_ptr))) if len(cg.fac_edge_ptr) > 1 else 1
    max_card = int(cg.var_card.max())
    n_iter = 1 if exact_tree else int(max_iter)
    if exact_tree:
        damping = 0.0  # one exact two-pass sweep: damping would only bias it
    ev = np.ascontiguousarray(ev, dtype=np.float64)
    init = np.zeros((0, cg.n_msg))
    width = batch_major.block_width(cg, B, numba.get_num_threads()) if exact_tree and not factor_beliefs else 0
    if width and "dense" not in cg.cache:
        cg.cache["dense"] = batch_major.eligible(cg)
    if width and cg.cache["dense"]:
        # many evidence sets on a tree of small factors: advance blocks of them together
        batch_major.bp_tree_blocks(ev, width, sched, cg.tree_sched.shape[1] // 2, mode == "max",
                                   bool(compute_log_z and mode == "sum"), roots, cg.edge_fac, cg.var_off,
                                   cg.var_edge_ptr, cg.var_edges, cg.fac_edge_ptr, cg.fac_tab_off, cg.edge_var,
                                   cg.edge_off, cg.edge_stride, cg.tables, cg.log_scale, max_arity, beliefs,
                                   log_z, bad)
        iters[:] = 1
        change[:] = 0.0
        _raise_bad(cg, bad, B)
        return beliefs, log_z, iters, change, np.ones(B, bool)
    threaded = sched is cg.flood_sched and B < numba.get_num_threads() and numba.get_num_threads() > 1
    if threaded:
        # a single flooding query: split each sweep across threads instead of the batch, then let
        # bp_batch (with no iterations) compute beliefs and log Z from the final messages
        K_e = np.diff(cg.edge_off)
        init = np.tile(np.repeat(1.0 / K_e, K_e), (B, 1))
        n_chunks = 4 * numba.get_num_threads()   # a few blocks per thread balance uneven factors
        flood = [kernels.flood_parallel(ev[b], init[b], n_iter, float(tol), float(damping), mode == "max", n_chunks,
                                        cg.edge_fac, cg.var_off, cg.var_edge_ptr, cg.var_edges,
                                        cg.fac_edge_ptr, cg.fac_tab_off, cg.edge_var, cg.edge_off,
                                        cg.edge_stride, cg.tables, max_arity, max_card) for b in range(B)]
    kernels.bp_batch(ev, sched, 0 if threaded else n_iter, float(tol),
                     float(damping), mode == "max", bool(compute_log_z and mode == "sum"),
                     roots, cg.tree_sched.shape[1] // 2, cg.edge_fac, cg.var_off, cg.var_edge_ptr,
                     cg.var_edges, cg.fac_edge_ptr,
                     cg.fac_tab_off, cg.edge_var, cg.edge_off, cg.edge_stride, cg.tables,
                     cg.log_scale, max_arity, max_card, beliefs, fbel, log_z, iters, change, bad, init)
    if threaded:
        iters[:] = [it for it, _ in flood]
        change[:] = [ch for _, ch in flood]
    _raise_bad(cg, bad, B)
    converged = np.ones(B, bool) if exact_tree else change < tol
    if factor_beliefs:
        return beliefs, log_z, iters, change, converged, fbel
    return beliefs, log_z, iters, change, converged


def infer(graph, evidence=None, *, method: str = "bp", mode: str = "sum", max_iter: int = 1000,
          tol: float = 1e-9, damping: float = 0.0, schedule: str = "auto",
          compute_log_z: bool = True, max_cells: int = DEFAULT_MAX_CELLS,
          query=None, factor_beliefs: bool = False) -> InferenceResult:
    """Marginals, log Z and MAP states of a factor graph under evidence.

    Parameters
    ----------
    graph : FactorGraph
    evidence : dict or pandas.DataFrame, optional
        Variable name -> hard state (int or label), soft likelihood (float
        vector of length K), or a batch of either (int vector of length B, or
        float array (B, K)). A DataFrame gives one batch row per row; its
        population-coded columns are encoded into soft evidence.
    method : {"bp", "exact"}
        Belief propagation (exact on trees, loopy otherwise) or the exact
        elimination-tree engine.
    mode : {"sum", "max"}
        Sum-product marginals or max-product (MAP).
    max_iter, tol, damping : int, float, float
        Loopy-BP iteration cap, tolerance on the largest message change, and
        damping in [0, 1) (the weight of the old message). On trees the
        two-pass schedule is exact in one sweep and ignores ``damping``.
    schedule : {"auto", "tree", "sequential", "flooding"}
        ``auto`` uses the exact two-pass schedule on trees and forests and the
        sequential schedule on loopy graphs.
    compute_log_z : bool
        Skip the log Z computation when False (saves a pass over the factors).
    max_cells : int
        Exact inference refuses (:class:`TableSizeError`) to build a clique
        table larger than this.
    query : sequence of str, optional
        Only these variables' marginals are returned. On trees BP then skips
        the downward messages that lead elsewhere, which makes queries such as
        inverse kinematics (evidence on many variables, one answer wanted) faster.
    factor_beliefs : bool
        Also return each factor's normalised joint posterior (``extra["factor_beliefs"]``,
        a list in factor order, each of the table's shape, with a leading batch
        axis for batched queries); used by EM's E-step.

    Returns
    -------
    InferenceResult
    """
    if mode not in ("sum", "max"):
        raise ValueError(f"mode must be 'sum' or 'max', got {mode!r}")
    cg = graph.compile()
    ev, batched = evidence_matrix(graph, cg, evidence)
    names = cg.var_names
    query_idx = None
    if query is not None:
        query = [query] if isinstance(query, str) else list(query)
        for q in query:
            if q not in graph.variables:
                raise EvidenceError(f"query for unknown variable {q!r}")
        query_idx = [names.index(q) for q in query]
    if method == "bp":
        out = run_bp(graph, ev, mode=mode, max_iter=max_iter, tol=tol, damping=damping,
                     schedule=schedule, compute_log_z=compute_log_z, query_idx=query_idx,
                     factor_beliefs=factor_beliefs)
        beliefs, log_z, iters, change, conv = out[:5]
        if not conv.all():
            warnings.warn(f"loopy BP did not converge in {max_iter} iterations "
                          f"(largest message change {change.max():.3g} > tol {tol:g})",
                          ConvergenceWarning, stacklevel=2)
        rows = beliefs if batched else beliefs[0]
        if "columns" not in cg.cache:
            off = cg.var_off.tolist()
            cg.cache["columns"] = {n: (off[i], off[i + 1]) for i, n in enumerate(names)}
        cols = cg.cache["columns"]
        marg = Marginals(rows, cols if query is None else {q: cols[q] for q in query})
        map_state = None
        if mode == "max":
            map_state = {n: np.argmax(m, axis=-1) for n, m in marg.items()}
        res = InferenceResult(marg, log_z, map_state, conv, iters, change, "bp", mode, batched)
        if factor_beliefs:
            fb = out[5]
            res.extra["factor_beliefs"] = [
                fb[:, cg.fac_tab_off[i]:cg.fac_tab_off[i + 1]].reshape((-1,) + f.values.shape)
                for i, f in enumerate(graph.factors)]
    elif method == "exact":
        B = ev.shape[0]
        if mode == "sum" and not factor_beliefs:   # evidence absorbed, pruned, linear space (fgkin.jtree)
            lz, margs = exact_sum(graph, cg, ev, query_idx=query_idx, compute_log_z=compute_log_z,
                                  max_cells=max_cells)
            out = {"log_z": lz, "marginals": margs}
        else:
            tree = elimination_tree(graph, cg, max_cells)
            # evidence sets share numpy operations, in chunks that keep memory under max_cells
            chunk = max(1, min(B, max_cells // max(1, tree.log_cells)))
            parts = []
            for lo in range(0, B, chunk):
                with np.errstate(divide="ignore"):
                    log_ev = [np.log(ev[lo:lo + chunk, cg.var_off[i]:cg.var_off[i + 1]]) for i in range(len(names))]
                parts.append(tree.run(log_ev, mode, factor_beliefs=factor_beliefs and mode == "sum"))
            out = {}
            for key in parts[0]:
                if isinstance(parts[0][key], list):
                    out[key] = [np.concatenate([p[key][i] for p in parts]) for i in range(len(parts[0][key]))]
                else:
                    out[key] = np.concatenate([p[key] for p in parts])
        log_z = out["log_z" if mode == "sum" else "log_max"]
        if np.any(np.isneginf(log_z)) or (mode == "max" and not np.all(np.isfinite(log_z))):
            b = int(np.flatnonzero(~np.isfinite(log_z))[0])
            raise EvidenceError(f"evidence{'' if B == 1 else f' set {b}'} has zero probability under the model")
        if mode == "sum":
            marg = {n: out["marginals"][i] for i, n in enumerate(names) if out["marginals"][i] is not None}
            map_state = None
        else:
            maps = out["map"]
            marg = {n: np.eye(cg.var_card[i])[maps[:, i]] for i, n in enumerate(names)}
            map_state = {n: maps[:, i] for i, n in enumerate(names)}
        if query_idx is not None:
            marg = {names[i]: marg[names[i]] for i in query_idx}
        res = InferenceResult(marg, log_z, map_state, np.ones(B, bool), np.zeros(B, np.int64),
                              np.zeros(B), "exact", mode, batched)
        if factor_beliefs and mode == "sum":
            res.extra["factor_beliefs"] = out["factor_beliefs"]
    else:
        raise ValueError(f"method must be 'bp' or 'exact', got {method!r}")
    if not batched:
        if method == "exact":
            res.marginals = {n: m[0] for n, m in res.marginals.items()}
        if "factor_beliefs" in res.extra:
            res.extra["factor_beliefs"] = [fb[0] for fb in res.extra["factor_beliefs"]]
        res.log_z = float(res.log_z[0])
        if res.map_state is not None:
            res.map_state = {n: int(np.asarray(s).reshape(-1)[0]) for n, s in res.map_state.items()}
        res.converged = bool(res.converged[0])
        res.iterations = int(res.iterations[0])
        res.max_change = float(res.max_change[0])
    return res
