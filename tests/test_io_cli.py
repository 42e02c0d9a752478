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


# ----------------------------------------------------------------------------- issue 13: hardened readers
GOOD_EM = "1\n\n1\nCondProbEstimation [target_dim=2,total_dim=6,pseudo_count=1]\n1\n1 0 1\n"
GOOD_TAB = "0\t1\n\n0\t1\n1\t0\n"
GOOD_MAR = "MAR\n2 2 0.4 0.6 3 0.2 0.3 0.5\n"


def _reader(kind, p):
    g = fgkin.read_fg(_write(p.parent / "model.fg", GOOD_FG))
    return {"fg": lambda: fgkin.read_fg(p), "uai": lambda: fgkin.read_uai(p),
            "evid": lambda: fgkin.read_uai_evidence(p, g), "em": lambda: fgkin.read_em(p, g),
            "tab": lambda: fgkin.read_tab(p), "mar": lambda: fgkin.read_uai_marginals(p)}[kind]


def _write(p, data):
    (p.write_bytes if isinstance(data, bytes) else p.write_text)(data)
    return p


GOOD = {"fg": GOOD_FG, "uai": GOOD_UAI, "evid": "1\n\n1 1 2\n", "em": GOOD_EM, "tab": GOOD_TAB, "mar": GOOD_MAR}


@pytest.mark.parametrize("kind", list(GOOD))
def test_every_reader_reads_its_good_file(tmp_path, kind):
    p = _write(tmp_path / f"x.{kind}", GOOD[kind])
    _reader(kind, p)()


@pytest.mark.parametrize("kind", list(GOOD))
def test_non_utf8_byte_is_a_format_error_naming_the_line(tmp_path, kind):
    text = GOOD[kind].encode()
    lines = text.split(b"\n")
    lines[2] = lines[2] + b"\xff\xfe"          # invalid UTF-8 on line 3
    p = _write(tmp_path / f"x.{kind}", b"\n".join(lines))
    with pytest.raises(FileFormatError, match="line 3: byte 0xff is not UTF-8") as ei:
        _reader(kind, p)()
    assert ei.value.line == 3


def test_non_utf8_inside_a_fg_comment(tmp_path):
    p = _write(tmp_path / "c.fg", b"# caf\xe9\n" + GOOD_FG.encode())
    with pytest.raises(FileFormatError, match="line 1: byte 0xe9 is not UTF-8"):
        fgkin.read_fg(p)
    _write(p, "# café, in UTF-8\n" + GOOD_FG)      # a UTF-8 comment is fine
    assert len(fgkin.read_fg(p).factors) == 2


@pytest.mark.parametrize("kind,old,new", [
    ("fg", "1 0.7", "1 1_0.5"), ("fg", "1 0.7", "1 \u0661.5"), ("fg", "1 0.7", "1 infinity"),
    ("fg", "0 1\n2 3", "0 1\n2 \u0663"), ("uai", "0.4 0.6", "0.4 1_0.5"), ("uai", "2\n2 3", "2\n2 \uff13"),
    ("evid", "1 1 2", "1 1 \u0662"), ("mar", "0.4 0.6", "0.4 1_0.6"),
    ("tab", "1\t0\n", "1\t\u0660\n"), ("tab", "0\t1\n\n", "0\t\u0661\n\n"), ("em", "1 0 1\n", "1 0 \u0661\n"),
    ("em", "pseudo_count=1", "pseudo_count=1_0"), ("em", "\n1\n1 0 1", "\n\u0661\n1 0 1"),
])
def test_numbers_are_parsed_strictly(tmp_path, kind, old, new):
    """float()/int() accept '1_0.5', 'infinity' and non-ASCII digits; the file formats do not."""
    assert old in GOOD[kind]
    p = _write(tmp_path / f"x.{kind}", GOOD[kind].replace(old, new, 1))
    with pytest.raises(FileFormatError, match=r"ASCII|decimal number|not a state index|expected|finite non-negative"):
        _reader(kind, p)()


@pytest.mark.parametrize("text,line", [
    ("1\n\n2\n0 1\n4294967296 4294967296\n0\n", 5),        # 2^64 cells: no longer a 0-cell table
    ("1\n\n1\n0\n9223372036854775808\n0\n", 5),            # 2^63 states
    ("1\n\n1\n0\n10000000000\n0\n", 5),                   # 10^10 states (74.5 GiB)
    ("1\n\n2\n0 1\n16384 16384\n0\n", 5),                  # 2^28 cells declared in a tiny file
])
def test_fg_huge_declared_tables_are_refused_before_allocating(tmp_path, text, line):
    import tracemalloc

    p = _write(tmp_path / "huge.fg", text)
    tracemalloc.start()
    try:
        with pytest.raises(FileFormatError, match="exceeds the limit of 67,108,864 cells") as ei:
            fgkin.read_fg(p)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert ei.value.line == line
    assert peak < 10 * 2**20            # nothing near the declared size was allocated


@pytest.mark.parametrize("text,msg", [
    ("MARKOV\n1\n1000000000\n0\n", "variable 0 declares 1,000,000,000 cells"),   # a variable no function uses
    ("MARKOV\n2\n4294967296 4294967296\n1\n2 0 1\n1\n1\n", "variable 0 declares"),
    ("MARKOV\n3\n4096 4096 16\n1\n3 0 1 2\n1\n1\n", "function 0 .scope .0, 1, 2.. declares 268,435,456"),
    ("MARKOV\n1\n18446744073709551617\n0\n", "variable 0 declares"),
])
def test_uai_huge_declarations_are_refused(tmp_path, text, msg):
    p = _write(tmp_path / "huge.uai", text)
    with pytest.raises(FileFormatError, match=msg):
        fgkin.read_uai(p)


def test_max_cells_is_overridable(tmp_path):
    p = _write(tmp_path / "m.uai", GOOD_UAI)          # 2 + 3 states, 2 + 6 cells: 13 in all
    assert len(fgkin.read_uai(p, max_cells=13).factors) == 2
    with pytest.raises(FileFormatError, match="limit of 12 cells"):
        fgkin.read_uai(p, max_cells=12)
    q = _write(tmp_path / "m.fg", GOOD_FG)            # tables 2 + 6, variables 2 + 3
    assert len(fgkin.read_fg(q, max_cells=13).factors) == 2
    with pytest.raises(FileFormatError, match="pass max_cells= to read a larger model"):
        fgkin.read_fg(q, max_cells=10)
    assert fgkin.io.DEFAULT_MAX_CELLS == 2**26
    with pytest.raises(fgkin.ModelError, match="max_cells"):
        fgkin.read_fg(q, max_cells=0)


def test_uai_constant_functions_multiply_z(tmp_path):
    """Arity-0 functions (constants, as in the UAI 2014 PR set) are valid; each multiplies Z."""
    from .naive import marginals

    with_const = GOOD_UAI.replace("2\n1 0\n2 0 1\n2\n0.4 0.6\n6\n1 2 3 4 5 6\n",
                                  "4\n1 0\n0\n2 0 1\n0\n2\n0.4 0.6\n1\n2.5\n6\n1 2 3 4 5 6\n1\n0.125\n")
    p = _write(tmp_path / "c.uai", with_const)
    g = fgkin.read_uai(p)
    base = fgkin.read_uai(_write(tmp_path / "b.uai", GOOD_UAI))
    assert len(g.factors) == 4
    ref, logz_ref = marginals(base)                 # brute force over the model without the constants
    want = logz_ref + np.log(2.5) + np.log(0.125)
    _, logz_brute = marginals(g)                    # brute force over the file as read
    assert logz_brute == pytest.approx(want, abs=1e-12)
    for method in ("exact", "bp"):
        res = fgkin.infer(g, method=method)
        assert res.log_z == pytest.approx(want, abs=1e-10)
        for v in g.variables:
            np.testing.assert_allclose(res.marginals[v], ref[v], atol=1e-12)
    zero = _write(tmp_path / "z.uai", "MARKOV\n0\n1\n0\n1\n2.0\n")
    with pytest.raises(FileFormatError, match="constant, but the model has no variable"):
        fgkin.read_uai(zero)


def test_evidence_with_several_observations_and_samples(tmp_path):
    g = fgkin.read_uai(_write(tmp_path / "m.uai", GOOD_UAI))
    e = tmp_path / "m.evid"
    _write(e, "1\n2 0 1 1 0\n")                      # one sample (older layout) with two observations
    assert fgkin.read_uai_evidence(e, g) == {"0": 1, "1": 0}
    _write(e, "2 0 1 1 0\n")                         # the UAI 2014 layout
    assert fgkin.read_uai_evidence(e, g) == {"0": 1, "1": 0}
    _write(e, "3\n1 0 1\n2 0 0 1 2\n0\n")           # three samples: a batch, one row each
    df = fgkin.read_uai_evidence(e, g)
    assert list(df.columns) == ["0", "1"] and len(df) == 3
    assert df["0"].isna().tolist() == [False, False, True] and df["0"][:2].tolist() == [1, 0]
    assert df["1"].isna().tolist() == [True, False, True] and int(df["1"][1]) == 2
    _write(e, "2 0 1 0 0\n")                         # variable 0 in two states
    with pytest.raises(FileFormatError, match="contradictory evidence: variable 0 observed in state 1 and in state 0"):
        fgkin.read_uai_evidence(e, g)
    _write(e, "1\n2 0 1 0 0\n")
    with pytest.raises(FileFormatError, match="contradictory"):
        fgkin.read_uai_evidence(e, g)
    _write(e, "2 0 1\n")
    with pytest.raises(FileFormatError, match="expected 2 observations"):
        fgkin.read_uai_evidence(e, g)
    _write(e, "")
    assert fgkin.read_uai_evidence(e, g) == {}


def test_cli_answers_each_evidence_sample(tmp_path, capsys):
    from .naive import marginals

    m = _write(tmp_path / "m.uai", GOOD_UAI)
    e = _write(tmp_path / "m.evid", "2\n1 1 2\n1 0 0\n")
    g = fgkin.read_uai(m)
    assert main(["infer", str(m), "--evidence", str(e), "--task", "PR", "--method", "exact"]) == 0
    out = capsys.readouterr().out.split()
    assert out[0::2] == ["PR", "PR"]
    for got, ev in zip(out[1::2], [{"1": 2}, {"0": 0}]):
        assert float(got) == pytest.approx(marginals(g, ev)[1] / np.log(10), abs=1e-6)


# ----------------------------------------------------------------------------- issue 13: the command line
def _cli_error(capsys, argv):
    capsys.readouterr()
    assert main(argv) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fgkin"), cap.err
    assert "Traceback" not in cap.err
    return lines[0]


@pytest.mark.parametrize("extra,msg", [
    (["--damping", "1.5"], r"--damping must be in \[0, 1\)"),
    (["--damping", "nan"], "--damping must be finite"),
    (["--damping", "-0.1"], "--damping"),
    (["--max-iter", "-1"], "--max-iter must be >= 1"),
    (["--max-iter", "1.5"], "--max-iter must be an integer"),
    (["--tol", "x"], "--tol must be a number"),
    (["--tol", "-1"], "--tol must be >= 0"),
    (["--method", "foo"], "invalid choice: 'foo'"),
    (["--task", "XYZ"], "invalid choice"),
    (["--bogus"], "unrecognized arguments"),
    (["--evidence", "NOPE"], "cannot read"),
])
def test_cli_option_errors_are_one_line(tmp_path, capsys, extra, msg):
    m = _write(tmp_path / "m.uai", GOOD_UAI)
    extra = [str(tmp_path / x) if x == "NOPE" else x for x in extra]
    import re

    assert re.search(msg, _cli_error(capsys, ["infer", str(m)] + extra))


def test_cli_file_errors_are_one_line(tmp_path, capsys):
    m = _write(tmp_path / "m.uai", GOOD_UAI)
    assert "does not exist" in _cli_error(capsys, ["infer", str(m), "--output", str(tmp_path / "no" / "r.MAR")])
    assert "it is a folder" in _cli_error(capsys, ["infer", str(m), "--output", str(tmp_path)])
    assert "cannot read" in _cli_error(capsys, ["infer", str(tmp_path / "missing.uai")])
    assert "cannot read" in _cli_error(capsys, ["infer", str(_folder(tmp_path / "dir.fg"))])
    bad = _write(tmp_path / "b.uai", b"MARKOV\n\xff\n")
    assert "not UTF-8" in _cli_error(capsys, ["infer", str(bad)])
    assert "the following arguments are required" in _cli_error(capsys, [])
    assert "invalid choice" in _cli_error(capsys, ["frobnicate"])
    fg = _write(tmp_path / "m.fg", GOOD_FG)
    tab = _write(tmp_path / "d.tab", "0\t1\n\n")
    em = _write(tmp_path / "s.em", GOOD_EM)
    assert "no rows" in _cli_error(capsys, ["learn", str(fg), str(tab), str(em)])
    assert "does not exist" in _cli_error(capsys, ["learn", str(fg), str(tab), str(em), "--output",
                                                   str(tmp_path / "no" / "x.fg")])
    assert "--max-iter" in _cli_error(capsys, ["learn", str(fg), str(tab), str(em), "--max-iter", "0"])


def _folder(p):
    p.mkdir()
    return p


def test_cli_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"fgkin {fgkin.__version__}"


def _failing_open(real_open):
    """An ``open`` whose files opened for writing write half of what they are given, then fail (a full disk)."""
    import errno

    class Half:
        def __init__(self, f):
            self.f = f

        def write(self, s):
            self.f.write(s[: len(s) // 2])
            self.f.flush()
            raise OSError(errno.ENOSPC, "No space left on device")

        def __getattr__(self, k):
            return getattr(self.f, k)

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self.f.close()

    def fake(file, mode="r", *args, **kw):
        f = real_open(file, mode, *args, **kw)
        return Half(f) if "w" in mode else f
    return fake


@pytest.mark.parametrize("command", ["infer", "learn"])
def test_cli_output_failing_midway_keeps_the_old_file(tmp_path, capsys, monkeypatch, command):
    import builtins
    import io as _io

    m = _write(tmp_path / "m.fg", GOOD_FG)
    out = _write(tmp_path / "result.txt", "the old, good result\n")
    if command == "infer":
        argv = ["infer", str(m), "--output", str(out)]
    else:
        argv = ["learn", str(m), str(_write(tmp_path / "d.tab", GOOD_TAB)), str(_write(tmp_path / "s.em", GOOD_EM)),
                "--output", str(out)]
    # one good run first, so the numba kernels are compiled and cached before the full-disk fake (which
    # would also fail numba's cache writes on a cold cache) is installed
    warm = tmp_path / "warm.txt"
    assert main(argv[:-1] + [str(warm)]) == 0
    warm.unlink()
    capsys.readouterr()
    fake = _failing_open(_io.open)
    monkeypatch.setattr(_io, "open", fake)
    monkeypatch.setattr(builtins, "open", fake)
    line = _cli_error(capsys, argv)
    monkeypatch.undo()
    assert "No space left on device" in line and "result.txt" in line
    assert out.read_text() == "the old, good result\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["m.fg", "result.txt"] + (["d.tab", "s.em"] if command == "learn" else []))   # no temporary file left


def test_output_is_replaced_atomically_when_all_goes_well(tmp_path, capsys):
    m = _write(tmp_path / "m.uai", GOOD_UAI)
    out = _write(tmp_path / "r.PR", "old\n")
    out.chmod(0o640)
    assert main(["infer", str(m), "--task", "PR", "--method", "exact", "--output", str(out)]) == 0
    assert out.read_text().startswith("PR\n") and (out.stat().st_mode & 0o777) == 0o640
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
