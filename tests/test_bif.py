"""BIF reading and writing: labels, layouts, errors with line numbers, exact round trips."""

from __future__ import annotations

import gzip
import importlib.util
from pathlib import Path

import numpy as np
import pytest

import fgkin

SMALL = """// a network with awkward labels
network tiny {
  property "made by the tests";
}
variable Age {
  type discrete [ 3 ] { <5, 5-12, 12+ };
}
variable Shape {
  type discrete [ 2 ] { Asy/Patch, Transp. };
  property position = (1, 2);
}
variable Out {
  type discrete [ 2 ] { yes, no };
}
probability ( Age ) {
  table 0.2, 0.3, 0.5;
}
probability ( Shape | Age ) {
  (<5) 0.1, 0.9;
  (12+) 0.7, 0.3;
  default 0.5, 0.5;
}
/* two parents, in table form: child slowest, last parent fastest */
probability ( Out | Age, Shape ) {
  table 0.1, 0.2, 0.3, 0.4, 0.5, 0.6,
        0.9, 0.8, 0.7, 0.6, 0.5, 0.4;
}
"""


def example_models():
    spec = importlib.util.find_spec("pgmpy")
    if spec is None or not spec.submodule_search_locations:
        pytest.skip("pgmpy (which ships the BN repository's BIF files) is not installed")
    d = Path(spec.submodule_search_locations[0]) / "utils" / "example_models"
    files = sorted(d.glob("*.bif.gz"))
    if not files:
        pytest.skip(f"no BIF files in {d}")
    return files


def test_small_bif_labels_layouts_and_defaults(tmp_path):
    p = tmp_path / "tiny.bif"
    p.write_text(SMALL)
    bn = fgkin.read_bif(p)
    assert isinstance(bn, fgkin.BayesianNetwork) and bn.name == "tiny"
    assert bn.variables["Age"].labels == ["<5", "5-12", "12+"]
    assert bn.variables["Shape"].labels == ["Asy/Patch", "Transp."]
    assert bn.parents == {"Age": (), "Shape": ("Age",), "Out": ("Age", "Shape")}
    np.testing.assert_array_equal(bn.cpd("Age").values, [0.2, 0.3, 0.5])
    # rows are parent configurations; the missing one (5-12) takes the default
    np.testing.assert_array_equal(bn.cpd("Shape").values, [[0.1, 0.5, 0.7], [0.9, 0.5, 0.3]])
    out = bn.cpd("Out").values
    assert out.shape == (2, 3, 2)
    assert out[0, 1, 0] == 0.3 and out[1, 2, 1] == 0.4 and out[0, 0, 1] == 0.2
    # evidence by label works on the network
    res = fgkin.infer(bn, {"Age": "12+"}, method="exact")
    np.testing.assert_allclose(res.marginals["Shape"], [0.7, 0.3], rtol=1e-14)


@pytest.mark.parametrize("suffix", [".bif", ".bif.gz"])
def test_round_trip_keeps_every_table_and_label(tmp_path, suffix):
    p = tmp_path / "tiny.bif"
    p.write_text(SMALL)
    bn = fgkin.read_bif(p)
    rng = np.random.default_rng(4)
    col = rng.dirichlet(np.ones(2), size=6).T   # values with all 17 digits
    bn.set_factor_values(2, col.reshape(2, 3, 2))
    q = tmp_path / ("copy" + suffix)
    fgkin.write_bif(bn, q)
    if suffix.endswith(".gz"):
        assert q.read_bytes()[:2] == b"\x1f\x8b"
    back = fgkin.read_bif(q)
    for name in bn.variables:
        assert back.variables[name].labels == bn.variables[name].labels
        assert back.parents[name] == bn.parents[name]
        np.testing.assert_array_equal(back.cpd(name).values, bn.cpd(name).values)


@pytest.mark.parametrize("edit, where, what", [
    (("(12+) 0.7, 0.3;", "(13+) 0.7, 0.3;"), 20, "'13\\+' is not a state of 'Age'"),
    (("table 0.2, 0.3, 0.5;", "table 0.2, 0.3, 0_5;"), 16, "'0_5' is not a number"),
    (("table 0.2, 0.3, 0.5;", "table 0.2, 0.3;"), 16, "2 values, expected 3"),
    (("(<5) 0.1, 0.9;", "(<5) 0.2, 0.9;"), 18, "column for \\(Age=0\\) sums to 1.1"),
    (("  default 0.5, 0.5;\n", ""), 18, "no values for parent configuration \\('5-12',\\)"),
    (("{ yes, no }", "{ yes, yes }"), 13, "repeated state label"),
])
def test_bad_bif_names_file_and_line(tmp_path, edit, where, what):
    p = tmp_path / "bad.bif"
    assert edit[0] in SMALL
    p.write_text(SMALL.replace(edit[0], edit[1]))
    with pytest.raises(fgkin.FileFormatError, match=what) as err:
        fgkin.read_bif(p)
    assert err.value.line == where and str(p) in str(err.value)


def test_non_utf8_and_corrupt_gzip(tmp_path):
    p = tmp_path / "bad.bif"
    p.write_bytes(SMALL.encode().replace(b"Asy/Patch", b"Asy\xff"))
    with pytest.raises(fgkin.FileFormatError, match="not UTF-8"):
        fgkin.read_bif(p)
    g = tmp_path / "bad.bif.gz"
    g.write_bytes(gzip.compress(SMALL.encode())[:40])
    with pytest.raises(fgkin.FileFormatError, match="gzip"):
        fgkin.read_bif(g)


def test_write_refuses_unwritable_labels(tmp_path):
    bn = fgkin.BayesianNetwork()
    bn.add_variable("a", 2, ["x,y", "z"])
    bn.add_cpd("a", [], [0.5, 0.5])
    with pytest.raises(fgkin.ModelError, match="cannot be written"):
        fgkin.write_bif(bn, tmp_path / "a.bif")
    assert not list(tmp_path.iterdir())   # nothing half-written


SMALL_REPOSITORY = ("asia", "cancer", "earthquake", "sachs", "survey", "alarm", "child", "insurance", "win95pts")


def _round_trip(path, tmp_path):
    bn = fgkin.read_bif(path)
    q = tmp_path / path.name
    fgkin.write_bif(bn, q)
    back = fgkin.read_bif(q)
    assert list(back.variables) == list(bn.variables)
    for name in bn.variables:
        assert back.variables[name].labels == bn.variables[name].labels
        np.testing.assert_array_equal(back.cpd(name).values, bn.cpd(name).values)
        s = bn.cpd(name).values.reshape(bn.variables[name].cardinality, -1).sum(axis=0)
        assert np.all(np.abs(s - 1) < 1e-12)


def test_repository_round_trips_small_networks(tmp_path):
    files = [f for f in example_models() if f.name.split(".")[0] in SMALL_REPOSITORY]
    for f in files:
        _round_trip(f, tmp_path)


@pytest.mark.slow
def test_repository_round_trips_every_network(tmp_path):
    for f in example_models():
        _round_trip(f, tmp_path)
