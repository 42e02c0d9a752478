"""The save/load mixin, in a module of its own so that any fgkin class can inherit it without an import cycle
(``fgkin.persist`` imports the graph classes). Documented and re-exported as ``fgkin.persist.SaveLoadMixin``."""

from __future__ import annotations

from pathlib import Path

__all__ = ["SaveLoadMixin"]


class SaveLoadMixin:
    """Gives a class ``obj.save(path)`` and ``Class.load(path)`` (:func:`save` and
    :func:`load`, the latter refusing a file that holds another class).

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

    def save(self, path) -> Path:
        """Write this object to ``path`` (see :func:`fgkin.save`); returns the path."""
        from .persist import save

        return save(self, path)

    @classmethod
    def load(cls, path):
        """Read an instance of this class from ``path`` (see :func:`fgkin.load`)."""
        from .persist import load

        return load(path, expected=cls)
