"""Unreachable targets: the generator, the models' reachability scores, and per-row handling of
targets outside the learned range."""

import warnings

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

import fgkin
from fgkin_robots import ArmIK, KNNRegressor, OutOfRangeWarning, PlanarArm, UnreachableError
from fgkin_robots.reachability import reachability_mix, reachable

ARM = PlanarArm()


@pytest.fixture(scope="module")
def train():
    return ARM.babble(40000, seed=61)


def test_reachable_agrees_with_the_analytic_inverse():
    rng = np.random.default_rng(62)
    poses = np.column_stack([rng.uniform(-55, 55, 400), rng.uniform(-55, 55, 400), rng.uniform(-4, 5, 400)])
    poses[:100] = ARM.forward(rng.uniform([-1.5, 0.05, -3.0], [1.5, 2.8, 1.5], (100, 3)))
    mask = reachable(ARM, poses)
    for p, ok in zip(poses, mask):
        try:
            t = ARM.inverse(p[None])[0]
            # the analytic inverse wraps theta3; the babbling's alpha is the unwrapped sum of the joints
            got = bool(np.isclose(t.sum(), p[2]))
        except UnreachableError:
            got = False
        assert got == ok, p
    assert mask[:100].all() and 0 < mask[100:].mean() < 0.5


def test_the_mix_has_what_it_says():
    mix = reachability_mix(ARM, 600, seed=63)
    assert len(mix) == 600 and set(mix.kind) == {"reachable", "beyond reach", "inner hole", "orientation"}
    np.testing.assert_array_equal(mix.reachable, mix.kind == "reachable")
    assert (mix.kind == "reachable").sum() == 300
    wrist = np.hypot(mix.x - 10 * np.cos(mix.alpha), mix.y - 10 * np.sin(mix.alpha))
    assert wrist[mix.kind == "beyond reach"].min() >= 41.0 and wrist[mix.kind == "inner hole"].max() <= 6.26 - 1.0
    orient = mix[mix.kind == "orientation"]
    assert reachable(ARM, np.column_stack([orient.x, orient.y, np.zeros(len(orient))])).mean() < 1   # positions
    np.testing.assert_array_equal(reachability_mix(ARM, 50, seed=1), reachability_mix(ARM, 50, seed=1))


@pytest.mark.parametrize("structure,K", [("decoupled", 30), ("full", 30), ("markov", 25)])
def test_reachability_score_separates_reachable_from_unreachable(train, structure, K):
    ik = ArmIK(K, structure).fit(train)
    mix = reachability_mix(ARM, 1200, seed=64)
    X = mix[list(ARM.pose)].to_numpy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OutOfRangeWarning)
        score = ik.score_samples(X)
        pred, std = ik.predict(X, return_std=True)
    auc = roc_auc_score(mix.reachable, np.where(np.isfinite(score), score, -1e300))
    assert auc >= 0.99, auc
    # the two examples score below 99% of the reachable targets
    bad = ik.score_samples([[5.0, 5.0, 1.0], [45.0, 45.0, 0.0]])
    assert np.all(bad < np.quantile(score[mix.reachable.to_numpy()], 0.01)), bad
    # every answered row has a finite, positive std; flagged rows are NaN in both
    flagged = ik.outside_range(X)
    assert np.all(np.isnan(pred[flagged])) and np.all(np.isfinite(pred[~flagged]))
    assert np.all(std[~flagged] > 0) and np.all(np.isnan(std[flagged]))


def test_targets_near_the_range_are_answered_and_far_ones_flagged_per_row(train):
    ik = ArmIK(30, "decoupled").fit(train)
    code = ik.model_.codes_["y"]
    query = ARM.babble(300, seed=65)[list(ARM.pose)].to_numpy()
    query = query[~ik.outside_range(query)]
    alone = ik.predict(query)
    batch = query.copy()
    batch[3, 1] = code.high + 0.01                        # just beyond the babbled range: answered
    batch[7, 1] = code.high + 0.6 * code.widths[-1]       # within a code width: answered
    batch[11] = [80.0, 0.0, 0.0]                         # far outside the babbled box: flagged
    with pytest.warns(OutOfRangeWarning, match="1 of .* row 11"):
        got = ik.predict(batch)
    assert np.isnan(got[11]).all() and np.isfinite(np.delete(got, 11, axis=0)).all()
    keep = np.setdiff1d(np.arange(len(batch)), [3, 7, 11])
    np.testing.assert_allclose(got[keep], alone[keep], rtol=0, atol=1e-12)   # no other row changes
    np.testing.assert_array_equal(ik.outside_range(batch), np.arange(len(batch)) == 11)
    with pytest.raises(fgkin.DataError, match="row 11"):
        ik.set_params(strict=True).predict(batch)
    with pytest.raises(ValueError, match="NaN"):
        ik.set_params(strict=False).predict(np.array([[np.nan, 20.0, 0.0]]))
    knn = KNNRegressor(ARM.pose, ARM.joints).fit(train)
    with pytest.warns(OutOfRangeWarning):
        k = knn.predict(batch)
    assert np.isnan(k[11]).all() and np.isfinite(np.delete(k, 11, axis=0)).all()
