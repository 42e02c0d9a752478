import numpy as np
import pytest

import fgkin
from fgkin import FileFormatError
from fgkin.cli import main

GOOD_FG = """2

1
0
2
2
0 0.3
1 0.7

2
0 1
2 3
6
0 1
1 2
2 3
3 4
4 5
5 6
"""


def test_fg_column_major_convention(tmp_path):
    p = tmp_path / "g.fg"
    p.write_text(GOOD_FG)
    g = fgkin.read_fg(p)
    # first variable changes fastest: entry index = x0 + 2*x1
    np.testing.assert_array_equal(g.factors[1].values, [[1, 3, 5], [2, 4, 6]])
    assert g.variables["1"].cardinality == 3


@pytest.mark.parametrize("text,line,msg", [
    (GOOD_FG.replace("0 1\n2 3", "0 1\n2 2"), 13, "number of entries of factor 1 must be in 0..4, got 6"),
    (GOOD_FG.replace("0 1\n2 3", "0 1\n3 3"), 12, "variable 0 has cardinality 3, but 2"),
    (GOOD_FG.replace("5 6\n", ""), 18, "file ends early"),
    (GOOD_FG.replace("1 0.7", "1 abc"), 8, "expected an entry value of factor 0"),
    (GOOD_FG.replace("0 0.3", "5 0.3"), 7, "entry index of factor 0 must be in 0..1"),
    (GOOD_FG.replace("0 1\n2 3", "0 0\n2 3"), 11, "lists a variable twice"),
    (GOOD_FG + "7\n", 20, "unexpected extra content"),
])
def test_malformed_fg_names_file_and_line(tmp_path, text, line, msg):
    p = tmp_path / "bad.fg"
    p.write_text(text)
    with pytest.raises(FileFormatError, match=msg) as ei:
        fgkin.read_fg(p)
    assert str(p) in str(ei.value) and ei.value.line == line


GOOD_UAI = "MARKOV\n2\n2 3\n2\n1 0\n2 0 1\n2\n0.4 0.6\n6\n1 2 3 4 5 6\n"


def test_uai_reader_c_order(tmp_path):
    p = tmp_path / "m.uai"
    p.write_text(GOOD_UAI)
    g = fgkin.read_uai(p)
    np.testing.assert_array_equal(g.factors[1].values, [[1, 2, 3], [4, 5, 6]])


@pytest.mark.parametrize("text,msg", [
    (GOOD_UAI.replace("MARKOV", "BAYESIAN"), "MARKOV or BAYES"),
    (GOOD_UAI.replace("6\n1 2 3 4 5 6", "5\n1 2 3 4 5"), "has 5 entries but its scope"),
    (GOOD_UAI.replace("2 0 1", "2 0 7"), "must be in 0..1"),
    (GOOD_UAI.replace("1 2 3 4 5 6", "1 2 3 4 5 nan"), "finite"),
    (GOOD_UAI.replace("1 2 3 4 5 6", "1 2 3"), "file ends early"),
])
def test_malformed_uai(tmp_path, text, msg):
    p = tmp_path / "bad.uai"
    p.write_text(text)
    with pytest.raises(FileFormatError, match=msg):
        fgkin.read_uai(p)


def test_uai_evidence(tmp_path):
    m = tmp_path / "m.uai"
    m.write_text(GOOD_UAI)
    g = fgkin.read_uai(m)
    e = tmp_path / "m.evid"
    e.write_text("1 1 2\n")
    assert fgkin.read_uai_evidence(e, g) == {"1": 2}
    e.write_text("1\n1 1 2\n")  # older multi-sample form, one sample
    assert fgkin.read_uai_evidence(e, g) == {"1": 2}
    e.write_text("1 1 3\n")
    with pytest.raises(FileFormatError, match="variable 1 has 3 states, observed state 3"):
        fgkin.read_uai_evidence(e, g)


def test_missing_file_is_a_format_error(tmp_path):
    with pytest.raises(FileFormatError, match="cannot read"):
        fgkin.read_fg(tmp_path / "nope.fg")


def test_cli_infer_tasks_against_brute_force(tmp_path, capsys):
    from .naive import map_state, marginals

    m = tmp_path / "m.uai"
    m.write_text(GOOD_UAI)
    e = tmp_path / "m.evid"
    e.write_text("1 1 2\n")
    g = fgkin.read_uai(m)
    ref, logz = marginals(g, {"1": 2})
    out = tmp_path / "r.MAR"
    assert main(["infer", str(m), "--evidence", str(e), "--task", "MAR", "--output", str(out)]) == 0
    toks = out.read_text().split()
    assert toks[0] == "MAR" and toks[1] == "2"
    np.testing.assert_allclose([float(t) for t in toks[3:5]], ref["0"], rtol=1e-5)
    capsys.readouterr()
    assert main(["infer", str(m), "--evidence", str(e), "--task", "PR", "--method", "exact"]) == 0
    pr = float(capsys.readouterr().out.split()[1])
    assert abs(pr - logz / np.log(10)) < 1e-6
    assert main(["infer", str(m), "--task", "MAP"]) == 0
    best, _, _ = map_state(g)
    assert capsys.readouterr().out.split()[1:] == ["2", str(best["0"]), str(best["1"])]


def test_cli_reports_errors(tmp_path, capsys):
    p = tmp_path / "bad.fg"
    p.write_text("1\n\n1\n0\n")
    assert main(["infer", str(p)]) == 2
    err = capsys.readouterr().err
    assert "bad.fg, line 4" in err and "file ends early" in err
    assert main(["infer", str(tmp_path / "model.txt")]) == 2
    assert "unknown model format" in capsys.readouterr().err


def test_write_fg_needs_integer_names(tmp_path):
    g = fgkin.FactorGraph()
    g.add_variable("speed", 2)
    with pytest.raises(fgkin.ModelError, match="'speed'.*integer"):
        fgkin.write_fg(g, tmp_path / "x.fg")


def test_mar_result_round_trip_and_errors(tmp_path):
    m = tmp_path / "m.uai"
    m.write_text(GOOD_UAI)
    g = fgkin.read_uai(m)
    res = fgkin.infer(g, method="exact")
    out = tmp_path / "r.MAR"
    fgkin.write_uai_result(out, "MAR", res, g)
    back = fgkin.read_uai_marginals(out)
    assert [b.size for b in back] == [2, 3]
    for i, b in enumerate(back):
        np.testing.assert_allclose(b, res.marginals[str(i)], rtol=1e-5)  # 6 significant digits written
    out.write_text("MAR\n2 2 0.5 0.5 3 0.1\n")
    with pytest.raises(FileFormatError, match="file ends early: expected a probability of variable 1"):
        fgkin.read_uai_marginals(out)
    out.write_text("PR\n1.0\n")
    with pytest.raises(FileFormatError, match="line 1: expected 'MAR', got 'PR'"):
        fgkin.read_uai_marginals(out)
