"""One contract suite over every registered sequence learner (as scikit-learn's check_estimator does).

Each learner runs with its spec's ``test_params`` (small and fast). Learners
registered later (DRAMA, MTRNN, the [pbd-bench] anchors when installed) get
the same checks.
"""

import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone

from fgkin import DataError, FgkinError, NotFittedError
from fgkin_robots import OutOfRangeWarning
from fgkin_robots.sequences import UnsupportedConditioningError, registered_learners
from fgkin_robots.sequences.anchors import register_anchors

register_anchors()  # the anchors join the suite where their packages are installed
SPECS = registered_learners()
CONDITIONINGS = ("start", "goal", "via", "context")


def _demos(seed=0, n_demos=4, n=60):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_demos):
        s = np.linspace(0, 1, n + int(rng.integers(0, 10)))
        out.append(np.column_stack([np.sin(2 * s) + 0.05 * rng.normal(), s ** 2 + 0.05 * rng.normal()]))
    return out


def _make(name):
    spec = SPECS[name]
    return spec.factory(**spec.test_params)


@pytest.fixture(scope="module")
def fitted():
    """Each learner fitted once on the shared demonstrations (the fit-dependent checks reuse it)."""
    return {name: _make(name).fit(_demos()) for name in SPECS}


@pytest.mark.parametrize("name", list(SPECS))
def test_fit_returns_self_and_sets_fitted_attributes(name, fitted):
    m = _make(name)
    assert m.fit(_demos()) is m
    assert m.dims_ == ("x0", "x1") and m.n_dims_ == 2
    learned = [k for k in vars(m) if k.endswith("_") and not k.startswith("_")]
    assert learned  # learned state lives in trailing-underscore attributes


@pytest.mark.parametrize("name", list(SPECS))
def test_constructor_params_round_trip(name):
    m = _make(name)
    params = m.get_params()
    c = clone(m)
    assert type(c) is type(m) and c.get_params() == params
    assert not [k for k in vars(c) if k.endswith("_")]  # a clone is unfitted
    assert m.set_params(**params) is m


@pytest.mark.parametrize("name", list(SPECS))
def test_generate_before_fit_is_not_fitted_error(name):
    with pytest.raises(NotFittedError):
        _make(name).generate(10)
    with pytest.raises(NotFittedError):
        _make(name).score(_demos())


@pytest.mark.parametrize("name", list(SPECS))
def test_output_frame_columns(name, fitted):
    m = fitted[name]
    g = m.generate(25)
    expected = ["phase", "t", "x0", "x1"] + (["x0_std", "x1_std"] if m.has_std else [])
    assert list(g.columns) == expected
    assert len(g) == 25
    np.testing.assert_allclose(g["phase"], np.linspace(0, 1, 25))
    assert np.all(np.isfinite(g.to_numpy()))
    if m.has_std:
        assert (g[["x0_std", "x1_std"]] >= 0).all().all()
    assert len(m.generate()) == m.n_steps_


@pytest.mark.parametrize("name", list(SPECS))
def test_generate_and_score_store_nothing(name, fitted):
    m = fitted[name]
    before = {k: v for k, v in vars(m).items()}
    m.generate(15)
    s = m.score(_demos(1))
    assert np.isfinite(s) and s >= 0
    assert set(vars(m)) == set(before)


@pytest.mark.parametrize("name", list(SPECS))
def test_deterministic_under_fixed_settings(name):
    a = _make(name).fit(_demos(2)).generate(30)
    b = _make(name).fit(_demos(2)).generate(30)
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.parametrize("name", list(SPECS))
def test_frame_input_equals_array_input(name):
    demos = _demos(3)
    frame = pd.concat([pd.DataFrame({"demo": i, "t": np.arange(len(a)) / 100.0, "x0": a[:, 0], "x1": a[:, 1]})
                       for i, a in enumerate(demos)])
    a = _make(name).fit(demos).generate(20)
    b = _make(name).fit(frame).generate(20)
    pd.testing.assert_frame_equal(a, b)


@pytest.mark.parametrize("name", list(SPECS))
def test_bad_input_raises_fgkin_errors(name, fitted):
    m = _make(name)
    bad = _demos()
    bad[1] = bad[1].copy()
    bad[1][3, 0] = np.nan
    with pytest.raises(DataError, match="demo 1 row 3"):
        m.fit(bad)
    with pytest.raises(DataError, match="at least"):
        m.fit(_demos()[:1])
    f = fitted[name]
    with pytest.raises(DataError, match="n_steps"):
        f.generate(1)
    if "start" in f.supports:
        with pytest.raises(DataError, match="start"):
            f.generate(10, start=[0.0, 0.0, 0.0])
        with pytest.raises(DataError, match="not finite"):
            f.generate(10, start=[np.nan, 0.0])
    if "via" in f.supports:
        with pytest.raises(DataError, match="outside"):
            f.generate(10, via=[(1.5, [0.0, 0.0])])
    with pytest.raises(DataError, match="dimensions"):
        f.score([np.zeros((10, 3)), np.ones((10, 3))])


@pytest.mark.parametrize("name", list(SPECS))
def test_unsupported_conditioning_is_refused_never_ignored(name, fitted):
    m = fitted[name]
    values = {"start": [0.0, 0.0], "goal": [0.0, 0.0], "via": [(0.5, [0.0, 0.0])], "context": "ctx"}
    for c in CONDITIONINGS:
        if c in m.supports:
            continue
        with pytest.raises(UnsupportedConditioningError, match=f"cannot condition on {c}"):
            m.generate(10, **{c: values[c]})
        assert issubclass(UnsupportedConditioningError, FgkinError)


@pytest.mark.parametrize("name", list(SPECS))
def test_supported_start_and_goal_move_the_ends(name, fitted):
    m = fitted[name]
    base = m.generate(30)[["x0", "x1"]].to_numpy()
    for c, row in (("start", 0), ("goal", -1)):
        if c not in m.supports:
            continue
        target = base[row] + np.array([0.03, -0.02])
        g = m.generate(30, **{c: target})[["x0", "x1"]].to_numpy()
        # conditioning moves that end towards the target
        assert np.linalg.norm(g[row] - target) < np.linalg.norm(base[row] - target)


def _at(frame, s, dims=("x0", "x1")):
    return np.array([np.interp(s, frame["phase"], frame[d]) for d in dims])


@pytest.mark.parametrize("name", list(SPECS))
def test_supported_via_is_honoured(name, fitted):
    m = fitted[name]
    if "via" not in m.supports:
        pytest.skip(f"{name} does not condition on via")
    demos = _demos()
    R = np.stack([np.array([np.interp(0.5, np.linspace(0, 1, len(a)), a[:, k]) for k in range(2)]) for a in demos])
    target = R[0]                                  # where one demonstration was half way: inside the data
    span = np.ptp(np.concatenate(demos), axis=0)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", OutOfRangeWarning)   # a reachable via must not warn
        g = m.generate(41, via=[(0.5, target)])
    assert np.all(np.abs(_at(g, 0.5) - target) <= 0.05 * span), (_at(g, 0.5), target)


@pytest.mark.parametrize("name", list(SPECS))
def test_far_start_is_reached_or_refused_never_clipped_silently(name, fitted):
    m = fitted[name]
    if "start" not in m.supports:
        pytest.skip(f"{name} does not condition on start")
    starts = np.array([a[0] for a in _demos()])
    far = starts.max(axis=0) + 5 * starts.std(axis=0)        # 5 sigma of the demos' starts beyond the extreme
    span = np.ptp(np.concatenate(_demos()), axis=0)
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            g = m.generate(30, start=far)
        except FgkinError:
            return                                          # refused with a clear error
    warned = [w for w in caught if issubclass(w.category, OutOfRangeWarning)]
    reached = np.all(np.abs(g[["x0", "x1"]].to_numpy()[0] - far) <= 0.05 * span)
    assert reached or (warned and "start" in str(warned[0].message)), (g.iloc[0], far)
