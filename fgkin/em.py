"""Expectation-maximisation for factor graphs with hidden or missing values,
and the libDAI ``.tab`` / ``.em`` file formats."""

from __future__ import annotations

import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TextIO

import numpy as np

from ._typing import ArrayLike, PathLike
from .errors import DataError, FileFormatError, ModelError, NotFittedError
from .inference import ConvergenceWarning, infer
from .learning import table_from_counts
from .variables import PopulationCode

if TYPE_CHECKING:
    import pandas as pd

    from .graph import FactorGraph

__all__ = ["SharedGroup", "EM", "read_tab", "read_em", "evidence_from_data", "run_em_files",
           "data_log_likelihood"]


@dataclass
class SharedGroup:
    """Factors that share one conditional table.

    Parameters
    ----------
    factors : list of (factor index, variable names)
        Each factor and the order of its variables in the shared table; the
        tables of all members are aligned by position in these lists.
    n_target : int
        How many leading variables of the order are the target (child) of the
        conditional table; 0 makes the group a joint potential.
    pseudo_count : float
        Dirichlet pseudo-count added to every cell of the expected counts.

    Examples
    --------
    Two factors over (parent, child) pairs that share one conditional table
    P(child | parent); the child is listed first, so ``n_target=1``:

    >>> from fgkin import SharedGroup
    >>> group = SharedGroup([(1, ["b", "a"]), (2, ["c", "b"])], n_target=1, pseudo_count=1.0)
    >>> len(group.factors), group.n_target
    (2, 1)
    """

    factors: list
    n_target: int = 1
    pseudo_count: float = 0.0

    def __post_init__(self):
        _check_pseudo_count(self.pseudo_count)
        if not isinstance(self.factors, (list, tuple)) or not self.factors:
            raise ModelError(f"a shared group needs a non-empty list of (factor index, variable names), "
                             f"got {self.factors!r:.60}")
        for m in self.factors:
            if (not isinstance(m, (list, tuple)) or len(m) != 2 or not isinstance(m[1], (list, tuple))
                    or not all(isinstance(v, str) for v in m[1])):
                raise ModelError(f"a shared group member must be (factor index, [variable names]), got {m!r:.60}")
        if isinstance(self.n_target, bool) or not isinstance(self.n_target, (int, np.integer)) or self.n_target < 0:
            raise ModelError(f"n_target must be a non-negative integer, got {self.n_target!r}")


def _check_pseudo_count(pc):
    try:
        ok = (isinstance(pc, (int, float, np.integer, np.floating)) and not isinstance(pc, bool)
              and np.isfinite(float(pc)) and float(pc) >= 0)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ModelError(f"pseudo_count must be a finite non-negative number, got {pc!r}")
    return float(pc)


def _check_weights(weights, n):
    """Sample weights as (n,) float, or a DataError naming what is wrong."""
    if weights is None:
        return np.ones(n)
    try:
        w = np.asarray(weights, dtype=float)
    except (TypeError, ValueError):
        raise DataError("weights must be numbers") from None
    if w.shape != (n,):
        raise DataError(f"weights have shape {w.shape}, expected ({n},): one weight per row of the data")
    bad = ~np.isfinite(w) | (w < 0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataError(f"weight at row {i} is {w[i]}: weights must be finite and non-negative")
    return w


@dataclass
class _Step:
    groups: list = field(default_factory=list)


def evidence_from_data(graph, data) -> dict:
    """Batched evidence from a DataFrame (NaN = missing).

    Discrete columns become one-hot rows, population-coded columns their
    activation patterns, and missing values rows of ones (no evidence).

    Parameters
    ----------
    graph : FactorGraph
        The model whose variables the columns name.
    data : pandas.DataFrame
        One row per query.

    Returns
    -------
    dict of str to ndarray of shape (N, K)
        Likelihood rows per observed variable.

    Raises
    ------
    DataError
        A column that is not a variable, or a value that is not a state.
    """
    ev = {}
    for col in data.columns:
        if col not in graph.variables:
            raise DataError(f"data column {col!r} is not a variable of the graph")
        var = graph.variables[col]
        x = data[col].to_numpy(dtype=float)
        miss = np.isnan(x)
        rows = np.ones((x.size, var.cardinality))
        if isinstance(var, PopulationCode):
            if (~miss).any():
                rows[~miss] = var.encode(x[~miss])
        else:
            bad = ~miss & ((x < 0) | (x >= var.cardinality) | (x != np.round(x)) | ~np.isfinite(x))
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise DataError(f"column {col!r}: value {x[i]} at row {i} is not a state 0..{var.cardinality - 1}")
            obs = np.flatnonzero(~miss)
            rows[obs] = 0.0
            rows[obs, x[obs].astype(np.int64)] = 1.0
        ev[col] = rows
    return ev


def data_log_likelihood(graph: FactorGraph, data: pd.DataFrame, weights: ArrayLike | None = None, *,
                        method: str = "exact") -> float:
    """Log-likelihood of a DataFrame (NaN = missing) under a graph.

    Parameters
    ----------
    graph : FactorGraph
        The model.
    data : pandas.DataFrame
        One row per sample, one column per observed variable.
    weights : array_like of shape (N,), optional
        Sample weights (default 1 each).
    method : {"exact", "bp"}
        Inference used.

    Returns
    -------
    float
        Sum over rows of weight * (log Z(row's evidence) - log Z); 0 for no
        rows.

    Raises
    ------
    DataError
        ``data`` is not a DataFrame, a column is not a variable, a value is
        not a state, or the weights are not one finite non-negative number per row.

    Examples
    --------
    >>> import numpy as np, pandas as pd, fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("a", 2); _ = g.add_variable("b", 2)
    >>> _ = g.add_factor(["a", "b"], [[0.4, 0.1], [0.2, 0.3]])
    >>> data = pd.DataFrame({"a": [0, 1], "b": [0, np.nan]})
    >>> ll = fgkin.data_log_likelihood(g, data)
    >>> round(ll, 6), round(float(np.log(0.4) + np.log(0.5)), 6)
    (-1.609438, -1.609438)
    """
    _check_frame(data, "data_log_likelihood")
    w = _check_weights(weights, len(data))
    ev = evidence_from_data(graph, data)
    if len(data) == 0:
        return 0.0
    return EM(graph, method=method, progress=False)._estep(graph, ev, w)[0]


def _check_frame(data, who):
    import pandas as pd

    if not isinstance(data, pd.DataFrame):
        raise DataError(f"{who} needs a pandas DataFrame (columns = variables, NaN = missing), "
                        f"got {type(data).__name__}")


class EM:
    """EM parameter learning with inference as the E-step.

    Parameters
    ----------
    graph : FactorGraph
        The model; its current tables are the starting point.
    groups : list of SharedGroup, optional
        Which factors are re-estimated and which share parameters. By
        default each factor is its own group, a joint potential.
    method : {"exact", "bp"}
        Inference used for the E-step.
    max_iter : int
        At most this many iterations (>= 1).
    tol : float
        Stop when the relative increase of the log-likelihood falls to ``tol``
        or below (checked from the third iteration on, as libDAI does; libDAI's
        own defaults, used by ``fgkin learn``, are ``max_iter=30, tol=0.01``).
    progress : bool
        Show a tqdm progress bar (off by default: library calls draw no bar unless asked).
    inference_kw : dict, optional
        Extra keywords of :func:`fgkin.infer` for the E-step (e.g.
        ``max_cells``, or ``max_iter`` / ``damping`` with ``method="bp"``).

    Raises
    ------
    ModelError
        From :meth:`fit`: an unknown method, ``max_iter`` < 1, a negative or
        non-finite ``tol``, or groups that do not match the graph's factors.

    Warns
    -----
    ConvergenceWarning
        When ``max_iter`` is reached before ``tol``, and when the objective EM
        maximises (the log-likelihood, plus the Dirichlet log prior of groups
        with a pseudo-count) falls between two iterations by more than
        rounding: with an exact E-step and a model whose conditional tables
        form a Bayesian network it cannot, so a fall means an approximate
        (BP) E-step or groups that do not define a normalised model.

    Attributes
    ----------
    graph_ : FactorGraph
        The learned model.
    log_likelihoods_ : list of float
        Log-likelihood of the data under the parameters at the start of each iteration.
    n_iter_ : int
    converged_ : bool

    Examples
    --------
    Learn P(a) and P(b | a) when ``b`` is missing in half of the rows:

    >>> import numpy as np, pandas as pd, fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("a", 2); _ = g.add_variable("b", 2)
    >>> _ = g.add_factor(["a"], [0.5, 0.5]); _ = g.add_factor(["b", "a"], [[0.6, 0.5], [0.4, 0.5]])
    >>> data = pd.DataFrame({"a": [0, 0, 1, 1, 0, 1], "b": [0, 1, 1, 1, np.nan, np.nan]})
    >>> groups = [fgkin.SharedGroup([(0, ["a"])]), fgkin.SharedGroup([(1, ["b", "a"])])]
    >>> em = fgkin.EM(g, groups, max_iter=50, tol=1e-12).fit(data)
    >>> em.converged_, em.graph_.factors[0].values.round(3).tolist()
    (True, [0.5, 0.5])
    >>> em.graph_.factors[1].values.round(3).tolist()
    [[0.5, 0.0], [0.5, 1.0]]
    >>> bool(np.all(np.diff(em.log_likelihoods_) >= -1e-12))
    True
    """

    def __init__(self, graph: FactorGraph, groups: Sequence[SharedGroup] | None = None, *, method: str = "exact",
                 max_iter: int = 100, tol: float = 1e-9, progress: bool = False, inference_kw: dict | None = None):
        self.graph = graph
        self.groups = groups
        self.method = method
        self.max_iter = max_iter
        self.tol = tol
        self.progress = progress
        self.inference_kw = inference_kw

    def _check_settings(self):
        if not isinstance(self.method, str) or self.method not in ("exact", "bp"):
            raise ModelError(f"EM method must be 'exact' or 'bp', got {self.method!r}")
        mi = self.max_iter
        if isinstance(mi, bool) or not isinstance(mi, (int, np.integer)) or mi < 1:
            raise ModelError(f"EM max_iter must be an integer >= 1, got {mi!r}")
        try:
            ok = np.isfinite(float(self.tol)) and float(self.tol) >= 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ModelError(f"EM tol must be a finite non-negative number, got {self.tol!r}")

    def _groups(self):
        if self.groups is not None:
            groups = list(self.groups)
        else:
            groups = [SharedGroup([(i, list(f.variables))], n_target=0) for i, f in enumerate(self.graph.factors)]
        for g in groups:
            if not isinstance(g, SharedGroup):
                raise ModelError(f"groups must be SharedGroup objects, got {type(g).__name__}")
            _check_pseudo_count(g.pseudo_count)
            for fi, order in g.factors:
                is_int = isinstance(fi, (int, np.integer)) and not isinstance(fi, bool)
                if not is_int or not 0 <= fi < len(self.graph.factors):
                    raise ModelError(f"shared group refers to factor {fi}, the graph has {len(self.graph.factors)}")
                if sorted(order) != sorted(self.graph.factors[fi].variables):
                    raise ModelError(f"shared group lists variables {list(order)} for factor {fi}, "
                                     f"whose variables are {list(self.graph.factors[fi].variables)}")
                if g.n_target > len(order):
                    raise ModelError(f"shared group: n_target={g.n_target} but factor {fi} has {len(order)} variables")
        return groups

    def _estep(self, graph, ev, weights):
        kw = dict(self.inference_kw or {})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            prior = infer(graph, method=self.method, **kw).log_z
            res = infer(graph, ev, method=self.method, factor_beliefs=True, **kw)
        ll = float(np.sum(weights * (res.log_z - prior)))
        counts = [np.tensordot(weights, fb, axes=(0, 0)) for fb in res.factor_beliefs]
        return ll, counts

    def _mstep(self, graph, groups, counts):
        for g in groups:
            fi0, order0 = g.factors[0]
            total = None
            for fi, order in g.factors:
                f = graph.factors[fi]
                c = np.transpose(counts[fi], [f.variables.index(v) for v in order])
                if total is not None and c.shape != total.shape:
                    raise ModelError(f"factors {fi0} and {fi} share parameters but have tables of shapes "
                                     f"{total.shape} and {c.shape}")
                total = c if total is None else total + c
            axes = list(range(g.n_target)) if g.n_target else None
            table = table_from_counts(total, child_axes=axes, pseudo_count=g.pseudo_count)
            for fi, order in g.factors:
                f = graph.factors[fi]
                graph.set_factor_values(fi, np.transpose(table, [list(order).index(v) for v in f.variables]))

    @staticmethod
    def _log_prior(graph, groups):
        """Dirichlet log prior (up to a constant) of the groups' current tables."""
        lp = 0.0
        for g in groups:
            if g.pseudo_count:
                fi, order = g.factors[0]
                f = graph.factors[fi]
                with np.errstate(divide="ignore"):
                    lp += g.pseudo_count * float(np.sum(np.log(f.values)))
        return lp

    def fit(self, data: pd.DataFrame, weights: ArrayLike | None = None, *, out: TextIO | None = None) -> EM:
        """Run EM on a DataFrame whose columns are variables (NaN = missing).

        Parameters
        ----------
        data : pandas.DataFrame
            One row per sample, one column per observed variable (states, or
            values in the code's units for population codes); NaN where a
            value is missing.
        weights : array_like of shape (N,), optional
            Non-negative sample weights (default 1 each).
        out : text stream, optional
            Gets one line ``Iteration N likelihood: L`` per iteration.

        Returns
        -------
        EM
            This object, fitted (``graph_``, ``log_likelihoods_``,
            ``n_iter_``, ``converged_``).

        Raises
        ------
        DataError
            No rows, a column that is not a variable, a value that is not a
            state, or bad weights.
        ModelError
            Bad settings or groups (see the class).
        """
        from tqdm.auto import tqdm

        _check_frame(data, "EM.fit")
        self._check_settings()
        groups = self._groups()
        if len(data) == 0:
            raise DataError("EM.fit: the data have no rows (nothing to learn from)")
        w = _check_weights(weights, len(data))
        graph = self.graph.copy()
        ev = evidence_from_data(graph, data)
        self.log_likelihoods_ = []
        objective = []
        self.converged_ = False
        bar = tqdm(total=self.max_iter, disable=not self.progress, desc="EM", leave=False)
        for it in range(self.max_iter):
            bar.update(1)
            ll, counts = self._estep(graph, ev, w)
            self.log_likelihoods_.append(ll)
            if out is not None:
                out.write(f"Iteration {it + 1} likelihood: {ll:.6g}\n")
            bar.set_postfix(loglik=f"{ll:.6g}")
            if it >= 1:  # from the second iteration on the tables are M-step outputs
                objective.append(ll + self._log_prior(graph, groups))
                if len(objective) >= 2 and objective[-1] < objective[-2] - 1e-9 * max(1.0, abs(objective[-2])):
                    what = "log-likelihood" + (" plus log prior" if any(g.pseudo_count for g in groups) else "")
                    warnings.warn(f"EM: the {what} fell from {objective[-2]:.10g} to {objective[-1]:.10g} at "
                                  f"iteration {it + 1} (E-step method={self.method!r}; an exact E-step on groups "
                                  f"that define a normalised model never lowers it)", ConvergenceWarning,
                                  stacklevel=2)
            self._mstep(graph, groups, counts)
            L = self.log_likelihoods_
            if len(L) >= 3 and L[-2] != 0:
                if (L[-1] - L[-2]) / abs(L[-2]) <= self.tol:
                    self.converged_ = True
                    break
        bar.close()
        self.n_iter_ = len(self.log_likelihoods_)
        self.graph_ = graph
        if not self.converged_ and self.max_iter > 3:
            warnings.warn(f"EM stopped at max_iter={self.max_iter} before reaching tol={self.tol}",
                          ConvergenceWarning, stacklevel=2)
        return self

    def log_likelihood(self, data: pd.DataFrame, weights: ArrayLike | None = None) -> float:
        """Log-likelihood of data under the learned model.

        Parameters
        ----------
        data : pandas.DataFrame
            As for :meth:`fit` (NaN = missing).
        weights : array_like of shape (N,), optional
            Sample weights (default 1 each).

        Returns
        -------
        float
            Sum over rows of weight * log P(row's observed values).

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        DataError
            As for :meth:`fit`.
        """
        if not hasattr(self, "graph_"):
            raise NotFittedError("EM: call fit before log_likelihood")
        return data_log_likelihood(self.graph_, data, weights, method=self.method)


# ----------------------------------------------------------------------------- libDAI files
def read_tab(path: PathLike) -> pd.DataFrame:
    """Read a libDAI ``.tab`` file.

    Layout: a header of tab-separated variable labels (non-negative integers),
    a blank line, then one tab-separated sample per line, an empty field for a
    missing value. A file with a header and no samples gives a DataFrame with
    no rows.

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    pandas.DataFrame
        One column per label (named by the label as a string), float states,
        NaN where missing.

    Raises
    ------
    FileFormatError
        Naming file and line: text that is not UTF-8, a label or state not
        written in ASCII digits, a label given twice, a row with the wrong
        number of fields.

    Examples
    --------
    >>> import os, tempfile, fgkin
    >>> path = os.path.join(tempfile.mkdtemp(), "data.tab")
    >>> _ = open(path, "w").write("0\\t1\\n\\n0\\t1\\n1\\t\\n")
    >>> fgkin.read_tab(path)
         0    1
    0  0.0  1.0
    1  1.0  NaN
    """
    import pandas as pd

    from .io import parse_int, read_text

    path, text = read_text(path)
    lines = text.split("\n")
    if not lines or not lines[0].strip():
        raise FileFormatError(path, 1, "expected a header of variable labels")
    header = [h.strip() for h in lines[0].rstrip("\r").split("\t")]
    seen = set()
    for h in header:
        if parse_int(h) is None or not h.isdigit():
            raise FileFormatError(path, 1, f"variable label {h[:40]!r} is not a non-negative integer in ASCII digits")
        if h in seen:
            raise FileFormatError(path, 1, f"variable label {h} appears twice in the header")
        seen.add(h)
    if len(lines) >= 2 and lines[1].strip():
        raise FileFormatError(path, 2, "expected a blank line after the header")
    rows = []
    for ln, line in enumerate(lines[2:], 3):
        line = line.rstrip("\r")
        if not line.strip():
            continue
        fields = line.split("\t")
        if len(fields) != len(header):
            raise FileFormatError(path, ln, f"{len(fields)} fields for {len(header)} variables")
        row = []
        for h, f in zip(header, fields):
            f = f.strip()
            if f == "":
                row.append(np.nan)
            elif f.isdigit() and parse_int(f) is not None:
                row.append(float(f))
            else:
                raise FileFormatError(path, ln, f"value {f[:40]!r} of variable {h} is not a state index "
                                                f"(a non-negative integer in ASCII digits)")
        rows.append(row)
    return pd.DataFrame(np.array(rows, dtype=float).reshape(len(rows), len(header)), columns=header)


def _em_properties(path, ln, spec):
    """The ``[key=value,...]`` properties of a CondProbEstimation line."""
    from .io import parse_float, parse_int

    name, bracket, rest = spec.partition("[")
    if name.strip() != "CondProbEstimation":
        raise FileFormatError(path, ln, f"unsupported estimation method {name.strip()[:40]!r} "
                                        f"(only CondProbEstimation is supported)")
    if not bracket:
        raise FileFormatError(path, ln, "expected CondProbEstimation [target_dim=<int>,total_dim=<int>,"
                                        "pseudo_count=<number>]")
    if not rest.rstrip().endswith("]") or "]" in rest.rstrip()[:-1] or "[" in rest:
        raise FileFormatError(path, ln, "expected the properties to end with a single ']'")
    props = {}
    body = rest.rstrip()[:-1]
    for kv in body.split(",") if body.strip() else []:
        k, eq, v = kv.partition("=")
        k, v = k.strip(), v.strip()
        if not eq or not k:
            raise FileFormatError(path, ln, f"expected key=value in the properties, got {kv.strip()[:40]!r}")
        if k not in ("target_dim", "total_dim", "pseudo_count"):
            raise FileFormatError(path, ln, f"unknown property {k[:40]!r} (expected target_dim, total_dim, "
                                            f"pseudo_count)")
        if k in props:
            raise FileFormatError(path, ln, f"property {k} given twice")
        props[k] = v
    out = {}
    for k in ("target_dim", "total_dim"):
        if k in props:
            out[k] = parse_int(props[k])
            if out[k] is None or out[k] < 1:
                raise FileFormatError(path, ln, f"{k} must be a positive integer, got {props[k][:40]!r}")
    if "target_dim" not in out:
        raise FileFormatError(path, ln, "CondProbEstimation needs target_dim=<int>")
    pseudo = parse_float(props.get("pseudo_count", "1"))
    if pseudo is None or not np.isfinite(pseudo) or pseudo < 0:
        raise FileFormatError(path, ln, f"pseudo_count must be a finite non-negative number, "
                                        f"got {props['pseudo_count'][:40]!r}")
    out["pseudo_count"] = pseudo
    return out


def read_em(path: PathLike, graph: FactorGraph) -> list[list[SharedGroup]]:
    """Read a libDAI ``.em`` specification.

    Only ``CondProbEstimation`` (conditional tables with a Dirichlet
    pseudo-count, default 1) is supported.

    Parameters
    ----------
    path : str or Path
    graph : FactorGraph
        The model the specification refers to (factor indices, variable labels).

    Returns
    -------
    list of list of SharedGroup
        One list per maximisation step.

    Raises
    ------
    FileFormatError
        Naming file and line: a count not in ASCII digits, an unknown method,
        properties without their closing ``]``, a group with no factor, a
        factor or variable label not in the graph, variables that are not the
        factor's, tables of different shapes in one group, ``target_dim`` not
        a product of leading cardinalities, ``total_dim`` not the table's size.

    Examples
    --------
    >>> import os, tempfile, fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("0", 2); _ = g.add_variable("1", 2)
    >>> _ = g.add_factor(["0", "1"], [[0.25, 0.25], [0.25, 0.25]])
    >>> path = os.path.join(tempfile.mkdtemp(), "pair.em")
    >>> spec = "1\\n\\n1\\nCondProbEstimation [target_dim=2,total_dim=4,pseudo_count=1]\\n1\\n0 1 0\\n"
    >>> _ = open(path, "w").write(spec)
    >>> [group] = fgkin.read_em(path, g)[0]
    >>> group.factors, group.n_target, group.pseudo_count
    ([(0, ['1', '0'])], 1, 1.0)
    """
    from .io import parse_int, read_text

    path, text = read_text(path)
    lines = [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), 1) if ln.strip() and not ln.startswith("#")]
    it = iter(lines)
    last = max(1, len(text.splitlines()))

    def nxt(what):
        try:
            return next(it)
        except StopIteration:
            raise FileFormatError(path, last, f"file ends early: expected {what}") from None

    def integer(what, lo=0):
        ln, t = nxt(what)
        v = parse_int(t)
        if v is None or v < lo:
            raise FileFormatError(path, ln, f"expected {what} (an integer >= {lo} in ASCII digits), got {t[:40]!r}")
        return ln, v

    steps = []
    _, n_steps = integer("the number of maximisation steps")
    for _ in range(n_steps):
        groups = []
        _, n_groups = integer("the number of shared-parameter groups")
        for _ in range(n_groups):
            ln_spec, spec = nxt("an estimation method")
            props = _em_properties(path, ln_spec, spec)
            _, n_fac = integer("the number of factors in the group", lo=1)
            members = []
            shape0 = None
            for _ in range(n_fac):
                ln, t = nxt("a factor index and its variable labels")
                parts = t.split()
                nums = [parse_int(p) for p in parts]
                if len(parts) < 2 or any(x is None or x < 0 for x in nums):
                    raise FileFormatError(path, ln, f"expected a factor index and variable labels, got {t[:60]!r}")
                fi = nums[0]
                if fi >= len(graph.factors):
                    raise FileFormatError(path, ln, f"factor {fi} does not exist (the graph has {len(graph.factors)})")
                order = [str(x) for x in nums[1:]]
                for v in order:
                    if v not in graph.variables:
                        raise FileFormatError(path, ln, f"variable {v} is not in the graph")
                fvars = list(graph.factors[fi].variables)
                if sorted(order) != sorted(fvars) or len(set(order)) != len(order):
                    raise FileFormatError(path, ln, f"variables {order} are not those of factor {fi} ({fvars})")
                shape = [graph.variables[v].cardinality for v in order]
                if shape0 is not None and shape != shape0:
                    raise FileFormatError(path, ln, f"factor {fi}'s table in this order has shape {shape}, "
                                                    f"the group's first factor {shape0}")
                shape0 = shape
                members.append((fi, order))
            prod, n_target = 1, 0
            for d in shape0:
                if prod >= props["target_dim"]:
                    break
                prod *= d
                n_target += 1
            if prod != props["target_dim"]:
                raise FileFormatError(path, ln_spec, f"target_dim={props['target_dim']} is not a product of the "
                                                     f"leading cardinalities {shape0}")
            total = int(np.prod(shape0))
            if "total_dim" in props and props["total_dim"] != total:
                raise FileFormatError(path, ln_spec, f"total_dim={props['total_dim']}, but the group's tables "
                                                     f"have {total} cells (cardinalities {shape0})")
            groups.append(SharedGroup(members, n_target=n_target, pseudo_count=props["pseudo_count"]))
        steps.append(groups)
    return steps


LIBDAI_MAX_ITER = 30
"""libDAI's EMAlg default iteration cap (``max_iters``)."""
LIBDAI_TOL = 0.01
"""libDAI's EMAlg default tolerance on the relative likelihood change (``log_z_tol``)."""


def run_em_files(model, data, spec, output=None, *, max_iter=LIBDAI_MAX_ITER, tol=LIBDAI_TOL, method="exact",
                 out=sys.stdout, max_cells=None):
    """What ``fgkin learn`` does: EM from libDAI files, one line per iteration.

    Stops by libDAI's rule with libDAI's defaults: after at least 3
    iterations, when the relative likelihood change is at most ``tol``
    (0.01), or after ``max_iter`` (30) iterations. ``output`` (a ``.fg``) is
    written atomically.

    Parameters
    ----------
    model : str or path-like
        The starting model, a libDAI ``.fg`` file.
    data : str or path-like
        The samples, a libDAI ``.tab`` file.
    spec : str or path-like
        The shared parameters, a libDAI ``.em`` file.
    output : str or path-like, optional
        Where to write the learned model (``.fg``).
    max_iter : int
        At most this many iterations.
    tol : float
        Relative likelihood change at which to stop.
    method : {"exact", "bp"}
        E-step inference.
    out : text stream
        Gets one line ``Iteration N likelihood: L`` per iteration.
    max_cells : int, optional
        Bound on what the ``.fg`` file may declare
        (:data:`fgkin.io.DEFAULT_MAX_CELLS` by default).

    Returns
    -------
    EM
        The fitted EM object (``graph_`` is the learned model).

    Raises
    ------
    FileFormatError
        A malformed input file (naming file and line), or an output that
        cannot be written.
    DataError, ModelError
        Samples or a specification that do not fit the model.
    """
    from .io import read_fg, write_fg

    graph = read_fg(model) if max_cells is None else read_fg(model, max_cells=max_cells)
    df = read_tab(data)
    steps = read_em(spec, graph)
    groups = [g for step in steps for g in step]
    em = EM(graph, groups, method=method, max_iter=max_iter, tol=tol, progress=False).fit(df, out=out)
    if output:
        write_fg(em.graph_, output)
    return em
