"""Bayesian networks: a factor graph of conditional probability tables (CPDs) with its directed structure.

A :class:`BayesianNetwork` is a :class:`~fgkin.FactorGraph` whose factors are
CPDs, one per variable, each added with :meth:`BayesianNetwork.add_cpd`. The
graph runs on every fgkin engine like any factor graph; exact inference also
uses the directed structure to skip barren variables and parts of the network
that the evidence separates from the query.

CPD layout
----------
A CPD of ``child`` given ``parents = (p1, ..., pn)`` is given either in the
usual child-by-parent-configuration layout, a 2-D table of shape
``(K_child, K_p1 * ... * K_pn)`` whose columns are parent configurations in
C order (the last parent varies fastest; pgmpy's ``TabularCPD`` layout), or as
an array of shape ``(K_child, K_p1, ..., K_pn)`` with the parents' axes in the
declared order. Each column (one parent configuration) must sum to 1 within
``tol`` (absolute, default :data:`CPD_TOL` = 1e-6); a column off by more
than 1e-12 but within the tolerance is divided by its sum, so every stored
column sums to 1 to rounding, and columns already normalised to 1e-12 are
kept bit for bit (so files round-trip exactly). The BN repository's files are
off by up to about 1e-7.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from ._typing import ArrayLike
from .errors import ModelError
from .factors import Factor
from .graph import FactorGraph
from .variables import Variable

__all__ = ["BayesianNetwork", "cpd_table", "CPD_TOL"]

CPD_TOL = 1e-6


def cpd_table(child: str, parents: Sequence[str], table: ArrayLike, cards: dict, tol: float = CPD_TOL) -> np.ndarray:
    """Check and normalise a CPD; return it as an array of shape ``(K_child, K_p1, ..., K_pn)``.

    Parameters
    ----------
    child : str
    parents : sequence of str
    table : array_like
        ``(K_child, prod K_parents)`` (columns are parent configurations, last
        parent fastest) or ``(K_child, K_p1, ..., K_pn)``; a 1-D table of
        length ``K_child`` when there are no parents.
    cards : dict of str -> int
        Cardinality of ``child`` and of every parent.
    tol : float
        Largest accepted absolute deviation of a column's sum from 1.

    Returns
    -------
    ndarray of float64, shape ``(K_child, K_p1, ..., K_pn)``; every column sums to 1 to rounding.

    Raises
    ------
    ModelError
        Wrong shape (naming the axis and the variable expected there), negative,
        NaN or infinite entries, or a column whose sum is off by more than ``tol``
        (naming the parent configuration and its sum).

    Examples
    --------
    >>> from fgkin import cpd_table
    >>> cpd_table("wet", ["rain"], [[0.9, 0.2], [0.1, 0.8]], {"wet": 2, "rain": 2})   # columns sum to 1
    array([[0.9, 0.2],
           [0.1, 0.8]])
    """
    parents = tuple(parents)
    for v in (child,) + parents:
        if v not in cards:
            raise ModelError(f"CPD of {child!r}: unknown variable {v!r}")
    if child in parents or len(set(parents)) != len(parents):
        raise ModelError(f"CPD of {child!r}: parents {parents} repeat a variable or contain the child")
    t = np.array(table, dtype=np.float64)
    kc = cards[child]
    pk = tuple(cards[p] for p in parents)
    full = (kc,) + pk
    n_conf = int(np.prod(pk, dtype=np.int64))
    if t.shape == full:
        pass
    elif t.ndim == 2 and t.shape == (kc, n_conf) and len(parents) != 1:
        t = t.reshape(full)
    elif t.ndim == 1 and not parents and t.shape == (kc,):
        pass
    else:
        expect = f"({kc}, {n_conf}) (child by parent configuration) or {full}"
        if t.ndim == len(full):
            for ax, (got, want, name) in enumerate(zip(t.shape, full, (child,) + parents)):
                if got != want:
                    raise ModelError(
                        f"CPD of {child!r}: axis {ax} has length {got}, but it belongs to {name!r} of cardinality "
                        f"{want} (expected shape {expect}; parents in the declared order {list(parents)})")
        raise ModelError(f"CPD of {child!r}: table of shape {t.shape}, expected {expect}")
    if not np.all(np.isfinite(t)) or np.any(t < 0):
        raise ModelError(f"CPD of {child!r}: entries must be finite and non-negative")
    cols = t.reshape(kc, -1)
    sums = cols.sum(axis=0)
    bad = np.abs(sums - 1.0) > tol
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        conf = np.unravel_index(j, pk) if pk else ()
        where = ", ".join(f"{p}={int(s)}" for p, s in zip(parents, conf)) or "no parents"
        raise ModelError(f"CPD of {child!r}: the column for ({where}) sums to {float(sums[j])!r}, not 1 "
                         f"(tolerance {tol:g}); {int(bad.sum())} of {len(sums)} columns are off")
    off = np.abs(sums - 1.0) > 1e-12   # columns already normalised to rounding are kept bit for bit
    if off.any():
        cols = cols.copy()
        cols[:, off] /= sums[off]
    return cols.reshape(full)


class BayesianNetwork(FactorGraph):
    """A directed acyclic graph of discrete variables with one CPD each.

    Build it with :meth:`add_variable` and :meth:`add_cpd` (one per variable),
    or read one with :func:`fgkin.read_bif`. Use it wherever a
    :class:`~fgkin.FactorGraph` is accepted.

    Parameters
    ----------
    variables : iterable of Variable, optional
        Discrete variables to add (their CPDs follow with :meth:`add_cpd`).
    tol : float
        How far a CPD column's sum may be from 1 before the table is refused
        (:func:`cpd_table`); within it, columns are renormalised.

    Raises
    ------
    ModelError
        A duplicate variable name.

    Examples
    --------
    >>> bn = BayesianNetwork()
    >>> _ = bn.add_variable("rain", 2, ["no", "yes"]), bn.add_variable("wet", 2, ["dry", "wet"])
    >>> _ = bn.add_cpd("rain", [], [0.8, 0.2])
    >>> _ = bn.add_cpd("wet", ["rain"], [[0.9, 0.2], [0.1, 0.8]])   # columns: rain = no, yes
    >>> bn.topological_order(), bn.check().is_complete
    (['rain', 'wet'], True)
    """

    def __init__(self, variables: Iterable[Variable] = (), tol: float = CPD_TOL):
        super().__init__(variables)
        self.tol = float(tol)
        self.parents: dict[str, tuple] = {}
        self._cpd_index: dict[str, int] = {}

    def add_cpd(self, child: str, parents: Sequence[str], table: ArrayLike, name: str | None = None) -> Factor:
        """Add the CPD P(child | parents) (see the module docstring for the layout).

        Parameters
        ----------
        child : str
            The variable the CPD is for (it must have no CPD yet).
        parents : sequence of str
            Its parents (variables of the network; no cycle may result).
        table : array_like of shape (K_child, K_p1, ..., K_pn)
            Column ``[:, j1, ..., jn]`` is P(child | parents = j1, ..., jn).
        name : str, optional
            Name of the factor (default ``P(child)``).

        Returns
        -------
        Factor
            Over ``(child, *parents)``, the table of shape ``(K_child, K_p1, ..., K_pn)``.

        Raises
        ------
        ModelError
            A second CPD for ``child``, a cycle, or a table rejected by :func:`cpd_table`.
        """
        parents = tuple(parents)
        if child in self._cpd_index:
            raise ModelError(f"variable {child!r} already has a CPD")
        cards = {n: v.cardinality for n, v in self.variables.items()}
        t = cpd_table(child, parents, table, cards, self.tol)
        for p in parents:  # a cycle: the child is already an ancestor of a parent
            if p == child or child in self.ancestors([p]):
                raise ModelError(f"CPD of {child!r}: parent {p!r} is a descendant of {child!r} (a cycle)")
        f = FactorGraph.add_factor(self, Factor((child,) + parents, t, name=name or f"P({child})"))
        self.parents[child] = parents
        self._cpd_index[child] = len(self.factors) - 1
        return f

    def add_factor(self, factor: Factor | Sequence[str], values: ArrayLike | None = None,
                   name: str | None = None) -> Factor:
        """Refused: a plain factor would break the directed structure (use :meth:`add_cpd`).

        Parameters
        ----------
        factor : Factor or sequence of str
            Ignored.
        values : array_like, optional
            Ignored.
        name : str, optional
            Ignored.

        Raises
        ------
        ModelError
            Always.
        """
        raise ModelError("a BayesianNetwork takes CPDs only: use add_cpd(child, parents, table), "
                         "or FactorGraph for undirected factors")

    def set_factor_values(self, index: int, values: ArrayLike) -> None:
        """Replace a CPD's table (same shape), checked and normalised like :meth:`add_cpd`.

        Parameters
        ----------
        index : int
            Position of the CPD in :attr:`factors`.
        values : array_like
            The new table, of the CPD's shape.

        Raises
        ------
        ModelError
            A table :func:`cpd_table` refuses, or of another shape.
        """
        f = self.factors[index]
        cards = {n: v.cardinality for n, v in self.variables.items()}
        t = cpd_table(f.variables[0], f.variables[1:], values, cards, self.tol)
        super().set_factor_values(index, t)

    def cpd(self, child: str) -> Factor:
        """The CPD of a variable.

        Parameters
        ----------
        child : str
            A variable of the network.

        Returns
        -------
        Factor
            Over ``(child, *parents)``.

        Raises
        ------
        ModelError
            The variable has no CPD.
        """
        if child not in self._cpd_index:
            raise ModelError(f"variable {child!r} has no CPD")
        return self.factors[self._cpd_index[child]]

    def ancestors(self, names: Iterable[str]) -> set:
        """The given variables and all their ancestors.

        Parameters
        ----------
        names : iterable of str
            Variables of the network.

        Returns
        -------
        set of str
            ``names`` and every variable with a directed path to one of them.
        """
        out, stack = set(), list(names)
        while stack:
            v = stack.pop()
            if v not in out:
                out.add(v)
                stack.extend(self.parents.get(v, ()))
        return out

    def topological_order(self) -> list:
        """The variables, parents before children.

        Returns
        -------
        list of str
            Every variable once, each after all of its parents.
        """
        done, order = set(), []
        for v in self.variables:
            stack = [(v, False)]
            while stack:
                x, expanded = stack.pop()
                if x in done:
                    continue
                if expanded:
                    done.add(x)
                    order.append(x)
                else:
                    stack.append((x, True))
                    stack.extend((p, False) for p in self.parents.get(x, ()) if p not in done)
        return order

    def check(self) -> BayesianNetwork:
        """Check that every variable has a CPD.

        Returns
        -------
        BayesianNetwork
            This network.

        Raises
        ------
        ModelError
            Naming (up to ten of) the variables without a CPD.
        """
        missing = [v for v in self.variables if v not in self._cpd_index]
        if missing:
            raise ModelError(f"variables without a CPD: {missing[:10]}{' ...' if len(missing) > 10 else ''}")
        return self

    @property
    def is_complete(self) -> bool:
        """True when every variable has its CPD and the network holds nothing else."""
        return len(self._cpd_index) == len(self.variables) == len(self.factors)

    def sample(self, n: int, rng: np.random.Generator | int | None = None) -> np.ndarray:
        """Forward (ancestral) samples.

        Parameters
        ----------
        n : int
        rng : numpy.random.Generator or int, optional

        Returns
        -------
        ndarray of int64, shape (n, V): states in the order of ``self.variables``.
        """
        self.check()
        rng = np.random.default_rng(rng)
        names = list(self.variables)
        col = {v: i for i, v in enumerate(names)}
        out = np.zeros((int(n), len(names)), np.int64)
        for v in self.topological_order():
            f = self.cpd(v)
            idx = (slice(None),) + tuple(out[:, col[p]] for p in f.variables[1:])
            probs = f.values[idx] if f.variables[1:] else np.broadcast_to(f.values[:, None], (f.values.shape[0], n))
            probs = probs.reshape(f.values.shape[0], n)
            cum = np.cumsum(probs, axis=0)
            u = rng.random(n) * cum[-1]
            out[:, col[v]] = np.minimum((cum < u).sum(axis=0), f.values.shape[0] - 1)
        return out

    def copy(self) -> BayesianNetwork:
        """A network with the same variables and copies of the CPDs.

        Returns
        -------
        BayesianNetwork
            The copy; changing its tables leaves this network as it is.
        """
        bn = BayesianNetwork(self.variables.values(), self.tol)
        for v, i in self._cpd_index.items():
            bn.add_cpd(v, self.parents[v], self.factors[i].values.copy(), self.factors[i].name)
        return bn

    def __repr__(self) -> str:
        return f"BayesianNetwork({len(self.variables)} variables, {len(self.factors)} CPDs)"
