"""The save/load mixin, in a module of its own so that any fgkin class can inherit it without an import cycle
(``fgkin.persist`` imports the graph classes). Documented and re-exported as ``fgkin.persist.SaveLoadMixin``."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TypeVar

__all__ = ["SaveLoadMixin"]

_T = TypeVar("_T", bound="SaveLoadMixin")


class SaveLoadMixin:
    """Gives a class ``obj.save(path)`` and ``Class.load(path)``.

    A base of :class:`~fgkin.FactorGraph`, of every ``fgkin_robots``
    estimator and of every sequence learner. The methods are
    :func:`~fgkin.save` and :func:`~fgkin.load`, the latter refusing a file
    that holds an object of another class.

    Examples
    --------
    >>> from fgkin.persist import SaveLoadMixin, register_class
    >>> class MyModel(SaveLoadMixin):   # in fgkin / fgkin_robots, or registered
    ...     pass
    >>> _ = register_class(MyModel)
    >>> import os, tempfile
    >>> m = MyModel(); m.weights_ = [1.0, 2.0]
    >>> path = m.save(os.path.join(tempfile.mkdtemp(), "m.fgz"))
    >>> MyModel.load(path).weights_
    [1.0, 2.0]
    """

    def save(self, path: str | os.PathLike) -> Path:
        """Write this object to a file (:func:`fgkin.save`).

        Parameters
        ----------
        path : str or path-like
            Where to write (conventionally ``*.fgz``); written atomically.

        Returns
        -------
        Path
            The path written.

        Raises
        ------
        UnsupportedTypeError
            An attribute has a type the format cannot store (named in the
            message); nothing is written.
        FileFormatError
            The file cannot be written; an existing file is left as it was.

        Examples
        --------
        >>> import os, tempfile, fgkin
        >>> g = fgkin.FactorGraph([fgkin.Variable("a", 2)])
        >>> path = g.save(os.path.join(tempfile.mkdtemp(), "g.fgz"))
        >>> fgkin.FactorGraph.load(path)
        FactorGraph(1 variables, 0 factors)
        """
        from .persist import save

        return save(self, path)

    @classmethod
    def load(cls: type[_T], path: str | os.PathLike) -> _T:
        """Read an instance of this class (or of a subclass) from a file.

        Parameters
        ----------
        path : str or path-like
            A file written by :meth:`save` or :func:`fgkin.save`.

        Returns
        -------
        object
            The saved instance, equal to the original (an estimator predicts
            exactly as before).

        Raises
        ------
        FileFormatError
            The file holds an object of another class (the message names
            both), or is not a readable fgkin file (see :func:`fgkin.load`).
        FileNotFoundError
            No such file.

        Examples
        --------
        >>> import os, tempfile, fgkin
        >>> path = fgkin.FactorGraph().save(os.path.join(tempfile.mkdtemp(), "g.fgz"))
        >>> from fgkin_robots import ArmIK
        >>> ArmIK.load(path)
        Traceback (most recent call last):
        ...
        fgkin.errors.FileFormatError: ...holds a FactorGraph, expected ArmIK
        """
        from .persist import load

        return load(path, expected=cls)
