"""Expectation-maximisation for factor graphs with hidden or missing values,
and the libDAI ``.tab`` / ``.em`` file formats."""

from __future__ import annotations

import sys
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import DataError, FileFormatError, ModelError, NotFittedError
from .inference import ConvergenceWarning, infer
from .learning import table_from_counts
from .variables import PopulationCode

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
    """

    factors: list
    n_target: int = 1
    pseudo_count: float = 0.0


@dataclass
class _Step:
    groups: list = field(default_factory=list)


def evidence_from_data(graph, data) -> dict:
    """Batched evidence (name -> (N, K) likelihoods) from a DataFrame; NaN = missing.

    Discrete columns become one-hot rows, population-coded columns their
    activation patterns, and missing values rows of ones (no evidence).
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


def data_log_likelihood(graph, data, weights=None, *, method: str = "exact") -> float:
    """Log-likelihood of a DataFrame (NaN = missing) under a graph:
    sum over rows of log Z(row's evidence) - log Z."""
    return EM(graph, method=method, progress=False)._estep(
        graph, evidence_from_data(graph, data),
        np.ones(len(data)) if weights is None else np.asarray(weights, dtype=float))[0]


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
    tol : float
        Stop when the relative increase of the log-likelihood falls to ``tol``
        or below (checked from the third iteration on, as libDAI does).
    progress : bool
        Show a tqdm progress bar.

    Attributes
    ----------
    graph_ : FactorGraph
        The learned model.
    log_likelihoods_ : list of float
        Log-likelihood of the data under the parameters at the start of each iteration.
    n_iter_ : int
    converged_ : bool
    """

    def __init__(self, graph, groups: Sequence[SharedGroup] | None = None, *, method: str = "exact",
                 max_iter: int = 100, tol: float = 1e-9, progress: bool = True, inference_kw=None):
        self.graph = graph
        self.groups = groups
        self.method = method
        self.max_iter = max_iter
        self.tol = tol
        self.progress = progress
        self.inference_kw = inference_kw

    def _groups(self):
        if self.groups is not None:
            groups = list(self.groups)
        else:
            groups = [SharedGroup([(i, list(f.variables))], n_target=0) for i, f in enumerate(self.graph.factors)]
        for g in groups:
            for fi, order in g.factors:
                if not 0 <= fi < len(self.graph.factors):
                    raise ModelError(f"shared group refers to factor {fi}, the graph has {len(self.graph.factors)}")
                if sorted(order) != sorted(self.graph.factors[fi].variables):
                    raise ModelError(f"shared group lists variables {list(order)} for factor {fi}, "
                                     f"whose variables are {list(self.graph.factors[fi].variables)}")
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

    def fit(self, data, weights=None, *, out=None):
        """Run EM on a DataFrame whose columns are variables (NaN = missing).

        ``out``: a text stream that gets one line ``Iteration N likelihood: L`` per iteration.
        """
        import pandas as pd
        from tqdm.auto import tqdm

        if not isinstance(data, pd.DataFrame):
            raise DataError("EM.fit needs a pandas DataFrame (columns = variables, NaN = missing)")
        groups = self._groups()
        graph = self.graph.copy()
        ev = evidence_from_data(graph, data)
        w = np.ones(len(data)) if weights is None else np.asarray(weights, dtype=float)
        self.log_likelihoods_ = []
        self.converged_ = False
        bar = tqdm(range(self.max_iter), disable=not self.progress, desc="EM", leave=False)
        for it in bar:
            ll, counts = self._estep(graph, ev, w)
            self.log_likelihoods_.append(ll)
            if out is not None:
                out.write(f"Iteration {it + 1} likelihood: {ll:.6g}\n")
            bar.set_postfix(loglik=f"{ll:.6g}")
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

    def log_likelihood(self, data, weights=None) -> float:
        """Log-likelihood of data under the learned model."""
        if not hasattr(self, "graph_"):
            raise NotFittedError("EM: call fit before log_likelihood")
        return data_log_likelihood(self.graph_, data, weights, method=self.method)


# ----------------------------------------------------------------------------- libDAI files
def read_tab(path):
    """Read a libDAI ``.tab`` file: a header of variable labels, a blank line,
    one tab-separated sample per line, an empty field for a missing value."""
    import pandas as pd

    path = Path(path)
    try:
        lines = path.read_text().split("\n")
    except OSError as exc:
        raise FileFormatError(path, None, f"cannot read: {exc.strerror}") from None
    if not lines or not lines[0].strip():
        raise FileFormatError(path, 1, "expected a header of variable labels")
    header = lines[0].rstrip("\r").split("\t")
    for h in header:
        if not h.strip().isdigit():
            raise FileFormatError(path, 1, f"variable label {h!r} is not a non-negative integer")
    if len(lines) < 2 or lines[1].strip():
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
            if f.strip() == "":
                row.append(np.nan)
            elif f.strip().isdigit():
                row.append(float(f))
            else:
                raise FileFormatError(path, ln, f"value {f!r} of variable {h} is not a state index")
        rows.append(row)
    return pd.DataFrame(rows, columns=[h.strip() for h in header])


def read_em(path, graph):
    """Read a libDAI ``.em`` specification into a list of steps, each a list of SharedGroup.

    Only ``CondProbEstimation`` (conditional tables with a pseudo-count) is supported.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise FileFormatError(path, None, f"cannot read: {exc.strerror}") from None
    lines = [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), 1) if ln.strip() and not ln.startswith("#")]
    it = iter(lines)

    def nxt(what):
        try:
            return next(it)
        except StopIteration:
            raise FileFormatError(path, len(text.splitlines()), f"file ends early: expected {what}") from None

    def integer(what):
        ln, t = nxt(what)
        if not t.isdigit():
            raise FileFormatError(path, ln, f"expected {what} (an integer), got {t!r}")
        return ln, int(t)

    steps = []
    _, n_steps = integer("the number of maximisation steps")
    for _ in range(n_steps):
        groups = []
        _, n_groups = integer("the number of shared-parameter groups")
        for _ in range(n_groups):
            ln, spec = nxt("an estimation method")
            if not spec.startswith("CondProbEstimation"):
                raise FileFormatError(path, ln, f"unsupported estimation method {spec.split('[')[0]!r}")
            props = {}
            if "[" in spec:
                for kv in spec[spec.index("[") + 1:spec.rindex("]")].split(","):
                    k, _, v = kv.partition("=")
                    props[k.strip()] = v.strip()
            try:
                target_dim = int(props["target_dim"])
                pseudo = float(props.get("pseudo_count", 1))
            except (KeyError, ValueError):
                raise FileFormatError(path, ln, "CondProbEstimation needs target_dim=<int>") from None
            _, n_fac = integer("the number of factors in the group")
            members = []
            for _ in range(n_fac):
                ln, t = nxt("a factor index and its variable labels")
                parts = t.split()
                if not all(p.isdigit() for p in parts) or len(parts) < 2:
                    raise FileFormatError(path, ln, f"expected a factor index and variable labels, got {t!r}")
                fi = int(parts[0])
                if fi >= len(graph.factors):
                    raise FileFormatError(path, ln, f"factor {fi} does not exist (the graph has {len(graph.factors)})")
                members.append((fi, parts[1:]))
            fi0, order0 = members[0]
            prod, n_target = 1, 0
            for v in order0:
                if prod >= target_dim:
                    break
                prod *= graph.variables[v].cardinality
                n_target += 1
            if prod != target_dim:
                raise FileFormatError(path, ln, f"target_dim={target_dim} is not a product of leading cardinalities")
            groups.append(SharedGroup(members, n_target=n_target, pseudo_count=pseudo))
        steps.append(groups)
    return steps


def run_em_files(model, data, spec, output=None, *, max_iter=100, tol=1e-9, method="exact", out=sys.stdout):
    """What ``fgkin learn`` does: EM from libDAI files, one line per iteration."""
    from .io import read_fg, write_fg

    graph = read_fg(model)
    df = read_tab(data)
    steps = read_em(spec, graph)
    groups = [g for step in steps for g in step]
    em = EM(graph, groups, method=method, max_iter=max_iter, tol=tol, progress=False).fit(df, out=out)
    if output:
        write_fg(em.graph_, output)
    return em
