import io
import re

import numpy as np
import pandas as pd
import pytest
from scipy import stats

import fgkin
from fgkin import DataError, PopulationCode, Variable
from fgkin.cli import main
from fgkin.selection import code_log_likelihood, n_params


def _coded_and_discrete(seed):
    """Two population codes and a discrete variable, 300 weighted samples of them, and their dense codes."""
    rng = np.random.default_rng(seed)
    a = PopulationCode("a", 0, 1, 12)
    b = Variable("b", 3)
    c = PopulationCode("c", -2, 2, 9)
    df = pd.DataFrame({"a": rng.uniform(0, 1, 300), "b": rng.integers(0, 3, 300), "c": rng.uniform(-2, 2, 300)})
    return (a, b, c), df, rng.random(300), (a.encode(df.a), np.eye(3)[df.b], c.encode(df.c))


def test_soft_counts_equal_the_outer_product_twin():
    (a, b, c), df, w, (A, B, C) = _coded_and_discrete(0)
    got = fgkin.count_table([a, b, c], df, weights=w)
    ref = np.einsum("n,ni,nj,nk->ijk", w, A, B, C)
    np.testing.assert_allclose(got, ref, atol=1e-12)


def test_count_tables_share_encodings_and_equal_the_outer_product_twin():
    (a, b, c), df, w, (A, B, C) = _coded_and_discrete(1)
    ab, ac, bca = fgkin.count_tables([[a, b], [a, c], [b, c, a]], df, weights=w)
    np.testing.assert_allclose(ab, np.einsum("n,ni,nj->ij", w, A, B), atol=1e-12)
    np.testing.assert_allclose(ac, np.einsum("n,ni,nj->ij", w, A, C), atol=1e-12)
    np.testing.assert_allclose(bca, np.einsum("n,ni,nj,nk->ijk", w, B, C, A), atol=1e-12)


def test_conditional_and_joint_tables_with_pseudo_counts():
    df = pd.DataFrame({"p": [0, 0, 0, 1], "c": [1, 1, 0, 1]})
    p, c = Variable("p", 2), Variable("c", 2)
    cond = fgkin.learn_factor([p, c], df, child="c", pseudo_count=1.0)
    np.testing.assert_allclose(cond.values, [[2 / 5, 3 / 5], [1 / 3, 2 / 3]])
    joint = fgkin.learn_factor([p, c], df)
    np.testing.assert_allclose(joint.values, [[0.25, 0.5], [0.0, 0.25]])


def test_bad_data_names_column_and_row():
    x = PopulationCode("x", 0, 1, 5)
    d = Variable("d", 3)
    with pytest.raises(DataError, match=r"column 'x'.*row 2.*NaN"):
        fgkin.count_table([x], pd.DataFrame({"x": [0.1, 0.2, np.nan]}))
    with pytest.raises(DataError, match=r"column 'x'.*1\.7 at row 1 is outside"):
        fgkin.count_table([x], pd.DataFrame({"x": [0.1, 1.7]}))
    with pytest.raises(DataError, match=r"column 'd'.*state 3 at row 0"):
        fgkin.count_table([d], pd.DataFrame({"d": [3, 1]}))
    with pytest.raises(DataError, match="no column 'x'"):
        fgkin.count_table([x], pd.DataFrame({"y": [0.1]}))
    # dropping incomplete rows is explicit
    t = fgkin.count_table([x, d], pd.DataFrame({"x": [0.1, np.nan, 0.9], "d": [0, 1, 2]}), dropna=True)
    assert t.sum() == pytest.approx(2.0)


def test_counting_is_linear_in_samples():
    rng = np.random.default_rng(1)
    x = PopulationCode("x", 0, 1, 20)
    df = pd.DataFrame({"x": rng.uniform(0, 1, 2000)})
    whole = fgkin.count_table([x], df)
    halves = fgkin.count_table([x], df.iloc[:1000]) + fgkin.count_table([x], df.iloc[1000:])
    np.testing.assert_allclose(whole, halves, atol=1e-10)


def test_fit_tables_learns_a_function_both_ways():
    rng = np.random.default_rng(2)
    x = PopulationCode("x", 0, 1, 21)
    y = PopulationCode("y", 0, 1, 21)
    xs = rng.uniform(0, 1, 20000)
    df = pd.DataFrame({"x": xs, "y": xs**2})
    g = fgkin.FactorGraph([x, y])
    g.add_factor(["x", "y"], np.ones((21, 21)))
    g = fgkin.fit_tables(g, df, pseudo_count=1e-6)
    q = np.array([0.3, 0.5, 0.8])
    fwd = y.decode(fgkin.infer(g, {"x": x.encode(q)}).marginals["y"])
    inv = x.decode(fgkin.infer(g, {"y": y.encode(q**2)}).marginals["x"])
    assert np.max(np.abs(fwd - q**2)) < 0.02
    assert np.max(np.abs(inv - q)) < 0.02


# ----------------------------------------------------------------------------- EM vs libDAI
def parse_testem(path):
    runs, cur = [], None
    lines = path.read_text().splitlines()
    i = 0
    while i < len(lines):
        ln = lines[i]
        if ln.startswith("Number of samples"):
            cur = {"ll": [], "factors": []}
            runs.append(cur)
        m = re.match(r"Iteration \d+ likelihood: (\S+)", ln)
        if m:
            cur["ll"].append(m.group(1))
        if ln.startswith("######"):
            n_f = int(lines[i + 1])
            i += 2
            for _ in range(n_f):
                while not lines[i].strip():
                    i += 1
                labels = lines[i + 1].split()
                n_e = int(lines[i + 3])
                vals = [lines[i + 4 + k].split()[1] for k in range(n_e)]
                cur["factors"].append((labels, vals))
                i += 4 + n_e
            continue
        i += 1
    return runs


RUNS = [("2var", "2var_data", "2var"), ("3var", "2var_data", "3var"),
        ("hoi1", "hoi1_data", "hoi1_share_f0_f2"), ("hoi1", "hoi1_data", "hoi1_share_f0_f1_f2")]


@pytest.mark.parametrize("k", range(4))
def test_em_reproduces_libdai_testem(libdai_dir, tmp_path, k, capsys):
    ref = parse_testem(libdai_dir / "testem.out")[k]
    m, t, e = RUNS[k]
    out = tmp_path / "learned.fg"
    # no flags: libDAI's own stopping rule and defaults (relative change 0.01, at most 30 iterations)
    assert main(["learn", str(libdai_dir / f"{m}.fg"), str(libdai_dir / f"{t}.tab"),
                 str(libdai_dir / f"{e}.em"), "--output", str(out)]) == 0
    printed = re.findall(r"Iteration \d+ likelihood: (\S+)", capsys.readouterr().out)
    assert printed == ref["ll"]  # every iteration, to libDAI's printed digits
    learned = fgkin.read_fg(out)
    assert len(learned.factors) == len(ref["factors"])
    for f, (labels, vals) in zip(learned.factors, ref["factors"]):
        assert list(f.variables) == labels
        flat = f.values.ravel(order="F")
        np.testing.assert_allclose(flat, [float(v) for v in vals], rtol=0, atol=5e-12)
        assert [f"{v:.12g}" for v in flat] == [f"{float(v):.12g}" for v in vals]


def test_tab_and_em_errors(tmp_path):
    p = tmp_path / "d.tab"
    p.write_text("0\t1\n\n0\t1\n1\tx\n")
    with pytest.raises(fgkin.FileFormatError, match="line 4: value 'x' of variable 1"):
        fgkin.read_tab(p)
    p.write_text("0\t1\n\n0\n")
    with pytest.raises(fgkin.FileFormatError, match="line 3: 1 fields for 2 variables"):
        fgkin.read_tab(p)
    g = fgkin.FactorGraph()
    g.add_variable("0", 2)
    g.add_variable("1", 2)
    g.add_factor(["0", "1"], np.ones((2, 2)))
    e = tmp_path / "s.em"
    e.write_text("1\n\n1\nCondProbEstimation [target_dim=2,total_dim=4,pseudo_count=1]\n1\n5 1 0\n")
    with pytest.raises(fgkin.FileFormatError, match="line 6: factor 5 does not exist"):
        fgkin.read_em(e, g)
    e.write_text("1\n\n1\nBogusEstimation []\n")
    with pytest.raises(fgkin.FileFormatError, match="unsupported estimation method 'BogusEstimation"):
        fgkin.read_em(e, g)


def test_em_on_alarm_with_hidden_values(libdai_dir):
    """EM on ALARM with data sampled from it and 30% of values hidden at random:
    the likelihood never decreases and the CPTs approach the true ones with more data."""
    true = fgkin.read_fg(libdai_dir / "alarm.fg")
    rng = np.random.default_rng(0)
    names = list(true.variables)
    # the child of each CPT: the variable over which its table sums to one
    kids = cpt_children(true)
    groups = []
    for i, (f, child) in enumerate(zip(true.factors, kids)):
        order = [child] + [v for v in f.variables if v != child]
        groups.append(fgkin.SharedGroup([(i, order)], n_target=1, pseudo_count=1.0))
    samples = forward_sample(true, kids, 3000, rng)
    errs = []
    for n in (300, 3000):
        df = pd.DataFrame(samples[:n], columns=names).astype(float)
        df = df.mask(rng.random(df.shape) < 0.3)
        start = true.copy()
        for i, f in enumerate(start.factors):
            start.set_factor_values(i, np.ones_like(f.values))
        em = fgkin.EM(start, groups, method="exact", max_iter=15, tol=1e-6, progress=False).fit(df)
        L = np.array(em.log_likelihoods_)
        assert np.all(np.diff(L) >= -1e-7 * np.abs(L[:-1]))
        err = np.mean([np.abs(a.values - b.values).mean() for a, b in zip(em.graph_.factors, true.factors)])
        errs.append(err)
    assert errs[1] < 0.7 * errs[0]


def cpt_children(g):
    """The child of each CPT: an axis its table sums to one over, each variable
    the child of exactly one factor (resolved by elimination where ambiguous)."""
    cand = [{v for a, v in enumerate(f.variables) if np.allclose(f.values.sum(axis=a), 1, atol=1e-3)}
            for f in g.factors]
    kids = [None] * len(cand)
    while None in kids:
        for i, c in enumerate(cand):
            if kids[i] is None and len(c) == 1:
                kids[i] = next(iter(c))
                for j, other in enumerate(cand):
                    if j != i:
                        other.discard(kids[i])
    return kids


def forward_sample(g, kids, n, rng):
    """Ancestral sampling from CPTs (the twin used to make EM's data)."""
    names = list(g.variables)
    out = np.full((n, len(names)), -1)
    done = set()
    while len(done) < len(g.factors):
        for i, (f, kid) in enumerate(zip(g.factors, kids)):
            if i in done or any(out[0, names.index(v)] < 0 for v in f.variables if v != kid):
                continue
            t = np.moveaxis(f.values, f.variables.index(kid), -1)
            parents = [v for v in f.variables if v != kid]
            probs = t[tuple(out[:, names.index(v)] for v in parents)] if parents else np.tile(t, (n, 1))
            probs = probs / probs.sum(axis=1, keepdims=True)
            u = rng.random((n, 1))
            out[:, names.index(kid)] = (probs.cumsum(axis=1) < u).sum(axis=1)
            done.add(i)
    return out


def test_em_progress_and_not_fitted():
    g = fgkin.FactorGraph()
    g.add_variable("a", 2)
    g.add_factor(["a"], [1.0, 1.0])
    em = fgkin.EM(g, progress=False)
    with pytest.raises(fgkin.NotFittedError, match="call fit"):
        em.log_likelihood(pd.DataFrame({"a": [0.0]}))
    buf = io.StringIO()
    em.fit(pd.DataFrame({"a": [0.0, 0.0, 1.0]}), out=buf)
    assert em.graph_.factors[0].values.tolist() == pytest.approx([2 / 3, 1 / 3])
    assert buf.getvalue().startswith("Iteration 1 likelihood: ")


# ----------------------------------------------------------------------------- BIC and SOM
def test_bic_table_matches_the_formula_with_scipy():
    rng = np.random.default_rng(3)
    x = rng.normal(0.5, 0.1, 400).clip(0, 1)
    best, table = fgkin.bic_n_neurons(x, [4, 8, 16, 32], 0.0, 1.0)
    for _, r in table.iterrows():
        code = PopulationCode("x", 0, 1, int(r.n_neurons))
        pi = code.encode(x).mean(axis=0)
        dens = sum(p * stats.norm.pdf(x, c, s) for p, c, s in zip(pi, code.centres, code.widths))
        L = np.log(dens).sum()
        assert r.log_likelihood == pytest.approx(L, rel=1e-10)
        k = int(r.n_neurons)
        assert r.n_params == (k - 1) + k * (1 + 0.5 * 1 * 2) == n_params(k)
        assert r.bic == pytest.approx(-L + r.n_params / 2 * np.log(400))
    assert best == int(table.loc[table.bic.idxmin(), "n_neurons"])
    # few samples: the penalty wins and a small code is chosen
    best_small, _ = fgkin.bic_n_neurons(x[:15], [4, 8, 16, 32], 0.0, 1.0)
    assert best_small <= 8
    assert code_log_likelihood(PopulationCode("x", 0, 1, 16), x) == pytest.approx(
        table.set_index("n_neurons").log_likelihood[16])


def test_som_is_deterministic_and_helps_skewed_data():
    rng = np.random.default_rng(4)
    x = np.clip(rng.lognormal(0, 0.6, 20000), 0, 8)
    u = PopulationCode("x", 0, 8, 15)
    s1, s2 = fgkin.fit_som(u, x, seed=1), fgkin.fit_som(u, x, seed=1)
    np.testing.assert_array_equal(s1.centres, s2.centres)
    assert s1.centres[0] == 0 and s1.centres[-1] == 8 and np.all(np.diff(s1.centres) > 0)
    rmse = lambda code, v: np.sqrt(np.mean((code.decode(code.encode(v), "argmax") - v) ** 2))
    assert rmse(s1, x) < 0.7 * rmse(u, x)          # quantisation error about 40% lower
    xu = rng.uniform(0, 8, 20000)
    assert rmse(fgkin.fit_som(u, xu), xu) < 1.01 * rmse(u, xu)


# ----------------------------------------------------------------------------- issue 13: EM input validation
def _ab_graph():
    g = fgkin.FactorGraph()
    g.add_variable("0", 2)
    g.add_variable("1", 2)
    g.add_factor(["0", "1"], np.ones((2, 2)))
    return g


def test_em_refuses_zero_rows_and_bad_weights(tmp_path):
    g = _ab_graph()
    em = fgkin.EM(g, progress=False)
    with pytest.raises(DataError, match="no rows"):
        em.fit(pd.DataFrame({"0": [], "1": []}, dtype=float))
    p = tmp_path / "h.tab"
    p.write_text("0\t1\n\n")                                   # header only: a valid file with no samples
    df = fgkin.read_tab(p)
    assert list(df.columns) == ["0", "1"] and len(df) == 0
    with pytest.raises(DataError, match="no rows"):
        em.fit(df)
    data = pd.DataFrame({"0": [0.0, 1.0, 1.0], "1": [1.0, 0.0, np.nan]})
    for w, msg in [([1.0, 2.0], r"shape \(2,\), expected \(3,\)"), ([1, -1, 1], "row 1 is -1"),
                   ([1, np.nan, 1], "row 1 is nan"), (np.ones((3, 1)), "expected \\(3,\\)")]:
        with pytest.raises(DataError, match=msg):
            fgkin.EM(g, progress=False).fit(data, weights=w)
        with pytest.raises(DataError, match=msg):
            fgkin.data_log_likelihood(g, data, weights=w)
    assert fgkin.data_log_likelihood(g, data.iloc[:0]) == 0.0     # no rows: an empty sum
    with pytest.raises(DataError, match="DataFrame"):
        em.fit({"0": [0.0]})
    for kw, msg in [({"max_iter": -1}, "max_iter"), ({"max_iter": 2.5}, "max_iter"), ({"tol": np.nan}, "tol"),
                    ({"method": "magic"}, "method")]:
        with pytest.raises(fgkin.ModelError, match=msg):
            fgkin.EM(g, progress=False, **kw).fit(data)


@pytest.mark.parametrize("pc", [-1.0, np.nan, np.inf, "1", None])
def test_negative_or_nan_pseudo_count_is_an_error(pc):
    """Today a negative or NaN pseudo-count silently gives uniform tables."""
    with pytest.raises(fgkin.ModelError, match="pseudo_count"):
        fgkin.SharedGroup([(0, ["0", "1"])], n_target=1, pseudo_count=pc)
    with pytest.raises(DataError, match="pseudo_count"):
        fgkin.table_from_counts(np.ones((2, 2)), child_axes=[0], pseudo_count=pc)
    x = Variable("x", 2)
    with pytest.raises((DataError, fgkin.ModelError), match="pseudo_count"):
        fgkin.learn_factor([x], {"x": np.array([0, 1, 1])}, child="x", pseudo_count=pc)


def test_em_warns_when_the_likelihood_falls():
    """Conditional tables on a graph with an extra potential are not a Bayesian network: the M-step is then not
    an ascent step, and here the log-likelihood falls from iteration 2 to 3. A warning says so; a real Bayesian
    network (h -> a, h -> b with h hidden) never warns."""
    from fgkin.em import SharedGroup

    rng = np.random.default_rng(2)
    g = fgkin.FactorGraph()
    for n in "hab":
        g.add_variable(n, 2)
    g.add_factor(["h"], rng.uniform(.2, 1, 2))
    g.add_factor(["a", "h"], rng.uniform(.2, 1, (2, 2)))
    g.add_factor(["b", "h"], rng.uniform(.2, 1, (2, 2)))
    g.add_factor(["a", "b"], rng.uniform(.2, 1, (2, 2)))
    groups = [SharedGroup([(1, ["a", "h"])], 1), SharedGroup([(2, ["b", "h"])], 1), SharedGroup([(0, ["h"])], 1)]
    df = pd.DataFrame({"a": rng.integers(0, 2, 12).astype(float), "b": rng.integers(0, 2, 12).astype(float)})
    with pytest.warns(fgkin.ConvergenceWarning, match="log-likelihood fell") as rec:
        em = fgkin.EM(g, groups, max_iter=3, tol=0, progress=False).fit(df)
    L = em.log_likelihoods_
    assert L[2] < L[1] - 1e-6                       # it did fall
    from .naive import marginals

    logz = marginals(g)[1]                          # the first value is the data's log-likelihood (brute force)
    assert L[0] == pytest.approx(sum(marginals(g, {"a": int(r.a), "b": int(r.b)})[1] - logz
                                     for r in df.itertuples()), abs=1e-10)
    assert sum("fell" in str(w.message) for w in rec) == 1
    bn = fgkin.FactorGraph()
    for n in "hab":
        bn.add_variable(n, 2)
    bn.add_factor(["h"], [0.5, 0.5])
    bn.add_factor(["a", "h"], rng.dirichlet([1, 1], 2).T)
    bn.add_factor(["b", "h"], rng.dirichlet([1, 1], 2).T)
    import warnings

    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        em = fgkin.EM(bn, groups[:3], max_iter=8, tol=0, progress=False).fit(df)
    assert np.all(np.diff(em.log_likelihoods_) > -1e-9)
    assert not [w for w in rec if "fell" in str(w.message)]


def test_em_file_errors(tmp_path):
    g = _ab_graph()
    e = tmp_path / "s.em"
    head = "1\n\n1\n"
    cpe = "CondProbEstimation "
    cases = [
        (cpe + "[target_dim=2,total_dim=4,pseudo_count=1\n1\n0 0 1\n", "line 4: expected the properties to end"),
        (cpe + "[target_dim=2,total_dim=4]\n0\n", "line 5: expected the number of factors in the group .an int"),
        (cpe + "[target_dim=2,total_dim=4]\n1\n0 0 7\n", "line 6: variable 7 is not in the graph"),
        (cpe + "[target_dim=2,total_dim=8]\n1\n0 0 1\n", "line 4: total_dim=8, but the group's tables have 4"),
        (cpe + "[target_dim=3]\n1\n0 0 1\n", "target_dim=3 is not a product"),
        (cpe + "[target_dim=2,pseudo_count=-1]\n1\n0 0 1\n", "pseudo_count must be a finite non-negative"),
        (cpe + "[target_dim=2,pseudo_count=nan]\n1\n0 0 1\n", "pseudo_count must be a finite non-negative"),
        (cpe + "[target_dim=2,bogus=1]\n1\n0 0 1\n", "unknown property 'bogus'"),
        (cpe + "[target_dim=2]\n1\n0 0 0\n", "are not those of factor 0"),
        (cpe + "[target_dim=2]\n1\n0 0\n", "are not those of factor 0"),
        (cpe + "[target_dim=2]\n2\n0 0 1\n", "file ends early"),
    ]
    for body, msg in cases:
        e.write_text(head + body)
        with pytest.raises(fgkin.FileFormatError, match=msg):
            fgkin.read_em(e, g)
    e.write_text(head + "CondProbEstimation [target_dim=2,total_dim=4]\n1\n0 1 0\n")
    [[grp]] = fgkin.read_em(e, g)
    assert grp.factors == [(0, ["1", "0"])] and grp.n_target == 1 and grp.pseudo_count == 1.0


def test_tab_duplicate_label_and_non_ascii_digits(tmp_path):
    p = tmp_path / "d.tab"
    p.write_text("0\t0\n\n1\t1\n")
    with pytest.raises(fgkin.FileFormatError, match="line 1: variable label 0 appears twice"):
        fgkin.read_tab(p)
    p.write_text("0\t1\n\n1\t\u0663\n")        # Arabic-Indic three: str.isdigit() says yes
    with pytest.raises(fgkin.FileFormatError, match="line 3: value '\u0663' of variable 1 is not a state index"):
        fgkin.read_tab(p)
    p.write_text("0\t1\n\n1\t1_0\n")
    with pytest.raises(fgkin.FileFormatError, match="line 3"):
        fgkin.read_tab(p)
