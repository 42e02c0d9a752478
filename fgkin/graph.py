"""Factor graphs: the user-facing builder and its compiled flat-array form."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import networkx as nx
import numpy as np

from ._save_mixin import SaveLoadMixin
from ._typing import ArrayLike
from .errors import ModelError
from .factors import Factor
from .variables import Variable

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["FactorGraph", "CompiledGraph", "GraphArrays"]


class GraphArrays(NamedTuple):
    """The compiled graph's arrays as the kernels take them.

    One typed argument (a numba named tuple, read field by field) instead of a
    dozen positional ones that could be swapped unnoticed. Shares memory with
    the :class:`CompiledGraph`, so in-place table updates are seen by the
    kernels. Built by :attr:`CompiledGraph.arrays`.

    Attributes
    ----------
    var_off, var_edge_ptr, var_edges, fac_edge_ptr, fac_tab_off : ndarray of int64
        The index arrays of the same names of :class:`CompiledGraph`.
    edge_var, edge_fac, edge_off, edge_stride : ndarray of int64
        Likewise.
    tables, log_scale : ndarray of float64
        The scaled flat tables and the log of each factor's scale.
    """

    var_off: np.ndarray
    var_edge_ptr: np.ndarray
    var_edges: np.ndarray
    fac_edge_ptr: np.ndarray
    fac_tab_off: np.ndarray
    edge_var: np.ndarray
    edge_fac: np.ndarray
    edge_off: np.ndarray
    edge_stride: np.ndarray
    tables: np.ndarray
    log_scale: np.ndarray


@dataclass(frozen=True)
class CompiledGraph:
    """Flat-array form of a factor graph, the only thing kernels see.

    Edges (factor, variable) are numbered factor by factor, slot by slot.
    Factor tables are stored in C order, each scaled to a maximum of 1, with
    the log of the scale kept in ``log_scale``. Built by
    :meth:`FactorGraph.compile`, not by hand. With V variables, F factors
    and E edges:

    Attributes
    ----------
    var_names : tuple of str
        The variables in graph order.
    var_index : dict
        Name -> position in ``var_names``.
    var_card : ndarray of int64, shape (V,)
        Cardinalities.
    var_off : ndarray of int64, shape (V + 1,)
        Offsets of each variable's states in a flat belief vector.
    var_edge_ptr, var_edges : ndarray of int64, shapes (V + 1,) and (E,)
        CSR lists of the edges of each variable.
    fac_edge_ptr : ndarray of int64, shape (F + 1,)
        CSR: the edges of factor f are ``fac_edge_ptr[f]:fac_edge_ptr[f + 1]``.
    fac_tab_off : ndarray of int64, shape (F + 1,)
        Offsets of each factor's table in ``tables``.
    edge_var, edge_fac : ndarray of int64, shape (E,)
        Variable and factor of each edge.
    edge_off : ndarray of int64, shape (E + 1,)
        Offsets of each edge's message in a flat message vector.
    edge_stride : ndarray of int64, shape (E,)
        Stride of the edge's variable in its factor's C-order table.
    tables : ndarray of float64
        All factor tables, flat, each scaled to a maximum of 1.
    log_scale : ndarray of float64, shape (F,)
        Natural log of each table's scale.
    is_forest : bool
        Whether the graph has no cycles (BP is exact).
    tree_sched : ndarray of int64, shape (2, U)
        Two-pass schedule for forests: rows (kind, edge), kind 0 is
        variable-to-factor, 1 factor-to-variable; upward half first.
    tree_roots : ndarray of int64
        One root variable per connected component (forests only).
    flood_sched, seq_sched : ndarray of int64
        Flooding and sequential schedules for loopy BP.
    lossy : tuple of int
        Factors with positive entries below float64's range relative to
        their maximum (flushed to 0 in ``tables``).
    cache : dict
        Derived structures (pruned tree plans, elimination trees), dropped
        with the compiled graph.
    """

    var_names: tuple
    var_index: dict            # name -> position in var_names
    var_card: np.ndarray       # (V,) int64
    var_off: np.ndarray        # (V+1,) offsets of each variable's states
    var_edge_ptr: np.ndarray   # (V+1,) CSR over var_edges
    var_edges: np.ndarray      # (E,) edges of each variable
    fac_edge_ptr: np.ndarray   # (F+1,) CSR: edges of factor f
    fac_tab_off: np.ndarray    # (F+1,) offsets into tables
    edge_var: np.ndarray       # (E,)
    edge_fac: np.ndarray       # (E,)
    edge_off: np.ndarray       # (E+1,) offsets of each edge's message
    edge_stride: np.ndarray    # (E,) stride of the edge's variable in its table
    tables: np.ndarray         # flat float64
    log_scale: np.ndarray      # (F,)
    is_forest: bool
    tree_sched: np.ndarray     # (2, U) int64: (kind, edge), kind 0 = v2f, 1 = f2v; upward half first
    tree_roots: np.ndarray     # one root variable per connected component (forests only)
    flood_sched: np.ndarray
    seq_sched: np.ndarray
    # factors with positive entries below float64's range relative to their maximum: flushed to 0 in ``tables``
    lossy: tuple = ()
    # derived structures (pruned tree plans, elimination trees), dropped with the compiled graph
    cache: dict = field(default_factory=dict, compare=False, repr=False)

    def update_factor(self, fi: int, table: np.ndarray) -> None:
        """Write a factor's new table into the flat arrays in place.

        Cached elimination trees are dropped (rebuilt on next use).

        Parameters
        ----------
        fi : int
            Index of the factor.
        table : ndarray
            Its new table, of the factor's shape, with a positive maximum.
        """
        m = table.max()
        scaled = (table / m).ravel()
        self.tables[self.fac_tab_off[fi]:self.fac_tab_off[fi + 1]] = scaled
        self.log_scale[fi] = np.log(m)
        lossy = set(self.lossy) - {fi}
        if np.any((scaled < np.finfo(np.float64).tiny) & (table.ravel() > 0)):
            lossy.add(fi)
        object.__setattr__(self, "lossy", tuple(sorted(lossy)))
        # elimination trees and the log-space BP tables hold their own (log) tables: rebuild them on next use
        # (a refusal stays valid, it depends on sizes only)
        derived = ("elimination", "junction", "log_tables")
        for key in [k for k in self.cache if isinstance(k, tuple) and k[0] in derived]:
            if not isinstance(self.cache[key], Exception):
                del self.cache[key]

    @property
    def arrays(self) -> GraphArrays:
        """The arrays the kernels read, as one :class:`GraphArrays` (built once)."""
        a = self.cache.get("arrays")
        if a is None:
            a = self.cache["arrays"] = GraphArrays(*(getattr(self, f) for f in GraphArrays._fields))
        return a

    @property
    def n_vars(self) -> int:
        return len(self.var_names)

    @property
    def n_states(self) -> int:
        return int(self.var_off[-1])

    @property
    def n_msg(self) -> int:
        return int(self.edge_off[-1])


class FactorGraph(SaveLoadMixin):
    """A factor graph over discrete (and population-coded) variables.

    Build it with :meth:`add_variable` and :meth:`add_factor`; inference
    compiles it once into flat arrays (:meth:`compile`) and reuses them until
    the graph changes. Save it with :meth:`save`, read it back with
    :meth:`load`.

    Parameters
    ----------
    variables : iterable of Variable, optional
        Variables to add, in order (names must be unique).
    factors : iterable of Factor, optional
        Factors to add, over those variables.

    Raises
    ------
    ModelError
        A duplicate variable name, or a factor over an unknown variable or
        with an axis whose length is not the variable's cardinality.

    Examples
    --------
    >>> g = FactorGraph()
    >>> g.add_variable("a", 2, ["off", "on"])
    Variable('a', 2)
    >>> _ = g.add_variable("b", 2)
    >>> g.add_factor(["a", "b"], [[1.0, 2.0], [3.0, 4.0]])
    Factor(['a', 'b'], shape=(2, 2))
    >>> g.factors[0].name
    'f0'
    >>> g
    FactorGraph(2 variables, 1 factors)
    >>> g.is_tree()
    True
    """

    def __init__(self, variables: Iterable[Variable] = (), factors: Iterable[Factor] = ()):
        self.variables: dict[str, Variable] = {}
        self.factors: list[Factor] = []
        self._compiled: CompiledGraph | None = None
        for v in variables:
            self.add_variable(v)
        for f in factors:
            self.add_factor(f)

    # -- building -----------------------------------------------------------
    def add_variable(self, variable: Variable | str, cardinality: int | None = None,
                     labels: Sequence[str] | None = None) -> Variable:
        """Add a variable.

        Parameters
        ----------
        variable : Variable or str
            A :class:`Variable` (or :class:`PopulationCode`), or the name of
            a new discrete variable.
        cardinality : int, optional
            Number of states, when ``variable`` is a name (required then).
        labels : sequence of str, optional
            State labels, when ``variable`` is a name.

        Returns
        -------
        Variable
            The variable added.

        Raises
        ------
        ModelError
            A name without a cardinality, or a name already in the graph.
        """
        if not isinstance(variable, Variable):
            if cardinality is None:
                raise ModelError(f"variable {variable!r}: give a cardinality")
            variable = Variable(variable, cardinality, labels)
        if variable.name in self.variables:
            raise ModelError(f"duplicate variable name {variable.name!r}")
        self.variables[variable.name] = variable
        self._compiled = None
        return variable

    def add_factor(self, factor: Factor | Sequence[str], values: ArrayLike | None = None,
                   name: str | None = None) -> Factor:
        """Add a factor.

        Parameters
        ----------
        factor : Factor or sequence of str
            A :class:`Factor`, or the names of the variables of a new one
            (one table axis per variable, in this order).
        values : array_like, optional
            The table, when ``factor`` is a list of names: non-negative,
            finite, of shape (K_1, ..., K_n).
        name : str, optional
            Name of a new factor (default ``f<index>``).

        Returns
        -------
        Factor
            The factor added (named ``f<index>`` if it had no name).

        Raises
        ------
        ModelError
            No variables, an unknown variable, an axis whose length is not
            the variable's cardinality, or an invalid table.
        """
        if not isinstance(factor, Factor):
            factor = Factor(factor, values, name=name)
        label = factor._label()
        if not factor.variables:
            raise ModelError(f"{label} has no variables")
        for v, k in zip(factor.variables, factor.values.shape):
            if v not in self.variables:
                raise ModelError(f"{label} refers to unknown variable {v!r}")
            want = self.variables[v].cardinality
            if k != want:
                raise ModelError(
                    f"{label}: axis for variable {v!r} has length {k}, but the variable has cardinality {want}"
                )
        if factor.name is None:
            factor.name = f"f{len(self.factors)}"
        self.factors.append(factor)
        self._compiled = None
        return factor

    def set_factor_values(self, index: int, values: ArrayLike) -> None:
        """Replace the table of a factor (same shape), e.g. after learning.

        A compiled graph is updated in place (its flat tables and scales),
        not recompiled: EM changes every factor in every M-step.

        Parameters
        ----------
        index : int
            Position of the factor in :attr:`factors`.
        values : array_like
            The new table, of the factor's shape.

        Raises
        ------
        ModelError
            No such factor, a table of another shape, or an invalid (negative,
            non-finite, all-zero) table.
        """
        if not isinstance(index, (int, np.integer)) or not 0 <= index < len(self.factors):
            raise ModelError(f"set_factor_values: no factor {index!r} (the graph has {len(self.factors)})")
        f = self.factors[index]
        new = Factor(f.variables, values, f.name)
        if new.values.shape != f.values.shape:
            raise ModelError(f"{f._label()}: new table has shape {new.values.shape}, expected {f.values.shape}")
        if self._compiled is not None and not new.values.max() > 0:
            raise ModelError(f"{f._label()}: table is all zero")
        self.factors[index] = new
        if self._compiled is not None:
            self._compiled.update_factor(int(index), new.values)

    def copy(self) -> FactorGraph:
        """A new graph with the same variables (shared) and copies of the factors.

        Returns
        -------
        FactorGraph
            The copy; changing its factors leaves this graph as it is.
        """
        g = FactorGraph()
        for v in self.variables.values():
            g.add_variable(v)
        for f in self.factors:
            g.add_factor(f.copy())
        return g

    def __repr__(self) -> str:
        return f"FactorGraph({len(self.variables)} variables, {len(self.factors)} factors)"

    # -- views ---------------------------------------------------------------
    def to_networkx(self) -> nx.Graph:
        """The graph as a bipartite networkx graph.

        Returns
        -------
        networkx.Graph
            Variable nodes ``("var", name)`` with ``bipartite=0``,
            ``cardinality`` and ``label``; factor nodes ``("factor", i)``
            with ``bipartite=1`` and ``label`` (the factor's name).
        """
        G = nx.Graph()
        for name, v in self.variables.items():
            G.add_node(("var", name), bipartite=0, cardinality=v.cardinality, label=name)
        for i, f in enumerate(self.factors):
            G.add_node(("factor", i), bipartite=1, label=f.name)
            for v in f.variables:
                G.add_edge(("factor", i), ("var", v))
        return G

    def is_tree(self) -> bool:
        """Whether the factor graph has no cycles.

        Returns
        -------
        bool
            True for a tree or a forest (belief propagation is exact there).
        """
        return nx.is_forest(self.to_networkx())

    def draw(self, ax: Axes | None = None, **kwargs) -> Axes:
        """Draw the bipartite graph with matplotlib.

        Variables are circles labelled with their names, factors are black
        squares (spring layout, seeded: the same picture every time).

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            Where to draw (default: the current axes).
        **kwargs
            Not used (accepted for compatibility).

        Returns
        -------
        matplotlib.axes.Axes
            The axes drawn on.
        """
        import matplotlib.pyplot as plt

        G = self.to_networkx()
        ax = ax or plt.gca()
        pos = nx.spring_layout(G, seed=0)
        vnodes = [n for n in G if n[0] == "var"]
        fnodes = [n for n in G if n[0] == "factor"]
        nx.draw_networkx_nodes(G, pos, nodelist=vnodes, node_shape="o", node_color="#9ecae1", ax=ax)
        nx.draw_networkx_nodes(G, pos, nodelist=fnodes, node_shape="s", node_color="#444444", node_size=120, ax=ax)
        nx.draw_networkx_edges(G, pos, ax=ax)
        nx.draw_networkx_labels(G, pos, labels={n: G.nodes[n]["label"] for n in vnodes}, ax=ax)
        ax.set_axis_off()
        return ax

    # -- compilation ---------------------------------------------------------
    def compile(self) -> CompiledGraph:
        """Compile into flat arrays (cached until the graph changes).

        Returns
        -------
        CompiledGraph
            The flat-array form the inference kernels use.

        Raises
        ------
        ModelError
            A factor whose table is all zero.
        """
        if self._compiled is None:
            self._compiled = _compile(self)
        return self._compiled


def _compile(g: FactorGraph) -> CompiledGraph:
    names = tuple(g.variables)
    vidx = {n: i for i, n in enumerate(names)}
    var_card = np.array([g.variables[n].cardinality for n in names], dtype=np.int64)
    var_off = np.concatenate([[0], np.cumsum(var_card)]).astype(np.int64)
    fac_edge_ptr = [0]
    fac_tab_off = [0]
    edge_var, edge_fac, edge_stride, tables, log_scale, lossy = [], [], [], [], [], []
    for fi, f in enumerate(g.factors):
        t = f.values
        m = t.max()
        if m <= 0:
            raise ModelError(f"{f._label()}: table is all zero")
        scaled = (t / m).ravel()
        if np.any((scaled < np.finfo(np.float64).tiny) & (t.ravel() > 0)):
            lossy.append(fi)
        tables.append(scaled)
        log_scale.append(np.log(m))
        strides = np.cumprod((t.shape + (1,))[::-1])[::-1][1:]  # C-order strides in cells
        for v, s in zip(f.variables, strides):
            edge_var.append(vidx[v])
            edge_fac.append(fi)
            edge_stride.append(int(s))
        fac_edge_ptr.append(len(edge_var))
        fac_tab_off.append(fac_tab_off[-1] + t.size)
    edge_var = np.array(edge_var, dtype=np.int64)
    E = len(edge_var)
    edge_off = np.concatenate([[0], np.cumsum(var_card[edge_var])]).astype(np.int64)
    order = np.argsort(edge_var, kind="stable")
    var_edges = order.astype(np.int64)
    var_edge_ptr = np.concatenate([[0], np.cumsum(np.bincount(edge_var, minlength=len(names)))]).astype(np.int64)

    G = g.to_networkx()
    forest = nx.is_forest(G)
    flood = np.vstack([np.r_[np.zeros(E, np.int64), np.ones(E, np.int64)],
                       np.r_[np.arange(E), np.arange(E)]]).astype(np.int64)
    kinds, edges = [], []
    for fi in range(len(g.factors)):
        es = range(fac_edge_ptr[fi], fac_edge_ptr[fi + 1])
        kinds += [0] * len(es) + [1] * len(es)
        edges += list(es) + list(es)
    seq = np.array([kinds, edges], dtype=np.int64).reshape(2, -1)
    if forest:
        tree, roots = _tree_schedule(G, fac_edge_ptr, edge_var, vidx)
    else:
        tree, roots = np.zeros((2, 0), np.int64), np.zeros(0, np.int64)
    return CompiledGraph(
        var_names=names, var_index=vidx, var_card=var_card, var_off=var_off,
        var_edge_ptr=var_edge_ptr, var_edges=var_edges,
        fac_edge_ptr=np.array(fac_edge_ptr, dtype=np.int64),
        fac_tab_off=np.array(fac_tab_off, dtype=np.int64),
        edge_var=edge_var, edge_fac=np.array(edge_fac, dtype=np.int64),
        edge_off=edge_off, edge_stride=np.array(edge_stride, dtype=np.int64),
        tables=np.concatenate(tables) if tables else np.zeros(0),
        log_scale=np.array(log_scale, dtype=np.float64),
        is_forest=forest, tree_sched=tree, tree_roots=roots, flood_sched=flood, seq_sched=seq,
        lossy=tuple(lossy),
    )


def _tree_schedule(G: nx.Graph, fac_edge_ptr, edge_var, vidx) -> np.ndarray:
    """Two-pass (leaves to root, root to leaves) schedule for a forest."""
    names = list(vidx)   # vidx maps each name to its position in the graph's order
    edge_of = {}
    for fi in range(len(fac_edge_ptr) - 1):
        for e in range(fac_edge_ptr[fi], fac_edge_ptr[fi + 1]):
            edge_of[(fi, int(edge_var[e]))] = e
    up, down, roots = [], [], []
    for comp in nx.connected_components(G):
        # the component's first variable in the graph's order (every component has one): by index, not
        # name, so the plan does not depend on how names compare (nor fail on names that do not)
        r = min(vidx[n[1]] for n in comp if n[0] == "var")
        root = ("var", names[r])
        roots.append(r)
        order = list(nx.bfs_edges(G, root))  # (parent, child) in BFS order
        for parent, child in order:
            if child[0] == "var":     # factor parent -> variable child
                e = edge_of[(parent[1], vidx[child[1]])]
                up.append((0, e))     # child var sends to parent factor
                down.append((1, e))   # parent factor sends to child var
            else:                     # variable parent -> factor child
                e = edge_of[(child[1], vidx[parent[1]])]
                up.append((1, e))
                down.append((0, e))
    sched = up[::-1] + down
    return np.array(sched, dtype=np.int64).T.reshape(2, -1), np.array(sorted(roots), dtype=np.int64)
