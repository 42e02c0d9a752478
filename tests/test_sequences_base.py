"""The demonstration container and the sequence-learner base class."""

import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone

from fgkin import DataError, NotFittedError
from fgkin_robots.sequences import Demonstrations, MeanTrajectory, UnsupportedConditioningError, trajectory_nrmse


def _ramps():
    # demo i: x = a_i * s, y = 1 - s, with different lengths and durations
    out = []
    for a, n in ((1.0, 11), (2.0, 21), (3.0, 6)):
        s = np.linspace(0, 1, n)
        out.append(np.column_stack([a * s, 1 - s]))
    return out


def test_resample_matches_closed_form():
    d = Demonstrations(_ramps(), dims=["x", "y"])
    r = d.resample(5)
    s = np.linspace(0, 1, 5)
    for i, a in enumerate((1.0, 2.0, 3.0)):
        np.testing.assert_allclose(r[i, :, 0], a * s, atol=1e-12)
        np.testing.assert_allclose(r[i, :, 1], 1 - s, atol=1e-12)
    np.testing.assert_allclose(d.mean(5)[:, 0], 2.0 * s, atol=1e-12)


def test_frame_round_trip():
    rng = np.random.default_rng(0)
    times = [np.cumsum(rng.uniform(0.01, 0.02, 8)), np.cumsum(rng.uniform(0.01, 0.02, 5))]
    d = Demonstrations([rng.normal(size=(8, 2)), rng.normal(size=(5, 2))], times, ["a", "b"])
    f = d.to_frame()
    assert list(f.columns) == ["demo", "t", "phase", "a", "b"]
    e = Demonstrations.from_frame(f)
    assert e.dims == ("a", "b") and e.lengths == (8, 5)
    for i in range(2):
        np.testing.assert_array_equal(e[i], d[i])
        np.testing.assert_array_equal(e.times[i], d.times[i])


@pytest.mark.parametrize("make, match", [
    (lambda: Demonstrations([np.zeros((4, 2))]), "at least 2"),
    (lambda: Demonstrations([np.zeros((4, 2)), np.zeros((4, 3))]), "demo 1: 3 dimensions"),
    (lambda: Demonstrations([np.zeros((4, 2)), np.zeros((1, 2))]), "demo 1: 1 sample"),
    (lambda: Demonstrations([np.zeros((4, 2)), np.array([[0, 0], [0, np.nan], [1, 1]])]), "demo 1 row 1"),
    (lambda: Demonstrations([np.zeros((3, 1)), np.zeros((3, 1))], [[0, 1, 2], [0, 2, 2]]), "demo 1 row 2"),
    (lambda: Demonstrations([np.zeros((3, 1)), np.zeros((3, 1))], dims=["a", "b"]), "2 dimension names"),
    (lambda: Demonstrations.from_frame(pd.DataFrame({"demo": [0, 0], "x": [1.0, 2.0]})), "no column 't'"),
])
def test_bad_demonstrations_are_named(make, match):
    with pytest.raises(DataError, match=match):
        make()


def test_mean_baseline_contract():
    m = MeanTrajectory(n_grid=101, shift_to_start=False)
    with pytest.raises(NotFittedError):
        m.generate()
    demos = _ramps()
    assert m.fit(demos) is m
    g = m.generate(11)
    assert list(g.columns) == ["phase", "t", "x0", "x1", "x0_std", "x1_std"]
    np.testing.assert_allclose(g["x0"], 2.0 * np.linspace(0, 1, 11), atol=1e-12)
    np.testing.assert_allclose(g["x0_std"], np.std([1.0, 2.0, 3.0]) * np.linspace(0, 1, 11), atol=1e-12)
    with pytest.raises(UnsupportedConditioningError, match="cannot condition on start"):
        m.generate(start=[0.0, 0.0])
    shifted = clone(m).set_params(shift_to_start=True).fit(demos).generate(11, start=[0.5, 1.0])
    np.testing.assert_allclose(shifted["x0"], 0.5 + 2.0 * np.linspace(0, 1, 11), atol=1e-12)
    # the mean of three ramps scores its own error against each ramp: |a - 2| * rms(s) / a
    s = np.linspace(0, 1, 10001)
    expected = np.mean([abs(a - 2.0) * np.sqrt(np.mean(s ** 2)) / a / 2 for a in (1.0, 2.0, 3.0)])
    assert abs(m.score([np.column_stack([a * s, 1 - s]) for a in (1.0, 2.0, 3.0)]) - expected) < 1e-4


def test_trajectory_nrmse_closed_form():
    r = np.column_stack([np.linspace(0, 2, 5), np.zeros(5)])
    g = r + np.array([0.2, 0.1])
    assert trajectory_nrmse(r, g) == pytest.approx((0.2 / 2 + 0.1 / 1) / 2)


def test_interp_columns_is_np_interp_per_column():
    from fgkin_robots.sequences._interp import interp_columns

    rng = np.random.default_rng(11)
    x = np.sort(rng.uniform(0, 1, 15))
    y = rng.normal(size=(15, 3, 2))
    xn = np.concatenate([rng.uniform(-0.2, 1.2, 40), x, [x[0], x[-1]]])   # beyond the ends and on every abscissa
    out = interp_columns(xn, x, y)
    assert out.shape == (xn.size, 3, 2)
    for a in range(3):
        for b in range(2):
            np.testing.assert_allclose(out[:, a, b], np.interp(xn, x, y[:, a, b]), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(out[40:55], y)   # exact on the abscissae (the constrained ends stay exact)
    np.testing.assert_array_equal(interp_columns([0.3, 2.0], [1.0], [[4.0, 5.0]]), [[4.0, 5.0], [4.0, 5.0]])


def test_trajectory_nrmse_validates_its_arrays():
    ref = np.column_stack([np.linspace(0.0, 10.0, 5), np.zeros(5)])
    # against the definition: per-dimension RMSE over the range (1 for a flat one), averaged
    assert trajectory_nrmse(ref, ref + [1.0, 0.5]) == pytest.approx((1.0 / 10.0 + 0.5) / 2)
    with pytest.raises(DataError, match="5 samples, generated 4"):
        trajectory_nrmse(ref, ref[:4])
    bad = ref.copy()
    bad[2, 1] = np.nan
    with pytest.raises(DataError, match="generated trajectory row 2"):
        trajectory_nrmse(ref, bad)
    with pytest.raises(DataError, match="reference trajectory row 2"):
        trajectory_nrmse(bad, ref)
    with pytest.raises(DataError, match="2 dimensions, generated 3"):
        trajectory_nrmse(ref, np.zeros((5, 3)))


def _named_frame():
    # two demos with string keys, interleaved in the frame, and a text column that is not a dimension
    return pd.DataFrame({"demo": ["alice1", "bob1", "alice1", "bob1", "alice1", "bob1"],
                         "t": [0.0, 0.0, 0.1, 0.1, 0.2, 0.2], "subject": ["a", "b"] * 3,
                         "q": [0.0, 5.0, 0.5, 5.5, 1.0, 6.0]})


def test_from_frame_takes_numeric_columns_and_names_demos_by_key_and_frame_row():
    d = Demonstrations.from_frame(_named_frame())
    assert d.dims == ("q",)
    np.testing.assert_array_equal(d[0][:, 0], [0.0, 0.5, 1.0])          # alice1's rows, in frame order
    np.testing.assert_array_equal(d[1][:, 0], [5.0, 5.5, 6.0])
    f = _named_frame()
    f.loc[3, "t"] = -1.0                                                 # bob1's second sample (frame row 3)
    with pytest.raises(DataError, match=r"demo 'bob1' row 1 \(frame row 3\): time -1 does not increase"):
        Demonstrations.from_frame(f)
    f = _named_frame()
    f.loc[4, "q"] = np.nan
    with pytest.raises(DataError, match=r"demo 'alice1' row 2 \(frame row 4\): NaN or infinite value in 'q'"):
        Demonstrations.from_frame(f)
    with pytest.raises(DataError, match=r"demo 'alice1' row 0 \(frame row 0\): column 'subject' is not numeric"):
        Demonstrations.from_frame(_named_frame(), dims=["q", "subject"])
    f = _named_frame().assign(demo=[7, 8, 7, 8, 7, 8], q=[0.0, 1.0, 2.0, np.inf, 3.0, 4.0])
    with pytest.raises(DataError, match=r"^demo 8 row 1 \(frame row 3\)"):   # plain values, no np.int64(...)
        Demonstrations.from_frame(f)
    with pytest.raises(DataError, match="no numeric dimension"):
        Demonstrations.from_frame(_named_frame()[["demo", "t", "subject"]])


def test_as_demonstrations_honours_dims_of_demonstrations():
    from fgkin_robots.sequences import as_demonstrations

    d = Demonstrations([np.arange(6.0).reshape(3, 2), np.ones((3, 2))], dims=["a", "b"])
    e = as_demonstrations(d, dims=["b", "a"])
    assert e.dims == ("b", "a")
    np.testing.assert_array_equal(e[0], d[0][:, ::-1])
    assert as_demonstrations(d, dims=["a", "b"]) is d
    with pytest.raises(DataError, match=r"no dimension\(s\) \['c'\]"):
        as_demonstrations(d, dims=["c"])
