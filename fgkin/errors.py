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
    """Base class of every error raised by fgkin."""


class ModelError(FgkinError, ValueError):
    """A graph, variable or factor is inconsistent (unknown or duplicate
    names, mismatched cardinalities, wrong table shapes, bad tables)."""


class DataError(FgkinError, ValueError):
    """Training or query data are unusable: NaN or infinite values, values
    outside a population code's range, missing columns."""


class EvidenceError(FgkinError, ValueError):
    """Evidence is malformed or has zero probability under the model."""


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
    """

    def __init__(self, path: str | os.PathLike, line: int | None, problem: str):
        self.path = str(path)
        self.line = line
        self.problem = problem
        where = f"{self.path}, line {line}" if line is not None else self.path
        super().__init__(f"{where}: {problem}")


class TableSizeError(FgkinError, MemoryError):
    """Exact inference would build a table larger than the configured limit."""


class NotFittedError(FgkinError, AttributeError):
    """An estimator was used before ``fit``."""


class ParameterError(FgkinError, ValueError):
    """A keyword argument has an invalid value (an unknown method, mode or
    schedule, a damping outside [0, 1), a negative iteration count, ...); the
    message names the argument."""
