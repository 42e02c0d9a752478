"""The examples in the docstrings of every fgkin / fgkin_robots module run as doctests.

A module whose optional dependency is missing (mujoco, torch, dask, pgmpy, ...) is skipped.
"""

import doctest
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MODULES = sorted(
    ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
    for pkg in ("fgkin", "fgkin_robots") for p in (ROOT / pkg).rglob("*.py")
    if p.name != "__main__.py"
)
# Examples known to be wrong, owned by another module's author (remove the entry once fixed).
KNOWN: dict[str, str] = {}
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def test_modules_found():
    assert "fgkin.persist" in MODULES and "fgkin_robots.models" in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name, tmp_path, monkeypatch):
    if name in KNOWN:
        pytest.xfail(KNOWN[name])
    try:
        module = importlib.import_module(name)
    except ModuleNotFoundError as e:
        if e.name and e.name.split(".")[0] in ("fgkin", "fgkin_robots"):
            raise
        pytest.skip(f"optional dependency {e.name} is not installed")
    monkeypatch.chdir(tmp_path)                 # examples that write files write them here
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    for test in finder.find(module, name):
        runner.run(test)
    result = runner.summarize(verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} docstring examples in {name} failed (see stdout)"
