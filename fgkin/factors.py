"""Factor tables over named variables."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ._typing import ArrayLike
from .errors import EvidenceError, ModelError

__all__ = ["Factor"]


class Factor:
    """A non-negative table over an ordered list of variables.

    Parameters
    ----------
    variables : sequence of str
        Names of the variables the factor depends on, in axis order.
    values : array_like
        Table of shape ``(card_1, ..., card_n)`` (axis i belongs to
        ``variables[i]``), float64, non-negative and finite.
    name : str, optional
        A label used in error messages.

    Raises
    ------
    ModelError
        A variable listed twice, a table with another number of axes, or
        entries that are negative, NaN or infinite.

    Examples
    --------
    >>> f = Factor(["a", "b"], [[1.0, 2.0], [3.0, 4.0]], name="ab")
    >>> f.marginalize(["b"]).values
    array([3., 7.])
    >>> f.reduce({"a": 1}).values
    array([3., 4.])
    """

    def __init__(self, variables: Sequence[str], values: ArrayLike, name: str | None = None):
        variables = tuple(variables)
        self.name = name
        if len(set(variables)) != len(variables):
            raise ModelError(f"{self._label(variables)}: a variable appears twice in {variables}")
        table = np.array(values, dtype=np.float64)
        if table.ndim != len(variables):
            raise ModelError(
                f"{self._label(variables)}: table has {table.ndim} axes for {len(variables)} variables"
            )
        if not np.all(np.isfinite(table)):
            raise ModelError(f"{self._label(variables)}: table contains NaN or infinite entries")
        if np.any(table < 0):
            raise ModelError(f"{self._label(variables)}: table contains negative entries")
        self.variables = variables
        self.values = table

    def _label(self, variables=None) -> str:
        return f"factor {self.name!r}" if self.name else f"factor over {tuple(variables or self.variables)}"

    @property
    def cards(self) -> tuple[int, ...]:
        """Cardinalities of the factor's variables."""
        return self.values.shape

    def __repr__(self) -> str:
        return f"Factor({list(self.variables)}, shape={self.values.shape})"

    def copy(self) -> Factor:
        """A factor with the same scope and name and a copy of the table.

        Returns
        -------
        Factor
            The copy.
        """
        return Factor(self.variables, self.values.copy(), self.name)

    def _aligned(self, variables: Sequence[str]) -> np.ndarray:
        """View of the table broadcastable over ``variables`` (a superset)."""
        perm = [self.variables.index(v) for v in variables if v in self.variables]
        t = self.values.transpose(perm)
        shape = [self.values.shape[self.variables.index(v)] if v in self.variables else 1
                 for v in variables]
        return t.reshape(shape)

    def product(self, other: Factor) -> Factor:
        """Pointwise product over the union of both scopes (also ``self * other``).

        Parameters
        ----------
        other : Factor
            The other factor; shared variables must have equal cardinalities.

        Returns
        -------
        Factor
            Over this factor's variables followed by ``other``'s new ones.

        Raises
        ------
        ModelError
            A shared variable with two different cardinalities.
        """
        for v in set(self.variables) & set(other.variables):
            a = self.values.shape[self.variables.index(v)]
            b = other.values.shape[other.variables.index(v)]
            if a != b:
                raise ModelError(f"variable {v!r} has cardinality {a} in one factor and {b} in the other")
        union = self.variables + tuple(v for v in other.variables if v not in self.variables)
        return Factor(union, self._aligned(union) * other._aligned(union))

    __mul__ = product

    def marginalize(self, variables: Sequence[str], mode: str = "sum") -> Factor:
        """Sum (or maximise) variables out.

        Parameters
        ----------
        variables : str or sequence of str
            The variables to remove.
        mode : {"sum", "max"}
            Sum them out, or take the maximum over them.

        Returns
        -------
        Factor
            Over the remaining variables, in their order.

        Raises
        ------
        ModelError
            A variable not in the factor.
        """
        variables = [variables] if isinstance(variables, str) else list(variables)
        for v in variables:
            if v not in self.variables:
                raise ModelError(f"{self._label()}: cannot marginalise unknown variable {v!r}")
        axes = tuple(self.variables.index(v) for v in variables)
        red = np.max if mode == "max" else np.sum
        keep = tuple(v for v in self.variables if v not in variables)
        return Factor(keep, red(self.values, axis=axes), self.name)

    def reduce(self, evidence: Mapping[str, int]) -> Factor:
        """Fix variables to states, removing them from the scope.

        Parameters
        ----------
        evidence : mapping of str to int
            Variable name -> state index; names not in the factor are ignored.

        Returns
        -------
        Factor
            The slice of the table over the other variables.

        Raises
        ------
        EvidenceError
            A state outside ``0..K-1``.
        """
        index = []
        keep = []
        for v, k in zip(self.variables, self.values.shape):
            if v in evidence:
                s = int(evidence[v])
                if not 0 <= s < k:
                    raise EvidenceError(f"evidence {v}={s} outside 0..{k - 1}")
                index.append(s)
            else:
                index.append(slice(None))
                keep.append(v)
        return Factor(keep, self.values[tuple(index)], self.name)

    def normalize(self) -> Factor:
        """Scale so that the entries sum to 1.

        Returns
        -------
        Factor
            A new factor; this one is unchanged.

        Raises
        ------
        ModelError
            The table is all zero.
        """
        s = self.values.sum()
        if s <= 0:
            raise ModelError(f"{self._label()}: cannot normalise an all-zero table")
        return Factor(self.variables, self.values / s, self.name)

    def log(self) -> np.ndarray:
        """Natural log of the table.

        Returns
        -------
        ndarray
            Of the table's shape, ``-inf`` where the table is 0.
        """
        with np.errstate(divide="ignore"):
            return np.log(self.values)

    def transpose(self, variables: Sequence[str]) -> Factor:
        """The same factor with its axes in another order.

        Parameters
        ----------
        variables : sequence of str
            The factor's variables in the new order.

        Returns
        -------
        Factor
            The reordered factor (same name).

        Raises
        ------
        ModelError
            ``variables`` is not a reordering of the factor's variables.
        """
        if sorted(variables) != sorted(self.variables):
            raise ModelError(f"{self._label()}: {list(variables)} is not a reordering of {list(self.variables)}")
        return Factor(variables, self._aligned(variables), self.name)
