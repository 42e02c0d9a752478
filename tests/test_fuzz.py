"""Fuzz: malformed files for every reader and the command line, and bad calls
to the public functions of the readers, variables and learners.

Every outcome must be a success or an :class:`fgkin.FgkinError` (the CLI: exit
status 0 or 2 with one line on stderr), never another exception. Mutations are
seeded (each case prints its seed), of the built-in good files below and, when
``../shared/data`` is there, of the shared libDAI and UAI files. The default
run keeps to a few seconds; ``-m slow`` runs many more cases.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

import fgkin
from fgkin import FgkinError
from fgkin.cli import main

from . import conftest
from .test_io_cli import GOOD_EM, GOOD_FG, GOOD_MAR, GOOD_TAB, GOOD_UAI

BUILTIN = {
    "fg": [GOOD_FG.encode()],
    "uai": [GOOD_UAI.encode(), b"BAYES\n3\n2 2 2\n3\n1 0\n2 0 1\n0\n2\n0.3 0.7\n4\n0.1 0.9 0.6 0.4\n1\n2.0\n"],
    "evid": [b"1 1 2\n", b"1\n2 0 1 1 0\n", b"2\n1 0 1\n1 1 0\n"],
    "em": [GOOD_EM.encode()],
    "tab": [GOOD_TAB.encode(), b"0\t1\n\n0\t\n\t1\n1\t0\n"],
    "mar": [GOOD_MAR.encode()],
}
SHARED_FILES = {
    "fg": ["libdai/2var.fg", "libdai/3var.fg", "libdai/hoi1.fg", "libdai/twofactors.fg", "libdai/testfast.fg"],
    "uai": ["uai2014/Grids_12.uai", "uai2014/Promedus_24.uai", "uai2014/CSP_12.uai"],
    "evid": ["uai2014/Pedigree_11.uai.evid", "uai2014/Promedus_24.uai.evid"],
    "em": ["libdai/2var.em", "libdai/hoi1_share_f0_f2.em", "libdai/hoi1_share_f0_f1_f2.em"],
    "tab": ["libdai/2var_data.tab", "libdai/hoi1_data.tab"],
    "mar": ["uai2014/Grids_12.uai.MAR", "uai2014/Promedus_24.uai.MAR"],
}
HUGE = [b"4294967296", b"9223372036854775808", b"18446744073709551617", b"1" + b"0" * 30, b"-1", b"0",
        b"1e999", b"nan", b"-0", b"1_0", "\u0663".encode(), b"99999999", b"65536"]
JUNK = [b"\xff", b"\xc3", b"\x00", b"#", b"[", b"]", b"=", b",", b"\t", b"\n", b"\r\n", b" ", b"MAR", b"PR",
        b"CondProbEstimation", b"\xef\xbb\xbf", "\u00e9".encode(), b"-", b".", b"e5", b"\x0b"]


def seeds(kind):
    out = list(BUILTIN[kind])
    base = conftest.SHARED / "data"
    for rel in SHARED_FILES[kind]:
        p = base / rel
        if p.is_file():
            out.append(p.read_bytes())
    return out


def _tokens(data):
    """(start, end) of whitespace-separated tokens."""
    spans, i, n = [], 0, len(data)
    while i < n:
        while i < n and data[i:i + 1].isspace():
            i += 1
        j = i
        while j < n and not data[j:j + 1].isspace():
            j += 1
        if j > i:
            spans.append((i, j))
        i = j
    return spans


def mutate(data: bytes, rng) -> bytes:
    """One to three random edits: byte flips, truncation, junk, huge numbers, non-UTF-8, line edits."""
    for _ in range(int(rng.integers(1, 4))):
        kind = int(rng.integers(0, 9))
        n = len(data)
        if kind == 0 and n:                                     # flip a byte
            i = int(rng.integers(0, n))
            data = data[:i] + bytes([int(rng.integers(0, 256))]) + data[i + 1:]
        elif kind == 1:                                         # truncate
            data = data[:int(rng.integers(0, n + 1))]
        elif kind == 2:                                         # insert junk
            i = int(rng.integers(0, n + 1))
            data = data[:i] + JUNK[int(rng.integers(0, len(JUNK)))] + data[i:]
        elif kind in (3, 4):                                    # a number becomes huge, negative, odd
            spans = _tokens(data)
            if spans:
                a, b = spans[int(rng.integers(0, len(spans)))]
                data = data[:a] + HUGE[int(rng.integers(0, len(HUGE)))] + data[b:]
        elif kind == 5:                                         # a non-UTF-8 byte
            i = int(rng.integers(0, n + 1))
            data = data[:i] + bytes([int(rng.integers(0x80, 0x100))]) + data[i:]
        elif kind in (6, 7):                                    # delete or duplicate a line
            lines = data.split(b"\n")
            i = int(rng.integers(0, len(lines)))
            lines[i:i + 1] = [] if kind == 6 else [lines[i], lines[i]]
            data = b"\n".join(lines)
        else:                                                   # swap two tokens
            spans = _tokens(data)
            if len(spans) >= 2:
                i, j = sorted(rng.choice(len(spans), 2, replace=False))
                (a, b), (c, d) = spans[i], spans[j]
                data = data[:a] + data[c:d] + data[b:c] + data[a:b] + data[d:]
    return data


def must_not_crash(call, what):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return call()
    except FgkinError:
        return None
    except Exception as exc:  # noqa: BLE001 - this is what the fuzz looks for
        pytest.fail(f"{what}: {type(exc).__name__}: {exc}")


def _run_reader(kind, path, graph):
    return {"fg": lambda: fgkin.read_fg(path, max_cells=10**6), "uai": lambda: fgkin.read_uai(path, max_cells=10**6),
            "evid": lambda: fgkin.read_uai_evidence(path, graph), "em": lambda: fgkin.read_em(path, graph),
            "tab": lambda: fgkin.read_tab(path), "mar": lambda: fgkin.read_uai_marginals(path)}[kind]()


def _graph_for(kind, tmp_path, data):
    """The model a file of this kind refers to (evidence: the UAI model; .em: the .fg)."""
    if kind == "evid":
        p = tmp_path / "ref.uai"
        big = b"Pedigree" in data or len(data) > 200
        if big and (conftest.SHARED / "data/uai2014/Pedigree_11.uai").is_file():
            return fgkin.read_uai(conftest.SHARED / "data/uai2014/Pedigree_11.uai")
        p.write_text(GOOD_UAI)
        return fgkin.read_uai(p)
    if kind == "em":
        hoi = conftest.SHARED / "data/libdai/hoi1.fg"
        if b"hoi" in data or (b"2 1 2 4" in data and hoi.is_file()):
            return fgkin.read_fg(hoi)
        p = tmp_path / "ref.fg"
        p.write_text(GOOD_FG)
        return fgkin.read_fg(p)
    return None


def _fuzz_readers(tmp_path, kind, n_cases, seed):
    rng = np.random.default_rng(seed)
    bases = seeds(kind)
    graphs = [_graph_for(kind, tmp_path, b) for b in bases]
    path = tmp_path / f"fuzz.{kind}"
    for case in range(n_cases):
        k = int(rng.integers(0, len(bases)))
        data = mutate(bases[k], rng)
        path.write_bytes(data)
        must_not_crash(lambda k=k: _run_reader(kind, path, graphs[k]), f"{kind} reader, seed {seed}, case {case}, "
                                                                   f"base {k}, bytes {data[:200]!r}")


@pytest.mark.parametrize("kind", list(BUILTIN))
def test_fuzz_readers(tmp_path, kind):
    _fuzz_readers(tmp_path, kind, 120, seed=1000 + list(BUILTIN).index(kind))


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(BUILTIN))
def test_fuzz_readers_long(tmp_path, kind):
    _fuzz_readers(tmp_path, kind, 3000, seed=2000 + list(BUILTIN).index(kind))


# ----------------------------------------------------------------------------- the command line
CLI_OPTIONS = [[], ["--task", "PR"], ["--task", "MAP"], ["--method", "exact"], ["--method", "exact", "--task", "MAP"],
               ["--damping", "0.5"], ["--max-iter", "5"], ["--damping", "1.5"], ["--max-iter", "0"], ["--tol", "nan"],
               ["--task", "pr"], ["--method", "x"]]


def _cli(argv, capsys, what):
    capsys.readouterr()
    rc = must_not_crash(lambda: main(argv), what)
    cap = capsys.readouterr()
    assert rc in (0, 2), f"{what}: exit status {rc}"
    if rc == 2:
        assert len(cap.err.strip().splitlines()) == 1 and "Traceback" not in cap.err, f"{what}: {cap.err}"


def _fuzz_cli(tmp_path, capsys, n_cases, seed):
    rng = np.random.default_rng(seed)
    out = tmp_path / "out.txt"
    for case in range(n_cases):
        what = f"CLI seed {seed} case {case}"
        if rng.random() < 0.6:
            kind = ["fg", "uai"][int(rng.integers(0, 2))]
            model = tmp_path / f"m.{kind}"
            model.write_bytes(mutate(BUILTIN[kind][int(rng.integers(0, len(BUILTIN[kind])))], rng))
            argv = ["infer", str(model), "--max-cells", "100000"] + CLI_OPTIONS[int(rng.integers(0, len(CLI_OPTIONS)))]
            if kind == "uai" and rng.random() < 0.5:
                ev = tmp_path / "e.evid"
                ev.write_bytes(mutate(BUILTIN["evid"][int(rng.integers(0, 3))], rng))
                argv += ["--evidence", str(ev)]
            if rng.random() < 0.3:
                argv += ["--output", str(out)]
        else:
            fg, tab, em = tmp_path / "m.fg", tmp_path / "d.tab", tmp_path / "s.em"
            fg.write_bytes(GOOD_FG.encode())
            tab.write_bytes(BUILTIN["tab"][int(rng.integers(0, 2))])
            em.write_bytes(GOOD_EM.encode())
            target = [fg, tab, em][int(rng.integers(0, 3))]
            target.write_bytes(mutate(target.read_bytes(), rng))
            argv = ["learn", str(fg), str(tab), str(em), "--max-cells", "100000"]
            argv += [[], ["--max-iter", "2"], ["--method", "bp"], ["--output", str(out)]][int(rng.integers(0, 4))]
        _cli(argv, capsys, f"{what}: {argv}")


def test_fuzz_cli(tmp_path, capsys):
    _fuzz_cli(tmp_path, capsys, 60, seed=7)


@pytest.mark.slow
def test_fuzz_cli_long(tmp_path, capsys):
    _fuzz_cli(tmp_path, capsys, 1500, seed=8)


# ----------------------------------------------------------------------------- bad calls
BAD = [None, np.nan, np.inf, -np.inf, -1, 0, 1, 2.5, True, "x", "", b"x", [], [[1.0]], {}, (), object(),
       np.array([np.nan]), np.array(["a", "b"]), 10**20, -(10**20), np.int64(3), 1e308, [1, 2, 3], {"a": 1},
       pd.DataFrame(), pd.DataFrame({"x": [1.0]})]


def _calls(rng, tmp_path):
    """(name, thunk) pairs of public calls with one or two arguments replaced by bad values."""
    x = fgkin.PopulationCode("x", 0.0, 1.0, 7)
    d = fgkin.Variable("d", 3)
    g = fgkin.FactorGraph([x, d])
    g.add_factor(["x", "d"], np.ones((7, 3)))
    data = pd.DataFrame({"x": [0.1, 0.5, 0.9], "d": [0.0, 1.0, 2.0]})
    good_fg = tmp_path / "g.fg"
    good_fg.write_text(GOOD_FG)

    def b():
        return BAD[int(rng.integers(0, len(BAD)))]

    def b_count():
        """A bad value for an iteration count: a huge count is valid, and would only run long."""
        v = b()
        big = isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and v > 1000
        return -5 if big else v

    return [
        ("Variable(name)", lambda: fgkin.Variable(b(), 2)),
        ("Variable(card)", lambda: fgkin.Variable("a", b())),
        ("Variable(labels)", lambda: fgkin.Variable("a", 2, b())),
        ("state_index", lambda: d.state_index(b())),
        ("PopulationCode(low, high)", lambda: fgkin.PopulationCode("p", b(), b(), 5)),
        ("PopulationCode(K)", lambda: fgkin.PopulationCode("p", 0, 1, b())),
        ("PopulationCode(centres)", lambda: fgkin.PopulationCode("p", 0, 1, 3, centres=b())),
        ("PopulationCode(widths)", lambda: fgkin.PopulationCode("p", 0, 1, 3, widths=b())),
        ("PopulationCode(tail)", lambda: fgkin.PopulationCode("p", 0, 1, 5, tail=b()).encode([0.5])),
        ("PopulationCode(width_factor)", lambda: fgkin.PopulationCode("p", 0, 1, 5, width_factor=b())),
        ("encode", lambda: x.encode(b())),
        ("encode_sparse", lambda: x.encode_sparse(b())),
        ("decode", lambda: x.decode(b())),
        ("decode(method)", lambda: x.decode(x.encode([0.3]), b())),
        ("decode(window)", lambda: x.decode(x.encode([0.3]), "local", b())),
        ("count_table(data)", lambda: fgkin.count_table([x, d], b())),
        ("count_table(vars)", lambda: fgkin.count_table(b(), data)),
        ("count_table(weights)", lambda: fgkin.count_table([x, d], data, b())),
        ("count_table(column)", lambda: fgkin.count_table([x, d], {"x": b(), "d": [0, 1, 2]})),
        ("count_tables", lambda: fgkin.count_tables(b(), data)),
        ("learn_factor(child)", lambda: fgkin.learn_factor([x, d], data, child=b())),
        ("learn_factor(pseudo_count)", lambda: fgkin.learn_factor([x, d], data, pseudo_count=b())),
        ("learn_factor(dropna)", lambda: fgkin.learn_factor([x, d], {"x": b(), "d": [0, 1, 2]}, dropna=True)),
        ("table_from_counts", lambda: fgkin.table_from_counts(b(), child_axes=b(), pseudo_count=b())),
        ("fit_tables", lambda: fgkin.fit_tables(g, b())),
        ("EM.fit(data)", lambda: fgkin.EM(g, progress=False, max_iter=2).fit(b())),
        ("EM.fit(weights)", lambda: fgkin.EM(g, progress=False, max_iter=2).fit(data, weights=b())),
        ("EM(max_iter)", lambda: fgkin.EM(g, progress=False, max_iter=b(), tol=0.5).fit(data)),
        ("EM(tol)", lambda: fgkin.EM(g, progress=False, max_iter=3, tol=b()).fit(data)),
        ("EM(method)", lambda: fgkin.EM(g, progress=False, max_iter=2, method=b()).fit(data)),
        ("EM(groups)", lambda: fgkin.EM(g, [b()], progress=False, max_iter=2).fit(data)),
        ("SharedGroup", lambda: fgkin.SharedGroup(b(), n_target=b(), pseudo_count=b())),
        ("data_log_likelihood", lambda: fgkin.data_log_likelihood(g, b())),
        ("bic_n_neurons", lambda: fgkin.bic_n_neurons(b(), [3, 5], 0.0, 1.0)),
        ("bic_n_neurons(candidates)", lambda: fgkin.bic_n_neurons([0.1, 0.5, 0.7], b(), 0.0, 1.0)),
        ("fit_som", lambda: fgkin.fit_som(x, b())),
        ("fit_som(settings)", lambda: fgkin.fit_som(x, [0.1, 0.5, 0.7], n_epochs=b_count(), sigma0=b(),
                                                          sigma_end=b())),
        ("read_fg(path)", lambda: fgkin.read_fg(b())),
        ("read_fg(max_cells)", lambda: fgkin.read_fg(good_fg, max_cells=b())),
        ("read_uai(path)", lambda: fgkin.read_uai(b())),
        ("read_uai_evidence", lambda: fgkin.read_uai_evidence(b())),
        ("read_tab", lambda: fgkin.read_tab(b())),
        ("read_em", lambda: fgkin.read_em(b(), g)),
        ("read_uai_marginals", lambda: fgkin.read_uai_marginals(b())),
        ("write_fg(path)", lambda: fgkin.write_fg(fgkin.read_fg(good_fg), b())),
        ("write_uai_result(task)", lambda: fgkin.write_uai_result(None, b(), None, g)),
    ]


def _fuzz_calls(tmp_path, n_rounds, seed):
    rng = np.random.default_rng(seed)
    calls = _calls(rng, tmp_path)
    for r in range(n_rounds):
        for name, call in calls:
            must_not_crash(call, f"{name}, seed {seed}, round {r}")


def test_fuzz_bad_calls(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)            # a bad path such as "x" is a valid relative one: keep it here
    _fuzz_calls(tmp_path, 12, seed=11)


@pytest.mark.slow
def test_fuzz_bad_calls_long(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _fuzz_calls(tmp_path, 300, seed=12)


def test_mutations_are_seeded_and_change_the_file():
    a = [mutate(GOOD_FG.encode(), np.random.default_rng(5)) for _ in range(2)]
    assert a[0] == a[1]
    changed = sum(mutate(GOOD_FG.encode(), np.random.default_rng(s)) != GOOD_FG.encode() for s in range(50))
    assert changed >= 45
