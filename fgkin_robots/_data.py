"""The one array/DataFrame adapter of fgkin_robots, and the population codes the models learn.

Every estimator, the analytic kinematics and the trajectory helpers read their
inputs through :func:`as_array` (an (N, D) array or a DataFrame with named
columns, checked the same way everywhere) and hand results back through
:func:`to_output` (a DataFrame if the input was one).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from fgkin import DataError, PopulationCode

__all__ = ["as_array", "to_output", "make_codes", "output_width", "rows_in_range"]


def as_array(x, columns: Sequence[str], what: str, *, defaults: Mapping[str, float] | None = None,
             finite: bool = True):
    """Read ``x`` as an (N, len(columns)) float array.

    Parameters
    ----------
    x : array_like of shape (N, D) or (D,), or pandas.DataFrame
        A DataFrame is read by column name (other columns are ignored); an
        array must have its columns in the order of ``columns``.
    columns : sequence of str
        The columns wanted.
    what : str
        Who is asking, for error messages (e.g. ``"ArmIK.predict"``).
    defaults : mapping of str to float, optional
        Values for trailing columns that may be absent (a DataFrame without
        the column, or an array with fewer columns).
    finite : bool
        Reject NaN and infinite values (default); with False they pass through.

    Returns
    -------
    a : ndarray of shape (N, len(columns))
    frame : bool
        Whether ``x`` was a DataFrame (answers then go back as DataFrames).

    Raises
    ------
    DataError
        Missing columns, a wrong shape, or (with ``finite``) a NaN or infinite
        value, naming the column and row.
    """
    import pandas as pd

    columns = list(columns)
    defaults = dict(defaults or {})
    frame = isinstance(x, pd.DataFrame)
    if frame:
        names = {str(c): c for c in x.columns}     # columns named by numbers are found by their str()
        missing = [c for c in columns if c not in names and c not in defaults]
        if missing:
            raise DataError(f"{what}: missing columns {missing}")
        a = np.column_stack([x[names[c]].to_numpy(dtype=float) if c in names else np.full(len(x), defaults[c])
                             for c in columns]) if len(columns) else np.zeros((len(x), 0))
    else:
        try:
            a = np.asarray(x, dtype=float)
        except (TypeError, ValueError) as exc:
            raise DataError(f"{what}: expected numbers ({', '.join(columns)}), got {exc}") from None
        a = np.atleast_2d(a)
        n_opt = 0
        for c in reversed(columns):
            if c not in defaults:
                break
            n_opt += 1
        if a.ndim == 2 and len(columns) - n_opt <= a.shape[1] < len(columns):
            a = np.column_stack([a] + [np.full(len(a), defaults[c]) for c in columns[a.shape[1]:]])
        if a.ndim != 2 or a.shape[1] != len(columns):
            shapes = " or ".join(f"(N, {d})" for d in range(len(columns) - n_opt, len(columns) + 1))
            raise DataError(f"{what}: expected an {shapes} array with columns {columns}, got shape {np.shape(x)}")
    if finite:
        bad = ~np.isfinite(a)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise DataError(f"{what}: column {columns[c]!r} row {r} is {a[r, c]} (NaN or infinite)")
    return a, frame


def to_output(a, columns: Sequence[str], frame: bool, index=None):
    """``a`` as a DataFrame with ``columns`` if ``frame``, else ``a`` itself."""
    if frame:
        import pandas as pd

        return pd.DataFrame(a, columns=list(columns), index=index)
    return a


def output_width(n_states: int, at_50: float) -> float:
    """Output tuning width in spacings: ``at_50`` at K = 50, the same fraction of
    the range at other K, never below one spacing."""
    return max(1.0, at_50 * (n_states - 1) / 49)


def make_codes(data, columns: Sequence[str], n_states: int, margin: float = 0.0, width_factor: float = 1.0):
    """One uniform population code per column, spanning the column's range.

    Parameters
    ----------
    data : pandas.DataFrame or mapping of str to array_like
        The training data, read by column name.
    columns : sequence of str
        The columns to code.
    n_states : int
        Neurons per code.
    margin : float
        The codes span each column's range plus this fraction of it.
    width_factor : float
        Tuning widths in spacings of the centres.

    Returns
    -------
    list of PopulationCode
        One per column, named by it.
    """
    codes = []
    for c in columns:
        x = np.asarray(data[c], dtype=float)
        lo, hi = float(np.min(x)), float(np.max(x))
        pad = (hi - lo) * margin + 1e-9 * max(1.0, abs(hi), abs(lo))
        codes.append(PopulationCode(c, lo - pad, hi + pad, n_states, width_factor=width_factor))
    return codes


def rows_in_range(codes, frame, columns) -> np.ndarray:
    """Which rows of a frame lie within the ranges of learned codes.

    Parameters
    ----------
    codes : dict of str to PopulationCode
        The learned codes, by column.
    frame : pandas.DataFrame or mapping of str to array_like
        The rows.
    columns : sequence of str
        The columns checked.

    Returns
    -------
    ndarray of bool, shape (N,)
        True where every one of ``columns`` lies within its code's range.
    """
    return np.all([(np.asarray(frame[c]) >= codes[c].low) & (np.asarray(frame[c]) <= codes[c].high)
                   for c in columns], axis=0)
