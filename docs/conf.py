"""Sphinx configuration of the fgkin documentation.

Build (warnings are errors), from the repository root::

    python -m pip install -e ".[docs]"
    python -m sphinx -W --keep-going -b html docs docs/_build/html

The API reference is generated from the docstrings of every module of ``fgkin`` and ``fgkin_robots``
(autosummary, recursive: new modules appear without editing these files). Optional dependencies some
modules import (mujoco, torch, dask, pgmpy, ...) are mocked, so the build needs none of them.

The tutorials are the jupytext scripts ``notebooks/NN_name.py``. The docs build executes nothing: it
renders the executed notebooks that ``tests/test_notebooks.py`` writes to ``build/notebooks`` (or
``$FGKIN_NB_OUT``) when they are newer than their script, and otherwise the script without outputs.
The gallery shows the figures ``fgkin-bench`` wrote to ``build/bench`` (or ``$FGKIN_BENCH_OUT``), e.g.
``python -m fgkin_robots.bench --quick --out build/bench``.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")      # importing modules that plot must not need a display

import fgkin  # noqa: E402

project = "fgkin"
author = "the fgkin contributors"
copyright = "2026, the fgkin contributors"
release = version = fgkin.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "myst_nb",
]
exclude_patterns = ["_build", "**.ipynb_checkpoints"]
templates_path = ["_templates"]
html_theme = "alabaster"
html_static_path: list[str] = []

autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_typehints = "none"            # types are in the numpydoc sections; signatures stay readable
autodoc_mock_imports = ["mujoco", "torch", "dask", "distributed", "pgmpy", "pyAgrum", "pgmax", "jax", "jaxlib",
                        "tensorflow"]
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()
numpydoc_xref_param_type = False

nb_execution_mode = "off"
nb_merge_streams = True
myst_enable_extensions = ["dollarmath"]
suppress_warnings = ["mystnb.unknown_mime_type"]   # progress-bar widgets render as their text form

GENERATED = DOCS / "_generated"


def _tutorials():
    """One .ipynb per notebooks/NN_name.py: the executed one from the tests if it is up to date, else the
    script converted without outputs."""
    import jupytext
    import nbformat

    out = GENERATED / "tutorials"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    executed = Path(os.environ.get("FGKIN_NB_OUT", ROOT / "build" / "notebooks"))
    for src in sorted((ROOT / "notebooks").glob("[0-9]*.py")):
        done = executed / f"{src.stem}.ipynb"
        if done.exists() and done.stat().st_mtime >= src.stat().st_mtime:
            shutil.copyfile(done, out / done.name)
        else:
            nb = jupytext.read(src)
            # a script without a jupytext header has no language: name it, so that its cells are highlighted
            nb.metadata.setdefault("kernelspec", {"display_name": "Python 3", "language": "python", "name": "python3"})
            nb.metadata.setdefault("language_info", {"name": "python"})
            nb.cells.insert(1, nbformat.v4.new_markdown_cell(
                "*(Shown without outputs: run `python -m pytest tests/test_notebooks.py` before building the "
                "documentation to include them.)*"))
            nbformat.write(nb, out / f"{src.stem}.ipynb")


GALLERY_CAPTIONS = {
    "omnibot_ik_m1.png": "Omnibot IK, wheel 1: learned vs true commands (the paper's Figs. 9b, 9c).",
    "arm_ik_theta1.png": "Arm IK, theta1, decoupled and full models (Fig. 14a).",
    "arm_ik_refined_theta2.png": "Arm IK, theta2, refined on the learned forward model.",
    "arm_markov_theta1.png": "Arm IK by the Markov chain and Algorithm 1, theta1 (Fig. 14b).",
    "rectangle.png": "Following a rectangle with the Markov-chain IK (Fig. 15a).",
}


def _gallery():
    bench = Path(os.environ.get("FGKIN_BENCH_OUT", ROOT / "build" / "bench"))
    img = GENERATED / "gallery"
    shutil.rmtree(img, ignore_errors=True)
    img.mkdir(parents=True)
    pngs = sorted(bench.rglob("*.png")) if bench.is_dir() else []
    lines = ["# Gallery of benchmark figures", ""]
    if not pngs:
        lines += ["No benchmark figures were found when this site was built. Run",
                  "`python -m fgkin_robots.bench --quick --out build/bench` (or any benchmark that writes PNG",
                  "figures there) and rebuild.", ""]
    else:
        where = bench.relative_to(ROOT) if bench.is_relative_to(ROOT) else bench
        lines += [f"Figures written by the benchmarks to `{where}` (reproduce with",
                  "`python -m fgkin_robots.bench --quick --out build/bench`).", ""]
    for p in pngs:
        name = "_".join(p.relative_to(bench).parts)
        shutil.copyfile(p, img / name)
        caption = GALLERY_CAPTIONS.get(p.name, p.stem.replace("_", " "))
        lines += [f"## {p.stem}", "", f"```{{figure}} gallery/{name}", ":width: 90%", "", caption, "```", ""]
    (GENERATED / "gallery.md").write_text("\n".join(lines), encoding="utf-8")


_tutorials()
_gallery()


# Known docstring problems in modules whose full docstring pass is still to come: (object, message) pairs
# whose warnings are let through; every other warning fails the build. Remove an entry once it is fixed.
KNOWN_WARNINGS = [
    # re-exported from fgkin_robots, documented in both places
    ("fgkin_robots._estimator.OutOfRangeWarning", "duplicate object description"),
]


def _skip_foreign(app, what, name, obj, skip, options):
    """Members that scikit-learn adds to its estimators (set_*_request, ...) are sklearn's to document."""
    module = getattr(obj, "__module__", None) or ""
    if module.split(".")[0] == "sklearn":
        return True
    return None


class _KnownWarnings:
    def filter(self, record):
        text = f"{getattr(record, 'location', '')} {record.getMessage()}"
        return not any(obj in text and msg in text for obj, msg in KNOWN_WARNINGS)


def _check_api_listed(app, env):
    """Every public callable (``tests/api_listing.py``, the list the docstring test checks) must appear in
    the API reference: a warning (an error under -W) names each one that does not."""
    import importlib.util

    from sphinx.util import logging as sphinx_logging

    spec = importlib.util.spec_from_file_location("_fgkin_api_listing", ROOT / "tests" / "api_listing.py")
    listing = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(listing)
    documented = set(env.get_domain("py").objects)
    for module in listing.public_modules():      # a re-exported function is documented under its exporter
        mod = sys.modules.get(module)
        for short in getattr(mod, "__all__", ()):
            obj = getattr(getattr(mod, short, None), "py_func", getattr(mod, short, None))
            if f"{module}.{short}" in documented and hasattr(obj, "__qualname__"):
                documented.add(f"{obj.__module__}.{obj.__qualname__}")
    missing = [name for name in listing.public_api() if name not in documented]
    if missing:
        sphinx_logging.getLogger(__name__).warning(
            "%d public callables are not in the API reference: %s", len(missing), ", ".join(missing))


def setup(app):
    import logging

    app.connect("autodoc-skip-member", _skip_foreign)
    app.connect("env-check-consistency", _check_api_listed)
    for handler in logging.getLogger("sphinx").handlers:
        handler.filters.insert(0, _KnownWarnings())
