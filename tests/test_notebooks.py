"""Every tutorial (a jupytext percent script ``notebooks/NN_name.py``) runs top to bottom as a notebook,
shows at least one figure, and prints no warning.

The executed notebooks are written to ``build/notebooks/NN_name.ipynb`` (override with ``FGKIN_NB_OUT``),
where the documentation build picks them up to render the tutorials with their outputs.
"""

import os
from pathlib import Path

import pytest

jupytext = pytest.importorskip("jupytext")
nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("[0-9]*.py"))
OUT_DIR = Path(os.environ.get("FGKIN_NB_OUT", ROOT / "build" / "notebooks"))


def kernel_env():
    """The kernel's environment: this test's (so that PYTHONPATH picks the same fgkin), with matplotlib's
    inline backend. The notebooks set no backend themselves; the backend is chosen here, in the harness:
    the inline one, since under Agg a kernel displays no figure at all (plain-Python runs of the scripts
    use ``MPLBACKEND=Agg python notebooks/NN_name.py``)."""
    env = dict(os.environ)
    env["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def test_there_are_notebooks():
    assert NOTEBOOKS
    assert not list(NB_DIR.glob("*.ipynb")), "notebook sources are the .py scripts; .ipynb files are not committed"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_source_sets_no_backend(path):
    text = path.read_text(encoding="utf-8")
    assert "matplotlib.use(" not in text and "MPLBACKEND" not in text
    assert "# %%" in text


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes_and_shows_figures(path):
    nb = jupytext.read(path)
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NB_DIR)}})
    client.execute(env=kernel_env())
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    errors = [o for o in outputs if o.output_type == "error"]
    assert not errors, errors[0].get("evalue")
    images = [o for o in outputs if o.output_type in ("display_data", "execute_result") and "image/png" in o.data]
    assert images, f"{path.name} shows no figure"
    warned = [o.text for o in outputs if o.output_type == "stream" and o.name == "stderr" and "Warning" in o.text]
    assert not warned, f"{path.name} printed a warning: {warned[0][:300]}"
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    tmp = OUT_DIR / f".{path.stem}.ipynb.tmp"
    nbformat.write(nb, tmp)
    os.replace(tmp, OUT_DIR / f"{path.stem}.ipynb")
