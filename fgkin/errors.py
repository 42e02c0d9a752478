"""Exception classes raised by fgkin.

Every error fgkin raises on bad input is one of these, and each one names the
offending variable, factor, column, file or line in its message.
"""

from __future__ import annotations

import os

__all__ = [
    "FgkinError",
    "ModelError",
    "DataError",
    "EvidenceError",
    "FileFormatError",
    "TableSizeError",
    "NotFittedError",
    "ParameterError",
]


class FgkinError(Exception):
    """Base class of every error raised by fgkin.

    Examples
    --------
    One ``except`` clause catches every error fgkin raises on bad input:

    >>> import fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("a", 2)
    >>> try:
    ...     fgkin.infer(g, evidence={"a": 5})
    ... except fgkin.FgkinError as e:
    ...     print(type(e).__name__, "-", e)
    EvidenceError - evidence for variable 'a': state 5 is not in 0..1
    """


class ModelError(FgkinError, ValueError):
    """A graph, variable or factor is inconsistent (unknown or duplicate
    names, mismatched cardinalities, wrong table shapes, bad tables).

    Examples
    --------
    >>> import fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("a", 2)
    >>> g.add_factor(["a"], [1.0, 2.0, 3.0])
    Traceback (most recent call last):
    ...
    fgkin.errors.ModelError: factor over ('a',): axis for variable 'a' has length 3, but the variable has cardinality 2
    """


class DataError(FgkinError, ValueError):
    """Training or query data are unusable: NaN or infinite values, values
    outside a population code's range, missing columns.

    Examples
    --------
    >>> import numpy as np, fgkin
    >>> fgkin.PopulationCode("x", 0.0, 1.0, 5).encode([0.5, np.nan])
    Traceback (most recent call last):
    ...
    fgkin.errors.DataError: population code 'x': value at row 1 is nan (NaN or infinite)
    """


class EvidenceError(FgkinError, ValueError):
    """Evidence is malformed or has zero probability under the model.

    Examples
    --------
    >>> import fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("a", 2)
    >>> fgkin.infer(g, evidence={"a": 5})
    Traceback (most recent call last):
    ...
    fgkin.errors.EvidenceError: evidence for variable 'a': state 5 is not in 0..1
    """


class FileFormatError(FgkinError, ValueError):
    """A model, evidence or data file is malformed, or cannot be written.

    The message gives the file, the line and the problem.

    Parameters
    ----------
    path : str or path-like
        The file.
    line : int or None
        The line (1-based), or None when the problem is not on one line.
    problem : str
        What is wrong.

    Examples
    --------
    >>> import os, tempfile, fgkin
    >>> path = os.path.join(tempfile.mkdtemp(), "bad.fg")
    >>> _ = open(path, "w").write("two\\n")
    >>> try:
    ...     fgkin.read_fg(path)
    ... except fgkin.FileFormatError as e:
    ...     print(e.line, "-", e.problem)
    1 - expected the number of factors (an integer in ASCII digits), got 'two'
    """

    def __init__(self, path: str | os.PathLike, line: int | None, problem: str):
        self.path = str(path)
        self.line = line
        self.problem = problem
        where = f"{self.path}, line {line}" if line is not None else self.path
        super().__init__(f"{where}: {problem}")


class TableSizeError(FgkinError, MemoryError):
    """Exact inference would build a table larger than the configured limit.

    Examples
    --------
    Six variables of ten states, all pairs linked: exact inference needs a clique of 10^6 cells:

    >>> import numpy as np, fgkin
    >>> g = fgkin.FactorGraph()
    >>> names = [f"v{i}" for i in range(6)]
    >>> for n in names:
    ...     _ = g.add_variable(n, 10)
    >>> for i in range(6):
    ...     for j in range(i + 1, 6):
    ...         _ = g.add_factor([names[i], names[j]], np.ones((10, 10)))
    >>> fgkin.infer(g, method="exact", max_cells=1000)
    Traceback (most recent call last):
    ...
    fgkin.errors.TableSizeError: exact inference refused: ... a clique of 1,000,000 cells ... or use method='bp')
    """


class NotFittedError(FgkinError, AttributeError):
    """An estimator was used before ``fit``.

    Examples
    --------
    >>> from fgkin_robots.sequences import MeanTrajectory
    >>> MeanTrajectory().generate()
    Traceback (most recent call last):
    ...
    fgkin.errors.NotFittedError: this MeanTrajectory is not fitted yet; call fit(demos) first
    """


class ParameterError(FgkinError, ValueError):
    """A keyword argument has an invalid value (an unknown method, mode or
    schedule, a damping outside [0, 1), a negative iteration count, ...); the
    message names the argument.

    Examples
    --------
    >>> import fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("a", 2)
    >>> fgkin.infer(g, method="magic")
    Traceback (most recent call last):
    ...
    fgkin.errors.ParameterError: method must be one of 'auto', 'bp', 'exact'; got 'magic'
    """
