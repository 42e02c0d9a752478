"""Every public callable of fgkin and fgkin_robots has a numpydoc docstring that matches its signature.

The public API is what the packages export (``__all__``) and the public names defined in every public
submodule (those the Sphinx API reference documents), with the public methods of each public class. Each is
checked with :func:`numpydoc.validate.validate` for:

- GL08: a docstring; SS01: a one-line summary;
- PR01 / PR02: every signature parameter documented, none documented that the signature lacks
  (``*args`` / ``**kwargs`` included); PR04: every documented parameter has a type;
- RT01 / YD01: a Returns (Yields) section where the function returns (yields) something.

A class's constructor parameters may be documented under Parameters or, for result containers the library
builds (named tuples, dataclasses), under Attributes.
"""

from __future__ import annotations

import importlib
import inspect
import os
import pkgutil

import pytest
from numpydoc.docscrape import NumpyDocString
from numpydoc.validate import validate

import fgkin
import fgkin_robots

os.environ.setdefault("MPLBACKEND", "Agg")
CHECKS = ("GL08", "SS01", "PR01", "PR02", "PR04", "RT01", "YD01")

# Deliberate exclusions: name -> reason.
EXCLUDED = {
}

# The docstring pass still to do (each of these fails at least one check today). This list may only
# shrink: the test below fails when an entry passes, so that it is removed.
# The numba kernels of fgkin.kernels and fgkin_robots.mtrnn.kernels take a dozen to thirty flat arrays each,
# described in their docstrings' prose but without a Parameters section; both modules were being rewritten
# (signatures included) on other branches when this list was made, so their sections wait for that merge.
NOT_YET: set[str] = {
    "fgkin.kernels.bp_batch", "fgkin.kernels.bp_serial", "fgkin.kernels.bp_single", "fgkin.kernels.factor_belief",
    "fgkin.kernels.factor_energy", "fgkin.kernels.factor_to_var", "fgkin.kernels.flood_parallel",
    "fgkin.kernels.var_to_factor", "fgkin_robots.mtrnn.kernels.backward", "fgkin_robots.mtrnn.kernels.forward",
}


def _public_modules() -> list[str]:
    out = []
    for pkg in (fgkin, fgkin_robots):
        out.append(pkg.__name__)
        for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + "."):
            if not any(part.startswith("_") for part in m.name.split(".")):
                out.append(m.name)
    return out


def _is_kernel(obj) -> bool:
    return inspect.isfunction(getattr(obj, "py_func", None))


def public_api() -> dict[str, object]:
    """Dotted name (where the object is defined) -> function, numba kernel, class or method."""
    seen: dict[str, object] = {}
    for name in _public_modules():
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:          # an optional dependency (mujoco, torch, dask, ...)
            if e.name and e.name.split(".")[0] in ("fgkin", "fgkin_robots"):
                raise
            continue
        if name in ("fgkin", "fgkin_robots"):
            objs = [getattr(mod, n) for n in mod.__all__]
        else:
            objs = [o for n, o in vars(mod).items() if not n.startswith("_")
                    and (inspect.isfunction(o) or inspect.isclass(o) or _is_kernel(o))
                    and getattr(getattr(o, "py_func", o), "__module__", None) == name]
        for o in objs:
            if _is_kernel(o):                      # a numba dispatcher: the Python function it compiles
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


def problems(name: str, obj) -> list[str]:
    """The failed checks of one object, as ``CODE: message`` strings."""
    errors = [(c, m) for c, m in validate(name)["errors"] if c in CHECKS]
    if inspect.isclass(obj) and any(c == "PR01" for c, _ in errors):
        attrs = {a.name.split(":")[0].strip() for a in NumpyDocString(inspect.getdoc(obj) or "")["Attributes"]}
        documented = {p.strip() for a in attrs for p in a.split(",")}
        errors = [(c, m) for c, m in errors if not (c == "PR01" and all(
            p.strip("*'\" ") in documented for p in m[m.index("{") + 1:m.rindex("}")].split(",")))]
    return [f"{c}: {m}" for c, m in errors]


API = public_api()


def test_the_api_is_enumerated():
    assert "fgkin.graph.FactorGraph.add_factor" in API and "fgkin_robots.models.ArmIK.fit" in API
    assert "fgkin.persist.SaveLoadMixin.save" in API
    assert not set(EXCLUDED) - set(API), "exclusions that are no longer public"
    assert not NOT_YET - set(API), "NOT_YET entries that are no longer public"


@pytest.mark.parametrize("name", [n for n in API if n not in EXCLUDED])
def test_numpydoc(name):
    found = problems(name, API[name])
    if name in NOT_YET:
        assert found, f"{name} passes now: remove it from NOT_YET"
        pytest.xfail("; ".join(found))
    assert not found, "\n".join(found)


if __name__ == "__main__":      # report: python tests/test_docstrings.py [-v]
    import sys

    bad = {n: problems(n, o) for n, o in API.items() if n not in EXCLUDED}
    bad = {n: p for n, p in bad.items() if p}
    with_params = sum(bool(NumpyDocString(inspect.getdoc(o) or "")["Parameters"]) for o in API.values())
    for n, p in bad.items():
        if "-v" in sys.argv:
            print(n, "|", "; ".join(p))
    print(f"{len(API)} public callables, {len(API) - len(bad)} pass, {len(bad)} fail; "
          f"{with_params} with a Parameters section")
