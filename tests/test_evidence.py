"""Evidence whose meaning does not depend on its dtype; labels; read-only results; argument checks.

References: brute-force enumeration (tests/naive.py) and one-query-at-a-time answers.
"""

import numpy as np
import pandas as pd
import pytest

import fgkin
from fgkin import EvidenceError, FactorGraph, Likelihood, ParameterError, States

from .naive import marginals


def labelled_chain(seed=40):
    rng = np.random.default_rng(seed)
    g = FactorGraph()
    g.add_variable("a", 2, ["no", "yes"])
    g.add_variable("b", 3, ["lo", "mid", "hi"])
    g.add_variable("c", 2)
    g.add_factor(["a"], rng.random(2) + 0.1)
    g.add_factor(["a", "b"], rng.random((2, 3)) + 0.1)
    g.add_factor(["b", "c"], rng.random((3, 2)) + 0.1)
    return g


@pytest.mark.parametrize("value", [[1, 0], np.array([1, 0]), np.array([True, False]), ["no", "yes"],
                                   (0, 1), np.array([[1, 0], [0, 1]])])
def test_ambiguous_plain_integer_or_label_sequences_are_refused(value):
    g = labelled_chain()
    with pytest.raises(EvidenceError, match=r"ambiguous; write fgkin.States\(\[...\]\).*fgkin.Likelihood"):
        fgkin.infer(g, {"a": value})


def test_states_and_likelihood_say_what_they_mean():
    g = labelled_chain()
    # a likelihood (1, 0) is the same as the hard state 0, whatever the dtype of its entries
    hard = fgkin.infer(g, {"a": 0})
    for soft in (Likelihood([1, 0]), Likelihood(np.array([1.0, 0.0])), np.array([1.0, 0.0])):
        res = fgkin.infer(g, {"a": soft})
        assert not res.batched
        np.testing.assert_allclose(res.marginals["b"], hard.marginals["b"], atol=1e-14)
    # a batch of two hard states, by index or by label, is two queries
    for states in (States([1, 0]), States(np.array([1, 0])), States(["yes", "no"])):
        res = fgkin.infer(g, {"a": states})
        assert res.batched and res.marginals["b"].shape == (2, 3)
        for b, s in enumerate((1, 0)):
            ref, logz = marginals(g, {"a": s})
            np.testing.assert_allclose(res.marginals["b"][b], ref["b"], atol=1e-12)
            assert abs(res.log_z[b] - logz) < 1e-10
    # batched likelihoods (B, K) and a shared one (K,) together
    lik = np.random.default_rng(1).random((4, 3)) + 0.1
    res = fgkin.infer(g, {"b": Likelihood(lik), "c": Likelihood([0.3, 0.7])})
    for b in range(4):
        ref, _ = marginals(g, {"b": lik[b], "c": np.array([0.3, 0.7])})
        np.testing.assert_allclose(res.marginals["a"][b], ref["a"], atol=1e-12)


def test_scalars_labels_and_floats():
    g = labelled_chain()
    ref, _ = marginals(g, {"a": 1})
    for v in (1, np.int64(1), "yes", np.str_("yes")):
        np.testing.assert_allclose(fgkin.infer(g, {"a": v}).marginals["b"], ref["b"], atol=1e-12)
    with pytest.raises(EvidenceError, match=r"a float \(1.0\) is not a state; write int"):
        fgkin.infer(g, {"a": 1.0})
    with pytest.raises(EvidenceError, match="'c' has no state labels, so state 'yes' means nothing"):
        fgkin.infer(g, {"c": "yes"})
    with pytest.raises(EvidenceError, match="no state labelled 'maybe'"):
        fgkin.infer(g, {"a": "maybe"})
    with pytest.raises(EvidenceError, match="bool"):
        fgkin.infer(g, {"a": True})
    with pytest.raises(EvidenceError, match=r"evidence \(query 1\) for variable 'a': state 5 is not in 0..1"):
        fgkin.infer(g, {"a": States([0, 5])})


def test_dataframe_is_always_one_query_per_row():
    g = labelled_chain()
    # one float column of length K (= 2 here) is 2 queries, not one likelihood
    df = pd.DataFrame({"c": [1.0, 0.0]})
    res = fgkin.infer(g, df)
    assert res.batched and res.marginals["a"].shape == (2, 2)
    # labels, integers, NaN/None (no evidence) mixed in a column
    df = pd.DataFrame({"a": ["yes", None, "no"], "c": [np.nan, 1, 0]})
    res = fgkin.infer(g, df)
    for b, ev in enumerate(({"a": 1}, {"c": 1}, {"a": 0, "c": 0})):
        ref, logz = marginals(g, ev)
        np.testing.assert_allclose(res.marginals["b"][b], ref["b"], atol=1e-12)
        assert abs(res.log_z[b] - logz) < 1e-10
    one_row = fgkin.infer(g, pd.DataFrame({"a": ["yes"]}))
    assert one_row.batched and one_row.marginals["b"].shape == (1, 3)
    with pytest.raises(EvidenceError, match="row 1: 0.5 is not a state"):
        fgkin.infer(g, pd.DataFrame({"c": [1.0, 0.5]}))
    with pytest.raises(EvidenceError, match="column 'zz'"):
        fgkin.infer(g, pd.DataFrame({"zz": [1]}))


def test_empty_batches_are_errors():
    g = labelled_chain()
    with pytest.raises(EvidenceError, match="no rows"):
        fgkin.infer(g, pd.DataFrame({"a": []}))
    with pytest.raises(EvidenceError, match="empty batch"):
        fgkin.infer(g, {"a": States([])})
    with pytest.raises(EvidenceError, match="empty batch"):
        fgkin.infer(g, {"a": Likelihood(np.zeros((0, 2)))})


def test_map_labels_and_marginal_frame_with_labels_and_batches():
    g = labelled_chain()
    for method in ("bp", "exact"):
        res = fgkin.infer(g, {"c": 1}, mode="max", method=method)
        labels = res.map_labels()
        assert labels["a"] == ["no", "yes"][res.map_state["a"]]
        assert labels["b"] == ["lo", "mid", "hi"][res.map_state["b"]]
        assert labels["c"] == 1
        batch = fgkin.infer(g, {"c": States([0, 1])}, mode="max", method=method)
        assert batch.map_labels()["a"] == [["no", "yes"][s] for s in batch.map_state["a"]]
    res = fgkin.infer(g, {"c": 1})
    with pytest.raises(ParameterError, match="mode='max'"):
        res.map_labels()
    df = res.marginal_frame()
    assert list(df.columns) == ["variable", "state", "label", "probability"]
    assert list(df[df.variable == "b"].label) == ["lo", "mid", "hi"]
    assert list(df[df.variable == "c"].label) == [0, 1]
    np.testing.assert_allclose(df[df.variable == "b"].probability, res.marginals["b"])
    batch = fgkin.infer(g, {"c": States([0, 1, 1])})
    bf = batch.marginal_frame()
    assert list(bf.columns) == ["query", "variable", "state", "label", "probability"]
    assert len(bf) == 3 * (2 + 3 + 2)
    for q in range(3):
        sub = bf[(bf["query"] == q) & (bf.variable == "b")]
        np.testing.assert_allclose(sub.probability, batch.marginals["b"][q])


@pytest.mark.parametrize("method", ["bp", "exact"])
def test_marginals_are_read_only_for_every_engine(method):
    g = labelled_chain()
    for ev in ({}, {"c": States([0, 1])}):
        res = fgkin.infer(g, ev, method=method)
        assert isinstance(res, fgkin.InferenceResult) and isinstance(res.marginals, fgkin.Marginals)
        before = res.marginals["a"].copy()
        with pytest.raises(ValueError):
            res.marginals["a"][..., 0] = 5
        np.testing.assert_array_equal(res.marginals["a"], before)


def test_integer_keys_for_graphs_named_by_integers():
    """Graphs read from .fg / .uai files name their variables "0", "1", ...: the integers work as keys."""
    rng = np.random.default_rng(41)
    g = FactorGraph()
    for i in range(3):
        g.add_variable(str(i), 2)
    g.add_factor(["0", "1"], rng.random((2, 2)) + 0.1)
    g.add_factor(["1", "2"], rng.random((2, 2)) + 0.1)
    ref, _ = marginals(g, {"0": 1})
    res = fgkin.infer(g, {0: 1}, query=[2])
    np.testing.assert_allclose(res.marginals[2], ref["2"], atol=1e-12)
    np.testing.assert_allclose(res.marginals["2"], ref["2"], atol=1e-12)
    res = fgkin.infer(g, {np.int64(0): States([1, 1])})
    np.testing.assert_allclose(res.marginals[1][1], ref["1"], atol=1e-12)
    with pytest.raises(EvidenceError, match="given twice"):
        fgkin.infer(g, {0: 1, "0": 1})
    with pytest.raises(EvidenceError, match="unknown variable 7"):
        fgkin.infer(g, {7: 1})
    with pytest.raises(KeyError):
        res.marginals[7]


@pytest.mark.parametrize("kw, arg", [
    (dict(method="bpp"), "method"), (dict(method=None), "method"), (dict(mode="min"), "mode"),
    (dict(damping=1.5), "damping"), (dict(damping=-0.1), "damping"), (dict(damping=np.nan), "damping"),
    (dict(schedule="fast"), "schedule"), (dict(max_iter=-1), "max_iter"), (dict(max_iter=2.5), "max_iter"),
    (dict(max_iter=0), "max_iter"), (dict(max_iter=True), "max_iter"), (dict(tol=-1.0), "tol"),
    (dict(tol="small"), "tol"), (dict(max_cells=0), "max_cells"),
])
def test_bad_keyword_values_name_the_argument(kw, arg):
    g = labelled_chain()
    with pytest.raises(ParameterError, match=arg):
        fgkin.infer(g, **kw)


def test_infer_on_an_empty_graph_and_tree_schedule_on_a_loop():
    with pytest.raises(fgkin.ModelError, match="no variables"):
        fgkin.infer(FactorGraph())
    g = labelled_chain()
    g.add_factor(["a", "c"], [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(ParameterError, match="schedule='tree'"):
        fgkin.infer(g, method="bp", schedule="tree")


def test_unobserved_marker_in_states_equals_single_queries():
    rng = np.random.default_rng(7)
    g = fgkin.FactorGraph()
    for n in "abc":
        g.add_variable(n, 3)
    g.add_factor(["a", "b"], rng.random((3, 3)) + 0.1)
    g.add_factor(["b", "c"], rng.random((3, 3)) + 0.1)
    res = fgkin.infer(g, {"a": fgkin.States([2, -1, None]), "c": fgkin.States([-1, 1, 0])})
    singles = [{"a": 2}, {"c": 1}, {"c": 0}]
    for b, ev in enumerate(singles):
        one = fgkin.infer(g, ev)
        np.testing.assert_allclose(res.marginals["b"][b], one.marginals["b"], atol=1e-12)
        assert abs(res.log_z[b] - one.log_z) < 1e-12


@pytest.mark.parametrize("form", ["list", "int64", "int8", "uint16", "uint64"])
def test_integer_states_batches_built_together_equal_one_hot_rows_by_hand(form):
    # integer States batches take a vectorised path (all variables' one-hot rows at once); checked against
    # rows written by hand, ones where the query does not observe the variable
    g = labelled_chain()
    cg = g.compile()
    rng = np.random.default_rng(7)
    B = 9
    raw = {n: rng.integers(0 if form.startswith("uint") else -1, g.variables[n].cardinality, B) for n in "abc"}

    def as_form(a):
        return {"list": a.tolist(), "int64": a.astype(np.int64), "int8": a.astype(np.int8),
                "uint16": a.astype(np.uint16), "uint64": a.astype(np.uint64)}[form]

    ev, batched = fgkin.evidence.evidence_matrix(g, cg, {n: States(as_form(a)) for n, a in raw.items()})
    assert batched and ev.shape == (B, cg.n_states)
    for n, a in raw.items():
        vi = cg.var_index[n]
        block = ev[:, cg.var_off[vi]:cg.var_off[vi + 1]]
        for b in range(B):
            want = np.ones(g.variables[n].cardinality) if a[b] == -1 else np.eye(g.variables[n].cardinality)[a[b]]
            np.testing.assert_array_equal(block[b], want)
    # mixed with a labelled batch and a likelihood: the same matrix as the one-by-one reading of each value
    mixed = {"a": States(["yes", None] * 4 + ["no"]), "b": States(as_form(raw["b"])), "c": Likelihood([0.3, 0.7])}
    ev2, _ = fgkin.evidence.evidence_matrix(g, cg, mixed)
    vb = cg.var_index["b"]
    np.testing.assert_array_equal(ev2[:, cg.var_off[vb]:cg.var_off[vb + 1]], ev[:, cg.var_off[vb]:cg.var_off[vb + 1]])
    np.testing.assert_array_equal(ev2[:, cg.var_off[cg.var_index["c"]]:], np.tile([0.3, 0.7], (B, 1)))
    # the answers equal the queries one at a time
    res = fgkin.infer(g, {n: States(as_form(a)) for n, a in raw.items()}, method="exact")
    for b in (0, 4, 8):
        one = fgkin.infer(g, {n: int(a[b]) for n, a in raw.items() if a[b] != -1}, method="exact")
        for n in "abc":
            np.testing.assert_allclose(res.marginals[n][b], one.marginals[n], atol=1e-13)


@pytest.mark.parametrize("states, msg", [([0, 1, 2], r"query 2\) for variable 'a': state 2 is not in 0..1"),
                                          (np.array([0, -2, 1]), r"query 1\) for variable 'a'"),
                                          (np.array([0, 1, 7], dtype=np.uint64), r"query 2\) for variable 'a'")])
def test_integer_states_batch_out_of_range_names_the_query(states, msg):
    g = labelled_chain()
    with pytest.raises(EvidenceError, match=msg):
        fgkin.infer(g, {"b": States([0, 1, 2]), "a": States(states)})
