"""The public API of fgkin and fgkin_robots, as the documentation defines it (no pytest needed).

Used by ``tests/test_docstrings.py`` (every entry has a numpydoc docstring matching its signature) and by
``docs/conf.py`` (every entry appears in the built API reference). Public means: what the packages export
(``__all__``), and in every public submodule (no part of its name starts with ``_``) the names in its
``__all__``, or, for a module without one, the functions, numba kernels and classes it defines whose names
do not start with ``_``; with the public methods each public class defines.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil

PACKAGES = ("fgkin", "fgkin_robots")


def is_kernel(obj) -> bool:
    """Whether ``obj`` is a numba dispatcher (it compiles the plain Python function ``obj.py_func``)."""
    return inspect.isfunction(getattr(obj, "py_func", None))


def public_modules() -> list[str]:
    """Dotted names of the two packages and of all their public submodules."""
    out = []
    for name in PACKAGES:
        pkg = importlib.import_module(name)
        out.append(name)
        for m in pkgutil.walk_packages(pkg.__path__, name + "."):
            if not any(part.startswith("_") for part in m.name.split(".")):
                out.append(m.name)
    return out


def public_api() -> dict[str, object]:
    """Dotted name (where the object is defined) -> function, numba kernel, class or method, sorted.

    A module whose optional dependency (mujoco, torch, dask, ...) is missing is left out.
    """
    seen: dict[str, object] = {}
    for name in public_modules():
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name and e.name.split(".")[0] in PACKAGES:
                raise
            continue
        if hasattr(mod, "__all__"):
            objs = [getattr(mod, n) for n in mod.__all__]
        else:
            objs = [o for n, o in vars(mod).items() if not n.startswith("_")
                    and (inspect.isfunction(o) or inspect.isclass(o) or is_kernel(o))
                    and getattr(getattr(o, "py_func", o), "__module__", None) == name]
        for o in objs:
            if is_kernel(o):
                seen.setdefault(f"{o.py_func.__module__}.{o.py_func.__qualname__}", o)
                continue
            if not (inspect.isfunction(o) or inspect.isclass(o)):
                continue                           # constants
            key = f"{o.__module__}.{o.__qualname__}"
            seen.setdefault(key, o)
            if inspect.isclass(o):
                for mn, mo in vars(o).items():
                    f = mo.__func__ if isinstance(mo, (classmethod, staticmethod)) else mo
                    if not mn.startswith("_") and inspect.isfunction(f):
                        seen.setdefault(f"{key}.{mn}", f)
    return dict(sorted(seen.items()))
