"""The engine against answers computed by other people's code (../shared/data)."""

import re
import warnings

import numpy as np
import pytest

import fgkin

from .naive import log_score, marginals


def libdai_blocks(path):
    """{method: (error columns, {var: marginal})} from libDAI's testfast.out."""
    blocks, cur = {}, None
    for line in path.read_text().splitlines():
        if line.startswith("# ("):
            m = re.match(r"# \(\{x(\d+)\}, \((.*)\)\)", line)
            blocks[cur][1][m.group(1)] = np.array([float(x) for x in m.group(2).split(",")])
        elif line and not line.startswith("#"):
            parts = line.split()
            cur = parts[0]
            blocks[cur] = (parts[1:], {})
    return blocks


@pytest.fixture(scope="module")
def testfast(libdai_dir):
    return fgkin.read_fg(libdai_dir / "testfast.fg"), libdai_blocks(libdai_dir / "testfast.out")


def _digits4(x):
    return float(f"{x:.3e}")


def test_testfast_exact_marginals_match_libdai(testfast):
    g, ref = testfast
    res = fgkin.infer(g, method="exact")
    assert len(ref["EXACT"][1]) == 16
    for v, m in ref["EXACT"][1].items():
        np.testing.assert_array_equal([_digits4(p) for p in res.marginals[v]], m)


@pytest.mark.parametrize("schedule", ["sequential", "flooding"])
def test_testfast_bp_matches_libdai(testfast, schedule):
    g, ref = testfast
    bp = fgkin.infer(g, method="bp", schedule=schedule, tol=1e-12)
    ex = fgkin.infer(g, method="exact")
    assert bp.converged
    for v, m in ref["BP"][1].items():
        np.testing.assert_array_equal([_digits4(p) for p in bp.marginals[v]], m)
    cols = ref["BP"][0]
    max_var_err = max(np.abs(bp.marginals[v] - ex.marginals[v]).max() for v in g.variables)
    assert f"{max_var_err:.3e}" == cols[0]
    # libDAI's LOGZ ERROR column: BP's log Z minus the exact one, to 2 significant digits (and more)
    assert f"{bp.log_z - ex.log_z:+.1e}" == f"{float(cols[4]):+.1e}"
    assert f"{bp.log_z - ex.log_z:+.3e}" == cols[4]


@pytest.mark.parametrize("name", ["twofactors", "hoi1", "hoi2", "hoi3", "hoi4", "2var", "3var"])
def test_small_libdai_graphs_exact_equals_brute_force(libdai_dir, name):
    g = fgkin.read_fg(libdai_dir / f"{name}.fg")
    ref, logz = marginals(g)
    ex = fgkin.infer(g, method="exact")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fgkin.ConvergenceWarning)
        bp = fgkin.infer(g, method="bp", damping=0.2)
    for v in g.variables:
        np.testing.assert_allclose(ex.marginals[v], ref[v], atol=1e-12)
        assert np.abs(bp.marginals[v] - ref[v]).max() < 0.05
    assert abs(ex.log_z - logz) < 1e-10


def test_alarm_exact_and_bp(libdai_dir):
    g = fgkin.read_fg(libdai_dir / "alarm.fg")
    assert len(g.variables) == 37
    ex = fgkin.infer(g, method="exact")
    # alarm.fg is a Bayesian network written as CPTs rounded to a few digits: Z is 1 up to rounding
    assert abs(ex.log_z) < 1e-3
    bp = fgkin.infer(g, method="bp")
    assert bp.converged
    errs = {v: np.abs(bp.marginals[v] - ex.marginals[v]).max() for v in g.variables}
    # Without evidence every upward message of a Bayesian network is constant, so BP
    # is exact where parents are independent and its Bethe log Z is exact; it errs
    # only where parents are correlated (variable 15, parents 30 and 32: 0.20).
    assert abs(bp.log_z - ex.log_z) < 1e-10
    assert max(errs, key=errs.get) == "15" and errs["15"] < 0.21
    assert sorted(errs.values())[-2] < 0.05
    # clamp a few variables: exact = P(e) chain rule on exact marginals
    ev = {"0": 1, "5": 0, "20": 2}
    lp, cur = 0.0, {}
    for k, s in ev.items():
        lp += np.log(fgkin.infer(g, cur, method="exact").marginals[k][s])
        cur[k] = s
    assert abs(fgkin.infer(g, ev, method="exact").log_z - ex.log_z - lp) < 1e-10


@pytest.mark.parametrize("name", ["testfast", "alarm", "hoi1", "hoi2", "hoi3", "hoi4", "twofactors"])
def test_fg_round_trip_preserves_every_table(libdai_dir, tmp_path, name):
    g = fgkin.read_fg(libdai_dir / f"{name}.fg")
    fgkin.write_fg(g, tmp_path / "out.fg")
    h = fgkin.read_fg(tmp_path / "out.fg")
    assert list(h.variables) == list(g.variables)
    assert len(h.factors) == len(g.factors)
    for a, b in zip(g.factors, h.factors):
        assert a.variables == b.variables
        np.testing.assert_array_equal(a.values, b.values)


# ----------------------------------------------------------------------------- UAI 2014
UAI = ["CSP_12", "DBN_11", "DBN_12", "Grids_11", "Grids_12", "Pedigree_11", "Promedus_24", "Segmentation_11"]


@pytest.fixture(scope="module")
def uai_exact(uai_dir):
    cache = {}

    def get(name):
        if name not in cache:
            g = fgkin.read_uai(uai_dir / f"{name}.uai")
            ev = fgkin.read_uai_evidence(uai_dir / f"{name}.uai.evid", g)
            cache[name] = (g, ev, fgkin.infer(g, ev, method="exact"))
        return cache[name]
    return get


@pytest.mark.parametrize("name", UAI)
def test_uai_exact_marginals(uai_dir, uai_exact, name):
    g, ev, res = uai_exact(name)
    ref = fgkin.read_uai_marginals(uai_dir / f"{name}.uai.MAR")
    assert len(ref) == len(g.variables)
    err = max(np.abs(res.marginals[str(i)] - r).max() for i, r in enumerate(ref))
    assert err < 1e-4


@pytest.mark.parametrize("name", UAI)
def test_uai_log10_z_matches_the_pr_solutions(uai_dir, uai_exact, name):
    """log10 Z under the evidence (the probability of evidence for the Bayesian
    networks) against the competition's PR-task solutions for the same
    instances, which give 6 significant digits (Grids_11's 169.408 is the
    widest rounding step, 5e-4)."""
    g, ev, res = uai_exact(name)
    toks = (uai_dir / f"{name}.uai.PR").read_text().split()
    assert toks[0] == "PR" and len(toks) == 2
    assert abs(res.log_z / np.log(10) - float(toks[1])) < 1e-3


@pytest.mark.parametrize("name", ["Promedus_24"])
def test_uai_log_z_is_probability_of_evidence_by_chain_rule(uai_exact, name):
    """log Z under evidence equals log P(e) = sum_i log P(e_i | e_<i), each factor
    an exact marginal (marginals that match the .MAR reference above): a check
    of log Z that does not rest on the .PR files."""
    g, ev, res = uai_exact(name)
    items = list(ev.items())[:8]
    lp, cur = 0.0, {}
    for k, s in items:
        lp += np.log(fgkin.infer(g, cur, method="exact").marginals[k][s])
        cur[k] = s
    assert abs(fgkin.infer(g, cur, method="exact").log_z - lp - fgkin.infer(g, method="exact").log_z) < 1e-8


@pytest.mark.parametrize("name", UAI)
def test_uai_map_scores_at_least_the_reference(uai_dir, name):
    g = fgkin.read_uai(uai_dir / f"{name}.uai")
    ev = fgkin.read_uai_evidence(uai_dir / f"{name}.uai.evid", g)
    ref_state = [int(x) for x in (uai_dir / f"{name}.uai.MAP").read_text().split()[2:]]
    ref = log_score(g, {str(i): s for i, s in enumerate(ref_state)})
    res = fgkin.infer(g, ev, method="exact", mode="max")
    mine = log_score(g, res.map_state)
    assert abs(res.log_z - mine) < 1e-9          # the reported MAP value is the state's score
    assert all(res.map_state[k] == s for k, s in ev.items())
    assert mine >= ref - 1e-9                     # exact: never worse than the reference
    if name in ("CSP_12", "DBN_11", "Grids_12", "Pedigree_11", "Promedus_24"):
        assert mine == pytest.approx(ref, abs=1e-9)


@pytest.mark.parametrize("name,bound", [("Promedus_24", 0.005), ("CSP_12", 0.15),
                                        ("Segmentation_11", 0.99)])
def test_uai_loopy_bp_error_against_reference(uai_dir, name, bound):
    """Loopy BP converges on these; its error is what it is (Segmentation_11 is
    strongly coupled and BP settles in one mode, max error 0.98)."""
    g = fgkin.read_uai(uai_dir / f"{name}.uai")
    ev = fgkin.read_uai_evidence(uai_dir / f"{name}.uai.evid", g)
    ref = fgkin.read_uai_marginals(uai_dir / f"{name}.uai.MAR")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", fgkin.ConvergenceWarning)
        bp = fgkin.infer(g, ev, method="bp", max_iter=3000)
    assert bp.converged
    err = max(np.abs(bp.marginals[str(i)] - r).max() for i, r in enumerate(ref))
    assert err < bound
