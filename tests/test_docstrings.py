"""Every public callable of fgkin and fgkin_robots has a numpydoc docstring that matches its signature.

The public API is :func:`tests.api_listing.public_api`: what the packages export (``__all__``), the
``__all__`` of every public submodule (or the public names it defines, without one), numba kernels included,
and the public methods of each public class; the same list ``docs/conf.py`` checks the API reference against.
Each is checked with :func:`numpydoc.validate.validate` for:

- GL08: a docstring; SS01: a one-line summary;
- PR01 / PR02: every signature parameter documented, none documented that the signature lacks
  (``*args`` / ``**kwargs`` included); PR04: every documented parameter has a type;
- RT01 / YD01: a Returns (Yields) section where the function returns (yields) something;
- EX01: an Examples section, for every function and class the packages export (the ``__all__`` of
  ``fgkin``, ``fgkin_robots`` and ``fgkin_robots.sequences``); the examples run in tests/test_doctests.py.

A class's constructor parameters may be documented under Parameters or, for result containers the library
builds (named tuples, dataclasses), under Attributes.
"""

from __future__ import annotations

import inspect
import os

import pytest
from numpydoc.docscrape import NumpyDocString
from numpydoc.validate import validate

import fgkin
import fgkin_robots
import fgkin_robots.sequences
from tests.api_listing import public_api

os.environ.setdefault("MPLBACKEND", "Agg")
CHECKS = ("GL08", "SS01", "PR01", "PR02", "PR04", "RT01", "YD01")

# Deliberate exclusions, name -> reason (none at present: every public callable is checked).
EXCLUDED: dict[str, str] = {}

# The docstring pass still to do (each of these fails at least one check today). This list may only
# shrink: the test below fails when an entry passes, so that it is removed. Empty: every public callable passes.
NOT_YET: set[str] = set()

# Exported functions and classes that may go without an Examples section, name -> reason (none at
# present). The test below fails when an entry has examples after all, so that it is removed.
NO_EXAMPLES: dict[str, str] = {}
EXPORTING = (fgkin, fgkin_robots, fgkin_robots.sequences)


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


def exported() -> list[str]:
    """Dotted names of the functions and classes in the ``__all__`` of the exporting packages."""
    names = []
    for module in EXPORTING:
        for n in module.__all__:
            obj = getattr(module, n)
            if inspect.isclass(obj) or callable(obj):
                names.append(f"{module.__name__}.{n}")
    return names


EXPORTED = exported()


def test_exports_are_enumerated():
    assert {"fgkin.read_fg", "fgkin.FgkinError", "fgkin_robots.MarkovChainIK",
            "fgkin_robots.sequences.load_dataset"} <= set(EXPORTED)
    assert not set(NO_EXAMPLES) - set(EXPORTED), "NO_EXAMPLES entries that are no longer exported"


@pytest.mark.parametrize("name", EXPORTED)
def test_examples_section(name):
    missing = any(code == "EX01" for code, _ in validate(name)["errors"])
    if name in NO_EXAMPLES:
        assert missing, f"{name} has an Examples section now: remove it from NO_EXAMPLES"
        pytest.skip(NO_EXAMPLES[name])
    assert not missing, f"{name} has no Examples section (numpydoc EX01)"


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
