import numpy as np
import pytest

import fgkin
from fgkin import DataError, Factor, ModelError, PopulationCode, Variable


def test_variable_validation_and_labels():
    v = Variable("a", 3, labels=["lo", "mid", "hi"])
    assert v.state_index("mid") == 1 and v.state_index(2) == 2
    with pytest.raises(ModelError, match="'a'.*cardinality"):
        Variable("a", 0)
    with pytest.raises(ModelError, match="2 labels given for 3 states"):
        Variable("a", 3, labels=["x", "y"])
    with pytest.raises(ModelError, match="no state labelled 'top'"):
        v.state_index("top")


def test_population_code_encode_is_gaussian_normalised_and_sparse():
    pc = PopulationCode("x", -1.0, 1.0, 21)
    a = pc.encode(np.array([0.0, 0.33, -1.0, 1.0]))
    assert a.shape == (4, 21)
    np.testing.assert_allclose(a.sum(axis=1), 1.0)
    # closed form for x=0: Gaussian over centres, spacing 0.1, width 0.1
    c = np.linspace(-1, 1, 21)
    ref = np.exp(-0.5 * (c / 0.1) ** 2)
    ref[ref < 1e-4] = 0
    np.testing.assert_allclose(a[0], ref / ref.sum(), rtol=1e-12)
    assert (a > 0).sum(axis=1).max() <= 9  # sparse codes


@pytest.mark.parametrize("code", [
    PopulationCode("u", -1.0, 1.0, 21),
    PopulationCode("w", 0.0, 10.0, 50, width_factor=0.4),
    PopulationCode("n", 0.0, 1.0, 12, centres=np.linspace(0, 1, 12) ** 2, widths=0.1),
])
def test_sparse_encoding_equals_the_dense_one(code):
    """encode_sparse, scattered back into K columns, is the closed-form dense
    code: every neuron within reach, Gaussian, tails below 1e-4 of the peak
    cut, normalised; edges and centres included."""
    x = np.concatenate([np.linspace(code.low, code.high, 997), code.centres])
    idx, val, nnz = code.encode_sparse(x)
    dense = np.zeros((x.size, code.cardinality))
    for n in range(x.size):
        assert np.all(np.diff(idx[n, :nnz[n]]) > 0) and np.all(val[n, nnz[n]:] == 0)
        dense[n, idx[n, :nnz[n]]] = val[n, :nnz[n]]
    ref = np.exp(-0.5 * ((x[:, None] - code.centres[None]) / code.widths[None]) ** 2)
    ref[ref < code.tail * ref.max(axis=1, keepdims=True)] = 0.0
    ref /= ref.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(dense, ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(code.encode(x), ref, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("method,lo,hi,tol", [
    ("peak", 0.0, 10.0, 1e-9),     # exact inverse of a Gaussian code, edges included
    ("local", 2.0, 8.0, 0.03),     # windowed mean: small bias between centres
    ("mean", 2.0, 8.0, 1e-3),      # interior only: the range edges pull the mean inwards
    ("argmax", 0.0, 10.0, 0.25),   # half a spacing at most
])
def test_population_code_decode_round_trip(method, lo, hi, tol):
    rng = np.random.default_rng(0)
    pc = PopulationCode("x", 0.0, 10.0, 21)
    x = rng.uniform(lo, hi, 2000)
    xh = pc.decode(pc.encode(x), method=method)
    assert np.max(np.abs(xh - x)) <= tol + 1e-12


def test_peak_decoder_with_nonuniform_centres_is_exact():
    pc = PopulationCode("x", 0.0, 1.0, 12, centres=np.linspace(0, 1, 12) ** 2, widths=0.1)
    x = np.linspace(0.05, 0.95, 50)
    np.testing.assert_allclose(pc.decode(pc.encode(x)), x, atol=1e-9)


def test_local_decoder_ignores_a_far_second_mode_unlike_mean():
    pc = PopulationCode("x", 0.0, 10.0, 41)
    p = pc.encode([2.0])[0] * 0.7 + pc.encode([8.0])[0] * 0.3
    assert abs(pc.decode(p, "local") - 2.0) < 1e-3
    assert abs(pc.decode(p) - 2.0) < 1e-3
    assert abs(pc.decode(p, "mean") - 3.8) < 1e-3  # pulled to the weighted average


def test_population_code_range_errors_and_clip():
    pc = PopulationCode("speed", 0.0, 1.0, 5)
    with pytest.raises(DataError, match=r"'speed'.*1\.5 at row 1 is outside the range"):
        pc.encode([0.5, 1.5])
    with pytest.raises(DataError, match="row 2 .*NaN"):
        pc.encode([0.5, 0.2, np.nan])
    clipped = PopulationCode("speed", 0.0, 1.0, 5, clip=True)
    np.testing.assert_allclose(clipped.encode([1.5]), clipped.encode([1.0]))
    with pytest.raises(ModelError, match="strictly increasing"):
        pc.set_tuning(centres=[0, 0.5, 0.4, 0.8, 1.0])
    with pytest.raises(DataError, match="3 columns, expected 5"):
        pc.decode(np.ones((2, 3)))


def test_factor_ops_against_numpy():
    rng = np.random.default_rng(1)
    a = Factor(["x", "y"], rng.random((2, 3)))
    b = Factor(["y", "z"], rng.random((3, 4)))
    p = a * b
    assert p.variables == ("x", "y", "z")
    np.testing.assert_allclose(p.values, np.einsum("xy,yz->xyz", a.values, b.values))
    np.testing.assert_allclose(p.marginalize(["y"]).values, a.values @ b.values)
    np.testing.assert_allclose(p.marginalize("y", mode="max").values,
                               (a.values[:, :, None] * b.values[None]).max(axis=1))
    np.testing.assert_allclose(p.reduce({"y": 2}).values, np.outer(a.values[:, 2], b.values[2]))
    assert abs(p.normalize().values.sum() - 1) < 1e-12
    np.testing.assert_allclose(p.transpose(["z", "x", "y"]).values, p.values.transpose(2, 0, 1))


def test_factor_validation():
    with pytest.raises(ModelError, match="negative"):
        Factor(["x"], [1.0, -1.0])
    with pytest.raises(ModelError, match="NaN"):
        Factor(["x"], [1.0, np.nan])
    with pytest.raises(ModelError, match="2 axes for 1 variables"):
        Factor(["x"], np.ones((2, 2)))
    with pytest.raises(ModelError, match="appears twice"):
        Factor(["x", "x"], np.ones((2, 2)))
    with pytest.raises(ModelError, match="'y' has cardinality 3 in one factor and 2"):
        Factor(["x", "y"], np.ones((2, 3))) * Factor(["y"], np.ones(2))


def test_graph_validation_names_the_culprit():
    g = fgkin.FactorGraph()
    g.add_variable("a", 2)
    with pytest.raises(ModelError, match="duplicate variable name 'a'"):
        g.add_variable("a", 3)
    with pytest.raises(ModelError, match="unknown variable 'b'"):
        g.add_factor(["a", "b"], np.ones((2, 2)))
    g.add_variable("b", 3)
    with pytest.raises(ModelError, match="factor 'fab'.*'b' has length 2.*cardinality 3"):
        g.add_factor(["a", "b"], np.ones((2, 2)), name="fab")
    g.add_factor(["a", "b"], np.ones((2, 3)))
    assert g.is_tree()
    g.add_factor(["b", "a"], np.ones((3, 2)))
    assert not g.is_tree()
    G = g.to_networkx()
    assert G.number_of_nodes() == 4 and G.number_of_edges() == 4


def test_draw_puts_every_node_on_the_axes():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = fgkin.FactorGraph()
    for n in "abc":
        g.add_variable(n, 2)
    g.add_factor(["a", "b"], np.ones((2, 2)))
    g.add_factor(["b", "c"], np.ones((2, 2)))
    fig, ax = plt.subplots()
    assert g.draw(ax) is ax
    labels = sorted(t.get_text() for t in ax.texts)
    assert labels == ["a", "b", "c"]
    from matplotlib.collections import PathCollection

    n_points = sum(len(c.get_offsets()) for c in ax.collections if isinstance(c, PathCollection))
    assert n_points == 5  # 3 variables + 2 factors
    plt.close(fig)


# ----------------------------------------------------------------------------- issue 13: validation
@pytest.mark.parametrize("card", [np.nan, np.inf, -np.inf, None, "3", True, 2.5, 0, -1, [2]])
def test_variable_cardinality_must_be_a_positive_integer(card):
    with pytest.raises(fgkin.ModelError, match="'a': cardinality must be a positive integer"):
        fgkin.Variable("a", card)


def test_variable_accepts_integral_numbers_and_checks_labels():
    assert fgkin.Variable("a", np.int64(3)).cardinality == 3
    assert fgkin.Variable("a", 3.0).cardinality == 3
    with pytest.raises(fgkin.ModelError, match="label 'x' is given to two states"):
        fgkin.Variable("a", 2, ["x", "x"])
    with pytest.raises(fgkin.ModelError, match="not one string"):
        fgkin.Variable("a", 2, "xy")


@pytest.mark.parametrize("state", ["on", np.nan, np.inf, None, 1.5, "1", [1]])
def test_state_index_errors_are_model_errors(state):
    v = fgkin.Variable("a", 3)
    with pytest.raises(fgkin.ModelError, match="'a'"):
        v.state_index(state)


@pytest.mark.parametrize("kw,msg", [
    ({"tail": 2.0}, r"tail must be in \[0, 1\]"), ({"tail": -0.1}, "tail"), ({"tail": np.nan}, "tail"),
    ({"tail": None}, "tail"), ({"width_factor": 0.0}, "width_factor"), ({"width_factor": np.inf}, "width_factor"),
    ({"low": None}, "low"), ({"high": "x"}, "high"), ({"low": np.nan}, "low"), ({"n_neurons": np.nan}, "cardinality"),
    ({"n_neurons": 1}, "at least 2 neurons"), ({"centres": ["a"] * 5}, "centres"), ({"widths": "w"}, "widths"),
])
def test_population_code_parameters_are_validated(kw, msg):
    args = {"low": 0.0, "high": 1.0, "n_neurons": 5} | kw
    with pytest.raises(fgkin.ModelError, match=msg):
        fgkin.PopulationCode("x", args.pop("low"), args.pop("high"), args.pop("n_neurons"), **args)


def test_tail_2_no_longer_encodes_to_nan_and_tail_0_is_dense():
    with pytest.raises(fgkin.ModelError, match="tail"):
        fgkin.PopulationCode("x", 0, 1, 5, tail=2.0)
    c = fgkin.PopulationCode("x", 0, 1, 9, tail=0.0)
    x = np.array([0.0, 0.3, 1.0])
    dense = c.encode(x)
    assert np.all(dense > 0) and np.allclose(dense.sum(axis=1), 1)
    idx, val, nnz = c.encode_sparse(x)
    assert np.all(nnz == 9)
    for n in range(3):
        np.testing.assert_allclose(val[n, :9], dense[n, idx[n, :9]], rtol=1e-12)


def test_decoder_names_and_arguments_are_validated():
    c = fgkin.PopulationCode("x", 0, 1, 5)
    b = c.encode([0.4])
    with pytest.raises(fgkin.ModelError, match="decode method must be one of"):
        c.decode(b, "median")
    with pytest.raises(fgkin.ModelError, match="window"):
        c.decode(b, "local", window=-1)
    with pytest.raises(fgkin.DataError, match="numbers"):
        c.decode([["a"] * 5])
    with pytest.raises(fgkin.DataError, match="shape"):
        c.decode(np.ones((1, 1, 5)))
    with pytest.raises(fgkin.DataError, match="numbers"):
        c.encode(["a"])
