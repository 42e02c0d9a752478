"""The user-facing inference entry point, :func:`infer`, and its result type.

:func:`infer` validates its arguments, turns the evidence into a likelihood
matrix, picks an engine (``method="auto"``) and hands over to one function
per engine, :func:`infer_bp` or :func:`infer_exact`, each returning one
:class:`InferenceResult`.
"""

from __future__ import annotations

import math
import numbers
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numba
import numpy as np

from . import batch_major, kernels, logbp, pair_tree
from .errors import EvidenceError, ModelError, ParameterError, TableSizeError
from .evidence import SparseEvidence, _dense, _evidence_items, resolve_name
from .exact import DEFAULT_MAX_CELLS, EliminationTree, exact_sum

if TYPE_CHECKING:
    import pandas as pd

    from .graph import FactorGraph

__all__ = ["infer", "infer_bp", "infer_exact", "choose_method", "run_bp", "InferenceResult", "Marginals",
           "ConvergenceWarning", "ApproximationWarning"]

METHODS = ("auto", "bp", "exact")
MODES = ("sum", "max")
SCHEDULES = ("auto", "tree", "sequential", "flooding")


class ConvergenceWarning(UserWarning):
    """Loopy BP stopped at its iteration cap before reaching its tolerance (or produced NaN).

    Examples
    --------
    Two sweeps of loopy BP on a triangle are not enough:

    >>> import warnings, fgkin
    >>> g = fgkin.FactorGraph()
    >>> for v in "abc":
    ...     _ = g.add_variable(v, 2)
    >>> _ = g.add_factor(["a"], [1.0, 3.0])
    >>> for scope in (["a", "b"], ["b", "c"], ["c", "a"]):
    ...     _ = g.add_factor(scope, [[5.0, 1.0], [1.0, 5.0]])
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     res = fgkin.infer(g, method="bp", max_iter=2)
    >>> res.converged, [w.category.__name__ for w in caught]
    (False, ['ApproximationWarning', 'ConvergenceWarning'])
    """


class ApproximationWarning(UserWarning):
    """The answer is approximate: loopy BP on a graph with cycles.

    Examples
    --------
    >>> import warnings, fgkin
    >>> g = fgkin.FactorGraph()
    >>> for v in "abc":
    ...     _ = g.add_variable(v, 2)
    >>> for scope in (["a", "b"], ["b", "c"], ["c", "a"]):     # a cycle
    ...     _ = g.add_factor(scope, [[5.0, 1.0], [1.0, 5.0]])
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     res = fgkin.infer(g, method="bp")
    >>> res.exact, [w.category.__name__ for w in caught]
    (False, ['ApproximationWarning'])
    """


class Marginals(Mapping):
    """Read-only mapping variable name -> marginal.

    Slices one flat belief array on access (building a dict of views for
    every variable of a long chain costs more than the inference itself).
    Integer keys find variables named by their decimal string (graphs read
    from .fg/.uai files). Built by :func:`infer`.

    Parameters
    ----------
    beliefs : ndarray of shape (B, n_states) or (n_states,)
        The normalised beliefs of all variables side by side; made
        read-only (so are the arrays handed out).
    index : dict of str to (int, int)
        Each exposed variable name -> its (start, stop) columns.

    Examples
    --------
    >>> import fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("a", 2); _ = g.add_variable("b", 3)
    >>> _ = g.add_factor(["a", "b"], [[1.0, 1.0, 2.0], [2.0, 1.0, 1.0]])
    >>> m = fgkin.infer(g).marginals
    >>> m
    Marginals(2 variables: a, b)
    >>> sorted(m), m["b"].round(3).tolist()
    (['a', 'b'], [0.375, 0.25, 0.375])
    >>> m["b"].flags.writeable
    False
    """

    __slots__ = ("_beliefs", "_index")

    def __init__(self, beliefs: np.ndarray, index: dict[str, tuple[int, int]]):
        beliefs.setflags(write=False)
        self._beliefs = beliefs
        self._index = index

    def __getitem__(self, name):
        try:
            lo, hi = self._index[name]
        except (KeyError, TypeError):
            if isinstance(name, (numbers.Integral, np.integer)) and not isinstance(name, (bool, np.bool_)) \
                    and str(int(name)) in self._index:
                lo, hi = self._index[str(int(name))]
            else:
                raise KeyError(name) from None
        return self._beliefs[..., lo:hi]

    def __iter__(self):
        return iter(self._index)

    def __len__(self):
        return len(self._index)

    def __repr__(self):
        return f"Marginals({len(self)} variables: {', '.join(list(self._index)[:5])}{', ...' if len(self) > 5 else ''})"


@dataclass
class InferenceResult:
    """What :func:`infer` returns, whichever engine ran.

    Attributes
    ----------
    marginals : Marginals
        Read-only mapping variable name -> normalised marginal (sum mode);
        in max mode the normalised max-marginal (BP) or the indicator of the
        MAP state (exact). Shape (K,), or (B, K) for a batched query.
    log_z : float or ndarray of shape (B,)
        Natural log of the partition function under the evidence: exact when
        ``exact`` is True, the Bethe estimate for loopy BP; in max mode the
        log of the MAP score (exact) or NaN (BP).
    map_state : dict of str -> int (or ndarray of shape (B,)), or None
        Most probable joint state (max mode only), as state indices; see
        :meth:`map_labels` for labels.
    converged : bool or ndarray of shape (B,)
        Whether BP met its tolerance and produced finite numbers (always True
        for exact inference and BP on trees).
    iterations : int or ndarray of shape (B,)
        BP sweeps run (1 on trees, 0 for exact inference).
    max_change : float or ndarray
        Largest message change in the last BP sweep.
    method : {"bp", "exact"}
        The engine that ran (``method="auto"`` resolved).
    exact : bool
        True when the answer is exact (exact inference, or two-pass BP on a
        forest); False for loopy BP.
    mode : {"sum", "max"}
    batched : bool
        Whether the arrays carry a leading batch axis.
    factor_beliefs : list of ndarray, or None
        With ``infer(..., factor_beliefs=True)`` (sum mode): each factor's
        normalised joint posterior, in factor order, of the table's shape
        (with a leading batch axis for batched queries).
    variables : dict of str to Variable
        The graph's variables (for state labels in :meth:`map_labels` and
        :meth:`marginal_frame`).

    Examples
    --------
    >>> import numpy as np, fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("rain", 2, ["no", "yes"]); _ = g.add_variable("wet", 2)
    >>> _ = g.add_factor(["rain", "wet"], [[0.4, 0.1], [0.1, 0.4]])
    >>> res = fgkin.infer(g, evidence={"wet": 1})
    >>> res.method, res.exact, res.converged, res.marginals["rain"].round(2).tolist()   # BP is exact on a tree
    ('bp', True, True, [0.2, 0.8])
    >>> round(float(np.exp(res.log_z)), 3)                     # P(wet = 1)
    0.5
    >>> fgkin.infer(g, evidence={"wet": 1}, mode="max").map_labels()
    {'rain': 'yes', 'wet': 1}
    """

    marginals: Marginals
    log_z: object
    map_state: dict | None
    converged: object
    iterations: object
    max_change: object = 0.0
    method: str = "bp"
    exact: bool = False
    mode: str = "sum"
    batched: bool = False
    factor_beliefs: list | None = None
    variables: dict = field(default_factory=dict, repr=False)

    def _label(self, name, state):
        var = self.variables.get(name)
        return var.labels[state] if var is not None and var.labels is not None else state

    def map_labels(self) -> dict:
        """The MAP state with each variable's state labels (indices for variables without labels).

        Returns
        -------
        dict of str -> label (or list of B labels for a batched query)

        Raises
        ------
        ParameterError
            The result is not from ``mode="max"``.
        """
        if self.map_state is None:
            raise ParameterError("map_labels needs a result of infer(..., mode='max')")
        if self.batched:
            return {n: [self._label(n, int(s)) for s in st] for n, st in self.map_state.items()}
        return {n: self._label(n, int(s)) for n, s in self.map_state.items()}

    def marginal_frame(self) -> pd.DataFrame:
        """Marginals as a long pandas DataFrame.

        Returns
        -------
        pandas.DataFrame
            Columns ``variable, state, label, probability`` (``label`` is the
            state's label, or the index for variables without labels), with
            a leading ``query`` column (0..B-1) for batched results.
        """
        import pandas as pd

        parts = []
        for v, m in self.marginals.items():
            m = np.atleast_2d(m)
            B, K = m.shape
            var = self.variables.get(v)
            labels = var.labels if var is not None and var.labels is not None else list(range(K))
            parts.append(pd.DataFrame({
                "query": np.repeat(np.arange(B), K), "variable": v, "state": np.tile(np.arange(K), B),
                "label": np.tile(np.array(labels, dtype=object), B), "probability": m.ravel()}))
        cols = ["query", "variable", "state", "label", "probability"]
        df = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=cols)
        return df[cols] if self.batched else df[cols[1:]]


class BPOutput(NamedTuple):
    """Raw per-query output of :func:`run_bp`, every array with a leading batch axis.

    Attributes
    ----------
    beliefs : ndarray of shape (B, n_states)
        Normalised beliefs of all variables side by side.
    log_z : ndarray of shape (B,)
        Log partition function (Bethe estimate on loopy graphs).
    iterations : ndarray of shape (B,)
        Sweeps run.
    max_change : ndarray of shape (B,)
        Largest message change in the last sweep.
    converged : ndarray of bool, shape (B,)
        Whether the tolerance was met.
    factor_beliefs : ndarray of shape (B, n_table_cells) or None
        Joint posteriors of the factors, flat (when asked for).
    """

    beliefs: np.ndarray       # (B, n_states)
    log_z: np.ndarray         # (B,)
    iterations: np.ndarray    # (B,)
    max_change: np.ndarray    # (B,)
    converged: np.ndarray     # (B,) bool
    factor_beliefs: np.ndarray | None  # (B, n_table_cells) or None


# ----------------------------------------------------------------------------- argument checks
def _check_choice(arg, value, choices):
    if not isinstance(value, str) or value not in choices:
        raise ParameterError(f"{arg} must be one of {', '.join(repr(c) for c in choices)}; got {value!r}")


def _check_int(arg, value, low):
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)) \
            or value < low:
        raise ParameterError(f"{arg} must be an integer >= {low}; got {value!r}")
    return int(value)


def _check_real(arg, value, low, high, high_open=True):
    ok = isinstance(value, (numbers.Real, np.floating)) and not isinstance(value, (bool, np.bool_))
    if ok:
        v = float(value)
        ok = np.isfinite(v) and low <= v and (v < high if high_open else v <= high)
    if not ok:
        raise ParameterError(f"{arg} must be a number in [{low}, {high}{')' if high_open else ']'}; got {value!r}")
    return float(value)


_DEFAULT_OPTIONS = ("auto", "sum", 1000, 1e-9, 0.0, "auto", DEFAULT_MAX_CELLS)
_DEFAULT_TYPES = tuple(type(v) for v in _DEFAULT_OPTIONS)


def _check_options(method, mode, max_iter, tol, damping, schedule, max_cells):
    opts = (method, mode, max_iter, tol, damping, schedule, max_cells)
    if tuple(map(type, opts)) == _DEFAULT_TYPES and opts == _DEFAULT_OPTIONS:
        return   # the defaults (most calls): valid; the checks below cost as much as a short chain's BP
    _check_choice("method", method, METHODS)
    _check_choice("mode", mode, MODES)
    _check_choice("schedule", schedule, SCHEDULES)
    _check_int("max_iter", max_iter, 1)
    _check_int("max_cells", max_cells, 1)
    _check_real("tol", tol, 0.0, np.inf)
    _check_real("damping", damping, 0.0, 1.0)


# ----------------------------------------------------------------------------- method choice
def _elimination(cg, graph, max_cells):
    """The cached elimination tree for ``max_cells``, or the cached TableSizeError refusing it."""
    key = ("elimination", max_cells)
    if key not in cg.cache:
        try:
            cg.cache[key] = EliminationTree.build(cg, graph, max_cells)
        except TableSizeError as exc:
            cg.cache[key] = exc
    return cg.cache[key]


def choose_method(graph, max_cells: int = DEFAULT_MAX_CELLS):
    """The engine ``method="auto"`` runs, and why.

    BP where it is exact and fast (a forest whose tables float64 represents
    after scaling), else exact inference when its elimination fits under
    ``max_cells``, else BP: exact on a forest (in log space when a table's
    entries span more than float64's range), loopy and approximate otherwise.

    Parameters
    ----------
    graph : FactorGraph
        The model.
    max_cells : int
        Largest clique table exact inference may build.

    Returns
    -------
    method : {"bp", "exact"}
    reason : str or None
        Why the answer will be approximate (None when it is exact).
    """
    cg = graph.compile()
    if cg.is_forest and not cg.lossy:
        return "bp", None
    tree = _elimination(cg, graph, max_cells)
    if not isinstance(tree, TableSizeError):
        return "exact", None
    if cg.is_forest:
        return "bp", None
    return "bp", f"the graph has cycles and exact inference does not fit ({tree}); answered by loopy BP, " \
                 f"which is approximate"


# ----------------------------------------------------------------------------- BP
def _schedule(cg, schedule):
    if schedule == "auto":
        schedule = "tree" if cg.is_forest else "sequential"
    if schedule == "tree":
        if not cg.is_forest:
            raise ParameterError("schedule='tree' needs a graph without cycles; use 'sequential' or 'flooding'")
        return cg.tree_sched, cg.tree_roots
    none = np.zeros(0, np.int64)
    if schedule == "sequential":
        return cg.seq_sched, none
    return cg.flood_sched, none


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


def _log_tables(graph, cg):
    """The factors' own tables, logged, in the flat layout of ``cg.tables`` (no scaling, nothing flushed);
    computed once per compiled graph (dropped with the other derived tables when a factor's values change)."""
    key = ("log_tables",)
    if key not in cg.cache:
        with np.errstate(divide="ignore"):
            cg.cache[key] = (np.concatenate([np.log(f.values).ravel() for f in graph.factors]) if graph.factors
                             else np.zeros(0))
    return cg.cache[key]


def _run_log(graph, cg, ev, sched, roots, n_iter, tol, damping, maxprod, want_logz, factor_beliefs):
    """run_bp's log-space path (:mod:`fgkin.logbp`), for graphs with lossy factors."""
    B = ev.shape[0]
    beliefs = np.empty((B, cg.n_states))
    fbel = np.empty((B, cg.tables.shape[0] if factor_beliefs else 0))
    log_z = np.empty(B)
    iters = np.empty(B, np.int64)
    change = np.empty(B)
    bad = np.empty(B, np.int64)
    with np.errstate(divide="ignore"):
        lev = np.log(np.ascontiguousarray(ev, dtype=np.float64))
    logbp.bp_log(lev, _log_tables(graph, cg), sched, n_iter, float(tol), float(damping), maxprod, want_logz,
                 roots, cg.tree_sched.shape[1] // 2, cg.arrays, int(cg.var_card.max()), beliefs, fbel, log_z,
                 iters, change, bad)
    _raise_bad(cg, bad, B)
    converged = np.ones(B, bool) if roots.shape[0] > 0 else change < tol
    return BPOutput(beliefs, log_z, iters, change, converged, fbel if factor_beliefs else None)


# the one-sweep constants of a single exact-tree query (read-only: results may hand them out)
_ONE_SWEEP, _NO_CHANGE, _CONVERGED = np.ones(1, np.int64), np.zeros(1), np.ones(1, bool)
for _a in (_ONE_SWEEP, _NO_CHANGE, _CONVERGED):
    _a.setflags(write=False)


def run_bp(graph, ev, *, mode="sum", max_iter=1000, tol=1e-9, damping=0.0, schedule="auto",
           compute_log_z=True, query_idx=None, factor_beliefs=False, log_space=None) -> BPOutput:
    """Run the BP kernels on a likelihood matrix; low-level, arguments unchecked.

    Graphs with a factor whose entries span more than float64's range
    (``cg.lossy``) run in log space (:mod:`fgkin.logbp`), exact on forests.

    Parameters
    ----------
    graph : FactorGraph
        The model (compiled on first use).
    ev : ndarray of shape (B, n_states), or SparseEvidence
        Likelihood matrix: one row per query over the flat states of all
        variables (``CompiledGraph.var_off``), or for one query its observed
        variables' likelihoods (:class:`fgkin.evidence.SparseEvidence`), as
        :func:`infer` builds them.
    mode : {"sum", "max"}
        Sum-product or max-product.
    max_iter : int
        Loopy-BP iteration cap.
    tol : float
        Tolerance on the largest message change.
    damping : float
        Weight of the old message, in [0, 1).
    schedule : {"auto", "tree", "sequential", "flooding"}
        Message schedule (see :func:`infer`).
    compute_log_z : bool
        Compute the (Bethe) log Z.
    query_idx : sequence of int, optional
        Variable indices whose beliefs are wanted (on trees the other
        downward messages are skipped; their beliefs are not valid).
    factor_beliefs : bool
        Also compute each factor's joint posterior.
    log_space : bool, optional
        True forces the log-space kernels (tests), False forbids them; by
        default they run when a table is lossy in probability space.

    Returns
    -------
    BPOutput
        Per-query arrays with a leading batch axis.

    Raises
    ------
    EvidenceError
        Evidence of probability zero.
    """
    cg = graph.compile()
    G = cg.arrays
    sched, roots = _schedule(cg, schedule)
    exact_tree = roots.shape[0] > 0
    sparse = isinstance(ev, SparseEvidence)
    if sparse and not (exact_tree and query_idx is None and not factor_beliefs):
        ev, sparse = ev.dense(cg), False
    if log_space or (log_space is None and cg.lossy):
        if sparse:
            ev = ev.dense(cg)
        return _run_log(graph, cg, ev, sched, roots, 1 if exact_tree else int(max_iter), tol,
                        0.0 if exact_tree else damping, mode == "max", bool(compute_log_z and mode == "sum"),
                        factor_beliefs)
    if exact_tree and query_idx is not None:
        key = ("plan", tuple(sorted(query_idx)))
        if key not in cg.cache:
            cg.cache[key] = _pruned_tree_plan(cg, key[1])
        sched = cg.cache[key]
    B = 1 if sparse else ev.shape[0]
    want_logz = bool(compute_log_z and mode == "sum")
    if exact_tree and B == 1 and query_idx is None and not factor_beliefs:
        if "pair_plan" not in cg.cache:
            cg.cache["pair_plan"] = pair_tree.plan(cg)
        P = cg.cache["pair_plan"]
        if P is not None:
            # one query on a forest of pairwise factors: variable-to-variable messages, little bookkeeping
            vals, at, ones = (ev.values, ev.at, 0) if sparse else (ev[0], cg.var_off[:-1], -1)
            lz, bv, belief = pair_tree.pair_tree(vals, at, ones, P.packed, cg.var_off, cg.tables, cg.log_scale,
                                                 mode == "max", want_logz)
            if bv >= 0:
                _raise_bad(cg, np.array([bv]), 1)
            return BPOutput(belief[None], np.array([lz]), _ONE_SWEEP, _NO_CHANGE, _CONVERGED, None)
    if sparse:
        ev = ev.dense(cg)
    beliefs = np.empty((B, cg.n_states))
    log_z = np.empty(B)
    iters = np.empty(B, np.int64)
    change = np.empty(B)
    bad = np.empty(B, np.int64)
    fbel = np.empty((B, cg.tables.shape[0] if factor_beliefs else 0))
    if "sizes" not in cg.cache:
        cg.cache["sizes"] = (int(np.max(np.diff(cg.fac_edge_ptr))) if len(cg.fac_edge_ptr) > 1 else 1,
                             int(cg.var_card.max()))
    max_arity, max_card = cg.cache["sizes"]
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
                                   want_logz, roots, G, max_arity, beliefs, log_z, bad)
        iters[:] = 1
        change[:] = 0.0
        _raise_bad(cg, bad, B)
        return BPOutput(beliefs, log_z, iters, change, np.ones(B, bool), None)
    threaded = sched is cg.flood_sched and B < numba.get_num_threads() and numba.get_num_threads() > 1
    if threaded:
        # a single flooding query: split each sweep across threads instead of the batch, then let
        # bp_batch (with no iterations) compute beliefs and log Z from the final messages
        K_e = np.diff(cg.edge_off)
        init = np.tile(np.repeat(1.0 / K_e, K_e), (B, 1))
        n_chunks = 4 * numba.get_num_threads()   # a few blocks per thread balance uneven factors
        flood = [kernels.flood_parallel(ev[b], init[b], n_iter, float(tol), float(damping), mode == "max", n_chunks,
                                        G, max_arity, max_card) for b in range(B)]
    run = kernels.bp_serial if B == 1 else kernels.bp_batch   # one query: no thread pool wake-up
    run(ev, sched, 0 if threaded else n_iter, float(tol), float(damping), mode == "max", want_logz,
        roots, cg.tree_sched.shape[1] // 2, G, max_arity, max_card, beliefs, fbel, log_z, iters, change, bad, init)
    if threaded:
        iters[:] = [it for it, _ in flood]
        change[:] = [ch for _, ch in flood]
    _raise_bad(cg, bad, B)
    converged = np.ones(B, bool) if exact_tree else change < tol
    return BPOutput(beliefs, log_z, iters, change, converged, fbel if factor_beliefs else None)


def _columns(cg, query_idx):
    if "columns" not in cg.cache:
        off = cg.var_off.tolist()
        cg.cache["columns"] = {n: (off[i], off[i + 1]) for i, n in enumerate(cg.var_names)}
    cols = cg.cache["columns"]
    return cols if query_idx is None else {cg.var_names[i]: cols[cg.var_names[i]] for i in query_idx}


def _split_factor_beliefs(graph, cg, flat):
    return [flat[:, cg.fac_tab_off[i]:cg.fac_tab_off[i + 1]].reshape((-1,) + f.values.shape)
            for i, f in enumerate(graph.factors)]


def infer_bp(graph, ev, batched, *, mode="sum", max_iter=1000, tol=1e-9, damping=0.0, schedule="auto",
             compute_log_z=True, query_idx=None, factor_beliefs=False, warn_stacklevel=2) -> InferenceResult:
    """Belief propagation on a likelihood matrix (the BP engine of :func:`infer`).

    Exact on forests (two-pass schedule, in log space where a table's
    entries span more than float64's range); loopy BP on graphs with cycles
    (:func:`infer` warns that its answer is approximate).

    Parameters
    ----------
    graph : FactorGraph
        The model (compiled on first use).
    ev : ndarray of shape (B, n_states), or SparseEvidence
        Likelihood matrix: one row per query over the flat states of all
        variables (``CompiledGraph.var_off``), or for one query its observed
        variables' likelihoods (:class:`fgkin.evidence.SparseEvidence`), as
        :func:`infer` builds them.
    batched : bool
        Whether the result keeps the leading batch axis.
    mode : {"sum", "max"}
        Sum-product or max-product.
    max_iter : int
        Loopy-BP iteration cap.
    tol : float
        Tolerance on the largest message change.
    damping : float
        Weight of the old message, in [0, 1).
    schedule : {"auto", "tree", "sequential", "flooding"}
        Message schedule (see :func:`infer`).
    compute_log_z : bool
        Compute the (Bethe) log Z.
    query_idx : sequence of int, optional
        Variable indices whose beliefs are wanted (on trees the other
        downward messages are skipped; their beliefs are not valid).
    factor_beliefs : bool
        Also compute each factor's joint posterior.
    warn_stacklevel : int
        ``stacklevel`` of the warnings (so they point at the user's call).

    Returns
    -------
    InferenceResult
        With ``method="bp"``; ``exact`` True on forests of representable tables.

    Raises
    ------
    EvidenceError
        Evidence of probability zero.

    Warns
    -----
    ConvergenceWarning
        Loopy BP did not converge, or produced NaN.
    """
    cg = graph.compile()
    out = run_bp(graph, ev, mode=mode, max_iter=max_iter, tol=tol, damping=damping, schedule=schedule,
                 compute_log_z=compute_log_z, query_idx=query_idx, factor_beliefs=factor_beliefs)
    conv = out.converged
    if out.beliefs.shape[0] == 1:   # one query: Python scalars (a numpy reduction costs a microsecond each)
        b = out.beliefs[0]   # b.b is NaN exactly when an entry is (squares never cancel); BLAS beats sum()
        n_nan = int(math.isnan(np.dot(b, b)) or (compute_log_z and mode == "sum" and math.isnan(out.log_z[0])))
        if n_nan:
            conv = np.zeros(1, bool)
        ok = bool(conv[0])
    else:
        nan = np.isnan(out.beliefs.sum(axis=1))   # NaN anywhere in a row makes its sum NaN
        if compute_log_z and mode == "sum":
            nan |= np.isnan(out.log_z)
        n_nan = int(nan.sum())
        if n_nan:
            conv = conv & ~nan
        ok = bool(conv.all())
    if n_nan:
        warnings.warn(f"BP produced NaN in {n_nan} of {out.beliefs.shape[0]} queries (reported as not converged); "
                      f"use method='exact'", ConvergenceWarning, stacklevel=warn_stacklevel)
    elif not ok:
        warnings.warn(f"loopy BP did not converge in {max_iter} iterations "
                      f"(largest message change {out.max_change.max():.3g} > tol {tol:g})",
                      ConvergenceWarning, stacklevel=warn_stacklevel)
    exact = bool(cg.is_forest) and ok
    marg = Marginals(out.beliefs if batched else out.beliefs[0], _columns(cg, query_idx))
    map_state = None
    if mode == "max":   # one kernel call, not an argmax per variable (7 ms on a chain of 1,000)
        idx = np.arange(cg.n_vars) if query_idx is None else np.asarray(query_idx, dtype=np.int64)
        arg = kernels.argmax_states(out.beliefs, cg.var_off, idx)
        names = [cg.var_names[i] for i in idx.tolist()]
        map_state = dict(zip(names, np.ascontiguousarray(arg.T))) if batched else dict(zip(names, arg[0].tolist()))
    fb = _split_factor_beliefs(graph, cg, out.factor_beliefs) if out.factor_beliefs is not None else None
    res = InferenceResult(marg, out.log_z, map_state, conv, out.iterations, out.max_change, "bp", exact, mode,
                          batched, fb, graph.variables)
    return _unbatch(res)


# ----------------------------------------------------------------------------- exact
def infer_exact(graph, ev, batched, *, mode="sum", max_cells=DEFAULT_MAX_CELLS, query_idx=None,
                factor_beliefs=False, compute_log_z=True) -> InferenceResult:
    """Exact inference on an elimination tree (the exact engine of :func:`infer`).

    Parameters
    ----------
    graph : FactorGraph
        The model (compiled on first use).
    ev : ndarray of shape (B, n_states), or SparseEvidence
        Likelihood matrix: one row per query over the flat states of all
        variables (``CompiledGraph.var_off``), or for one query its observed
        variables' likelihoods (:class:`fgkin.evidence.SparseEvidence`), as
        :func:`infer` builds them.
    batched : bool
        Whether the result keeps the leading batch axis.
    mode : {"sum", "max"}
        Marginals or MAP.
    max_cells : int
        Largest clique table (and total of tables held at once) allowed.
    query_idx : sequence of int, optional
        Variable indices whose marginals are returned.
    factor_beliefs : bool
        Also return each factor's joint posterior.
    compute_log_z : bool
        False: log Z is reported as NaN (as by BP) and, for sum-product marginals of a query, the parts
        of the graph the evidence separates from the query may be skipped (:func:`fgkin.exact.exact_sum`;
        small networks run one program over the whole graph): evidence there then goes unchecked for
        probability zero.

    Returns
    -------
    InferenceResult
        With ``method="exact"`` and ``exact=True``.

    Raises
    ------
    TableSizeError
        A clique would exceed ``max_cells``, or the tables would not fit in memory.
    EvidenceError
        Evidence of probability zero.
    """
    cg = graph.compile()
    if isinstance(ev, SparseEvidence):
        ev = ev.dense(cg)
    names = cg.var_names
    B = ev.shape[0]
    tree = _elimination(cg, graph, max_cells)
    if isinstance(tree, TableSizeError):
        err = type(tree)(*tree.args)   # the cached refusal, with its sizes
        err.__dict__.update(tree.__dict__)
        raise err
    if mode == "sum" and not factor_beliefs:   # evidence absorbed, pruned, linear space (fgkin.jtree)
        lz, beliefs = exact_sum(graph, cg, ev, query_idx=query_idx, compute_log_z=compute_log_z,
                                max_cells=max_cells)
        marg = Marginals(beliefs if batched else beliefs[0], _columns(cg, query_idx))
        res = InferenceResult(marg, np.asarray(lz, dtype=float), None, np.ones(B, bool), np.zeros(B, np.int64),
                              np.zeros(B), "exact", True, mode, batched, None, graph.variables)
        return _unbatch(res)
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
    if mode == "sum" and not compute_log_z:
        log_z = np.full(B, np.nan)
    map_state = None
    if mode == "sum":
        beliefs = np.concatenate(out["marginals"], axis=1) if names else np.zeros((B, 0))
    else:
        maps = out["map"]
        beliefs = np.zeros((B, cg.n_states))
        rows = np.arange(B)
        for i in range(len(names)):
            beliefs[rows, cg.var_off[i] + maps[:, i]] = 1.0
        map_state = {n: maps[:, i] for i, n in enumerate(names)}
        if query_idx is not None:
            map_state = {names[i]: map_state[names[i]] for i in query_idx}
    marg = Marginals(beliefs if batched else beliefs[0], _columns(cg, query_idx))
    fb = out.get("factor_beliefs") if factor_beliefs and mode == "sum" else None
    res = InferenceResult(marg, log_z, map_state, np.ones(B, bool), np.zeros(B, np.int64), np.zeros(B),
                          "exact", True, mode, batched, fb, graph.variables)
    return _unbatch(res)


def _unbatch(res):
    if not res.batched:
        if res.factor_beliefs is not None:
            res.factor_beliefs = [fb[0] for fb in res.factor_beliefs]
        res.log_z = float(res.log_z[0])
        if res.map_state is not None:
            res.map_state = {n: s if type(s) is int else int(np.asarray(s).reshape(-1)[0])
                             for n, s in res.map_state.items()}
        res.converged = bool(res.converged[0])
        res.iterations = int(res.iterations[0])
        res.max_change = float(res.max_change[0])
    return res


# ----------------------------------------------------------------------------- entry point
def infer(graph: FactorGraph, evidence: Mapping | pd.DataFrame | None = None, *, method: str = "auto",
          mode: str = "sum", max_iter: int = 1000,
          tol: float = 1e-9, damping: float = 0.0, schedule: str = "auto",
          compute_log_z: bool = True, max_cells: int = DEFAULT_MAX_CELLS,
          query: str | Sequence[str] | None = None, factor_beliefs: bool = False) -> InferenceResult:
    """Marginals, log Z and MAP states of a factor graph under evidence.

    Parameters
    ----------
    graph : FactorGraph
        At least one variable.
    evidence : dict or pandas.DataFrame, optional
        A dict maps variable names to an int or a state label (hard
        evidence), ``fgkin.States([...])`` (a batch of B hard states, one per
        query), ``fgkin.Likelihood(v)`` or a float array: shape (K,) soft
        evidence for every query, (B, K) one row per query. A DataFrame is
        always one query per row (population-code columns hold values, which
        are encoded; other columns hold states or labels; NaN = unobserved).
        Plain lists or arrays of integers or labels are ambiguous and refused.
        For graphs whose variables are named "0", "1", ... (read from .fg or
        .uai files) the integers themselves are accepted as keys.
    method : {"auto", "bp", "exact"}
        ``auto`` (default) runs BP where it is exact (forests), exact
        inference where its elimination fits under ``max_cells``, and loopy
        BP otherwise, with an :class:`ApproximationWarning`. ``bp`` always
        runs belief propagation (exact on forests; loopy, approximate and
        warned about, on graphs with cycles); ``exact`` the elimination-tree engine.
    mode : {"sum", "max"}
        Sum-product marginals or max-product (MAP).
    max_iter, tol, damping : int >= 1, float >= 0, float in [0, 1)
        Loopy-BP iteration cap, tolerance on the largest message change, and
        damping (the weight of the old message). On trees the two-pass
        schedule is exact in one sweep and ignores ``damping``.
    schedule : {"auto", "tree", "sequential", "flooding"}
        ``auto`` uses the exact two-pass schedule on trees and forests and the
        sequential schedule on loopy graphs.
    compute_log_z : bool
        False: ``log_z`` is NaN. BP skips its log Z pass over the factors; exact inference with a
        ``query`` may skip the parts of the graph that the evidence separates from the queried
        variables (evidence there then goes unchecked for probability zero).
    max_cells : int >= 1
        Exact inference refuses (:class:`TableSizeError`) to build a clique
        table larger than this; ``auto`` then falls back to loopy BP.
    query : str or sequence of str, optional
        Only these variables' marginals are returned. On trees BP then skips
        the downward messages that lead elsewhere, which makes queries such as
        inverse kinematics (evidence on many variables, one answer wanted) faster.
    factor_beliefs : bool
        Also return each factor's normalised joint posterior
        (:attr:`InferenceResult.factor_beliefs`); used by EM's E-step.

    Returns
    -------
    InferenceResult
        ``method`` says which engine ran and ``exact`` whether the answer is exact.

    Raises
    ------
    ParameterError
        A keyword argument has an invalid value (the message names it).
    EvidenceError
        Malformed evidence, an unknown variable, or evidence of probability zero.
    ModelError
        The graph has no variables.
    TableSizeError
        ``method="exact"`` and a clique exceeds ``max_cells``.

    Examples
    --------
    >>> import fgkin
    >>> rain, wet = fgkin.Variable("rain", 2, ["no", "yes"]), fgkin.Variable("wet", 2, ["dry", "wet"])
    >>> g = fgkin.FactorGraph([rain, wet])
    >>> _ = g.add_factor(["rain"], [0.8, 0.2])
    >>> _ = g.add_factor(["rain", "wet"], [[0.9, 0.1], [0.2, 0.8]])
    >>> res = fgkin.infer(g, {"wet": "wet"})
    >>> res.marginals["rain"].round(4), res.method, res.exact
    (array([0.3333, 0.6667]), 'bp', True)
    """
    _check_options(method, mode, max_iter, tol, damping, schedule, max_cells)
    if not graph.variables:
        raise ModelError("infer: the graph has no variables")
    cg = graph.compile()
    items, B = _evidence_items(graph, evidence)
    batched = B is not None
    # one query: the observed variables' likelihoods only (a dense (n_states,) row costs more than a short BP)
    ev = _dense(cg, items, B) if batched else SparseEvidence.build(cg, items)
    query_idx = None
    if query is not None:
        query = [query] if isinstance(query, (str, numbers.Integral, np.integer)) else list(query)
        resolved = []
        for q in query:
            name = resolve_name(graph, q)
            if name is None:
                raise EvidenceError(f"query for unknown variable {q!r}")
            resolved.append(name)
        query_idx = [cg.var_index[q] for q in resolved]
    reason = None
    if method == "auto":
        method, reason = choose_method(graph, max_cells)
    if schedule == "tree" and not cg.is_forest:
        raise ParameterError("schedule='tree' needs a graph without cycles; use 'sequential' or 'flooding'")
    if method == "exact":
        return infer_exact(graph, ev, batched, mode=mode, max_cells=max_cells, query_idx=query_idx,
                           factor_beliefs=factor_beliefs, compute_log_z=compute_log_z)
    if reason is not None:
        warnings.warn(reason, ApproximationWarning, stacklevel=2)
    elif not cg.is_forest:
        warnings.warn("loopy BP on a graph with cycles: the answer is approximate (method='auto' or 'exact' "
                      "gives exact inference where it fits)", ApproximationWarning, stacklevel=2)
    return infer_bp(graph, ev, batched, mode=mode, max_iter=max_iter, tol=tol, damping=damping,
                    schedule=schedule, compute_log_z=compute_log_z, query_idx=query_idx,
                    factor_beliefs=factor_beliefs, warn_stacklevel=3)
