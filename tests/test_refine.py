"""IK refinement on a learned forward model (fgkin_robots.refine)."""

import copy

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots import ArmIK, KNNRegressor, Omnibot, PlanarArm, nrmse
from fgkin_robots.models import rows_in_range
from fgkin_robots.refine import refine_inverse

ARM = PlanarArm()
LO = np.array([a for a, _ in ARM.joint_limits])
HI = np.array([b for _, b in ARM.joint_limits])


def _arm_queries(n, seed):
    rng = np.random.default_rng(seed)
    # keep away from the joint limits and the stretched arm, where a step may be clipped
    t = LO + 0.05 * (HI - LO) + 0.9 * (HI - LO) * rng.random((n, 3))
    t[:, 1] = np.maximum(t[:, 1], 0.3)
    return t, ARM.forward(t)


def test_gauss_newton_on_the_exact_forward_model_recovers_the_closed_form_inverse():
    truth, poses = _arm_queries(200, 0)
    start = truth + np.random.default_rng(1).normal(0, 0.05, truth.shape)   # about one K=50 spacing off
    x, res = refine_inverse(ARM.forward, start, poses, LO, HI, n_iter=8, damping=1e-9, max_step=0.1,
                            fd_step=1e-6, target_scale=[100.0, 100.0, 10.0])
    np.testing.assert_allclose(x, ARM.inverse(poses), atol=1e-6)
    assert res.max() < 1e-7
    # fewer steps leave a larger error: each step really moves towards the solution
    x1, res1 = refine_inverse(ARM.forward, start, poses, LO, HI, n_iter=1, damping=1e-9, max_step=0.1,
                              fd_step=1e-6, target_scale=[100.0, 100.0, 10.0])
    assert np.abs(x1 - truth).max() < np.abs(start - truth).max() and res1.max() > res.max()


def test_one_step_solves_a_linear_forward_model():
    bot = Omnibot()   # wheels -> body velocity is linear, so the undamped step is the exact inverse
    q = np.random.default_rng(2).uniform(-400, 400, (50, 3))
    v = bot.forward(q)
    x, res = refine_inverse(bot.forward, np.zeros_like(q), v, [-500] * 3, [500] * 3, n_iter=1, damping=0.0,
                            max_step=1.0, fd_step=1e-3)
    np.testing.assert_allclose(x, q, atol=1e-6)
    assert res.max() < 1e-9


def test_steps_are_capped_and_stay_inside_the_bounds():
    bot = Omnibot()
    q = np.array([[400.0, -300.0, 100.0]])
    lo, hi = np.full(3, -500.0), np.full(3, 500.0)
    x, _ = refine_inverse(bot.forward, np.zeros((1, 3)), bot.forward(q), lo, hi, n_iter=1, damping=0.0,
                          max_step=0.1, fd_step=1e-3)
    # the step is shortened so that no input moves more than 10% of its range; the direction is kept
    assert np.abs(x).max() == pytest.approx(100.0)
    np.testing.assert_allclose(x / np.abs(x).max(), q / np.abs(q).max(), atol=1e-6)
    # a target beyond reach ends on the bound
    far = bot.forward(np.array([[900.0, 0.0, 0.0]]))
    x, res = refine_inverse(bot.forward, np.zeros((1, 3)), far, lo, hi, n_iter=20, damping=0.0, max_step=1.0,
                            fd_step=1e-3)
    assert x[0, 0] == 500.0 and np.all((x >= lo) & (x <= hi)) and res[0] > 0


def test_refine_inverse_errors_name_the_problem():
    f = ARM.forward
    t, p = _arm_queries(5, 3)
    bad = t.copy()
    bad[3, 2] = np.nan
    with pytest.raises(DataError, match="start row 3 column 2"):
        refine_inverse(f, bad, p, LO, HI)
    with pytest.raises(DataError, match="5 start rows but 4 target rows"):
        refine_inverse(f, t, p[:4], LO, HI)
    with pytest.raises(DataError, match="low < high"):
        refine_inverse(f, t, p, HI, LO)
    with pytest.raises(DataError, match="target_scale"):
        refine_inverse(f, t, p, LO, HI, target_scale=[1.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="n_iter"):
        refine_inverse(f, t, p, LO, HI, n_iter=-1)
    with pytest.raises(ValueError, match="refine"):
        ArmIK(15, "decoupled", refine=1.5).fit(ARM.babble(1000))
    elbow_up = PlanarArm(joint_limits=((-1.5, 1.5), (-2.5, -0.2), (-3.0, 1.5))).babble(3000, seed=4)
    ik = ArmIK(10, "decoupled", refine=1).fit(elbow_up)
    with pytest.raises(DataError, match="elbow_down=True.*theta2"):
        ik.predict(elbow_up[list(ARM.pose)].to_numpy()[:5])


@pytest.fixture(scope="module")
def babbling():
    return ARM.babble(60000, seed=31), ARM.babble(1000, seed=32)


def test_refined_arm_ik_beats_its_start_and_the_knn(babbling):
    """The README's arm claim at the quick benchmark's scale (60,000 samples,
    K = 30): the BP answer refined on the learned forward model is below the
    validated kNN on every joint, and far below the unrefined BP answer."""
    train, test = babbling
    truth, query = test[list(ARM.joints)].to_numpy(), test[list(ARM.pose)].to_numpy()
    ik = ArmIK(30, "decoupled", refine=3).fit(train)
    pred, info = ik.predict(query, return_info=True)
    refined = nrmse(truth, pred)
    plain_pred = ArmIK(30, "decoupled").fit(train).predict(query)
    plain = nrmse(truth, plain_pred)
    knn = nrmse(truth, KNNRegressor(ARM.pose, ARM.joints).fit(train).predict(query))
    assert np.all(refined < knn), (refined, knn)
    assert np.all(refined < 0.6 * plain), (refined, plain)
    assert info["residual"].shape == (len(query),) and np.median(info["residual"]) < 1e-3
    # elbow-down kept, and the gripper (analytic FK of the answers) much closer to the targets
    assert pred[:, 1].min() >= 0.0
    miss = lambda p: np.median(np.hypot(*(ARM.forward(p)[:, :2] - query[:, :2]).T))
    assert miss(pred) < 0.7 * miss(plain_pred), (miss(pred), miss(plain_pred))


def test_refined_answers_do_not_depend_on_the_batch(babbling):
    train, test = babbling
    query = test[list(ARM.pose)].to_numpy()
    ik = ArmIK(15, "full", refine=2).fit(train)
    whole = ik.predict(query)
    np.testing.assert_allclose(ik.predict(query[7:19]), whole[7:19], rtol=0, atol=1e-12)
    assert hasattr(ik, "forward_") and ik.forward_.n_states == 15


def test_forward_width_candidates_are_chosen_on_validation(babbling):
    train, _ = babbling
    ik = ArmIK(15, "decoupled", refine=1, forward_widths=((0.5, 1.5), 2.5)).fit(train)
    scores = ik.forward_.validation_nrmse_
    assert set(scores) == {0.5, 1.5} and ik.forward_.width_factor_ == min(scores, key=scores.get)


@pytest.mark.parametrize("structure", ["full", "markov"])
def test_refinement_improves_every_structure(babbling, structure):
    train, test = babbling
    truth, query = test[list(ARM.joints)].to_numpy(), test[list(ARM.pose)].to_numpy()
    ik = ArmIK(25, structure, refine=2).fit(train)
    refined = nrmse(truth, ik.predict(query))
    ik.refine = 0                      # the same fitted model, its BP answer alone
    plain_pred, info = ik.predict(query, return_info=True)
    plain = nrmse(truth, plain_pred)
    assert info["residual"] is None and not hasattr(ik, "residual_")
    assert np.all(refined < 0.8 * plain), (refined, plain)


def test_refined_omnibot_ik_and_refine_needs_the_forward_model():
    from fgkin import NotFittedError
    from fgkin_robots import OmnibotIK

    bot = Omnibot()
    train, test = bot.babble(50000, seed=41), bot.babble(500, seed=42)
    ik = OmnibotIK(15, refine=2).fit(train)
    test = test[rows_in_range(ik.codes_, test, bot.body)]
    truth = test[list(bot.wheels)].to_numpy()
    refined, info = ik.predict(test[list(bot.body)], return_info=True)     # DataFrame in, DataFrame out
    assert list(refined.columns) == list(bot.wheels) and info["residual"].shape == (len(test),)
    ik.refine = 0
    plain = ik.predict(test[list(bot.body)].to_numpy())
    assert np.all(nrmse(truth, refined.to_numpy()) < 0.8 * nrmse(truth, plain))
    assert not hasattr(ik.fit(train), "forward_")   # refit without refine: no forward model from before
    unrefined = OmnibotIK(15).fit(train)
    np.testing.assert_allclose(unrefined.predict(test[list(bot.body)].to_numpy()), plain)  # same BP answer
    unrefined.refine = 1
    with pytest.raises(NotFittedError, match="fit with refine"):
        unrefined.predict(test[list(bot.body)].to_numpy())
    arm = ArmIK(10, "decoupled").fit(ARM.babble(3000, seed=5))
    arm.refine = 1
    with pytest.raises(NotFittedError, match="fit with refine"):
        arm.predict(ARM.babble(3, seed=6)[list(ARM.pose)])


def test_refinement_is_never_worse_than_its_start_on_the_forward_model():
    """Small data (the issue's 20,000-sample case at K = 50 scaled down): every query's
    learned-forward residual after the monotone steps is at most its residual at the
    BP answer; without the acceptance test some queries get worse."""
    train = ARM.babble(8000, seed=71)
    test = ARM.babble(400, seed=72)
    ik = ArmIK(30, "decoupled", refine=3).fit(train)
    query = test[list(ARM.pose)].to_numpy()
    query = query[~ik.outside_range(query)]
    fk = ik.forward_
    scale = np.array([fk.codes_[c].high - fk.codes_[c].low for c in ARM.pose])
    start = ik.model_.predict(query)
    lo = np.array([fk.codes_[c].low for c in ARM.joints])
    start_res = np.linalg.norm((fk.predict(np.clip(start, lo, None)) - query) / scale, axis=1)
    pred, info = ik.predict(query, return_info=True)
    assert np.all(info["residual"] <= start_res + 1e-12)
    np.testing.assert_allclose(info["residual"], np.linalg.norm((fk.predict(pred) - query) / scale, axis=1),
                               rtol=1e-9, atol=1e-12)
    from fgkin_robots.refine import refine_on

    _, free = refine_on(fk, start, query, 3, low=ik._refine_low(), monotone=False)
    assert np.any(free > start_res + 1e-6)


# -- refinement on local affine fits of the babbling (LocalLinearModel, refine_local) ----------------------------

def test_local_fit_equals_per_row_least_squares_and_is_exact_on_affine_data():
    from fgkin_robots.refine import LocalLinearModel

    rng = np.random.default_rng(81)
    X = rng.uniform(-2.0, 3.0, (400, 3))
    Y = np.column_stack([np.sin(X[:, 0]) * X[:, 1], X[:, 2] ** 2])
    m = LocalLinearModel(9).fit(X, Y)
    q = rng.uniform(-1.0, 2.0, (25, 3))
    y, jac = m.linearise(q)
    # plain numpy twin: the 9 nearest rows by brute force (range-scaled distance), one lstsq per query
    span = X.max(0) - X.min(0)
    for n in range(len(q)):
        near = np.argsort(np.linalg.norm((X - q[n]) / span, axis=1))[:9]
        A = np.column_stack([np.ones(9), X[near] - q[n]])
        coef = np.linalg.lstsq(A, Y[near], rcond=None)[0]
        np.testing.assert_allclose(y[n], coef[0], rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(jac[n], coef[1:].T, rtol=1e-6, atol=1e-8)
    # affine data: every local fit is the map itself
    W, b = rng.normal(size=(2, 3)), rng.normal(size=2)
    lin = LocalLinearModel(6).fit(X, X @ W.T + b)
    y, jac = lin.linearise(q)
    np.testing.assert_allclose(y, q @ W.T + b, atol=1e-9)
    np.testing.assert_allclose(jac, np.broadcast_to(W, (len(q), 2, 3)), atol=1e-9)
    np.testing.assert_allclose(lin.predict(q), y)


def test_local_fit_jacobian_matches_the_arm_and_errors_name_the_problem():
    from fgkin import NotFittedError
    from fgkin_robots.refine import LocalLinearModel

    train = ARM.babble(30000, seed=82)
    m = LocalLinearModel(8).fit(train[list(ARM.joints)], train[list(ARM.pose)])
    t, p = _arm_queries(200, 83)
    y, jac = m.linearise(t)
    assert np.sqrt(np.mean(np.sum((y[:, :2] - p[:, :2]) ** 2, axis=1))) < 0.2     # cm, from the data alone
    fd = np.stack([(ARM.forward(t + 1e-6 * e) - ARM.forward(t - 1e-6 * e)) / 2e-6 for e in np.eye(3)], axis=2)
    np.testing.assert_allclose(jac[:, 2], 1.0, atol=1e-4)      # alpha = theta1 + theta2 + theta3 (affine)
    assert np.median(np.abs(jac - fd)[:, :2]) < 0.5            # cm per rad, against entries up to 50
    with pytest.raises(NotFittedError):
        LocalLinearModel().predict(t)
    with pytest.raises(DataError, match="n_neighbors"):
        LocalLinearModel(3).fit(t, p)
    with pytest.raises(DataError, match="200 input rows but 199 output rows"):
        LocalLinearModel(5).fit(t, p[:-1])
    with pytest.raises(DataError, match="constant"):
        LocalLinearModel(5).fit(np.column_stack([t[:, :2], np.ones(200)]), p)


def test_local_refinement_reaches_the_target_and_never_raises_the_residual():
    from fgkin_robots.refine import LocalLinearModel, refine_local

    train = ARM.babble(60000, seed=84)
    m = LocalLinearModel(8).fit(train[list(ARM.joints)].to_numpy(), train[list(ARM.pose)].to_numpy())
    truth, poses = _arm_queries(300, 85)
    start = truth + np.random.default_rng(86).normal(0, 0.05, truth.shape)
    start_res = np.linalg.norm((m.predict(start) - poses) / m.scale_, axis=1)
    x, res = refine_local(m, start, poses, 4, max_step=0.08)
    miss = np.hypot(*(ARM.forward(x)[:, :2] - poses[:, :2]).T)     # the analytic FK only scores
    assert np.sqrt(np.mean(miss**2)) < 0.1, np.sqrt(np.mean(miss**2))
    assert np.all(res <= start_res + 1e-12)
    np.testing.assert_allclose(res, np.linalg.norm((m.predict(x) - poses) / m.scale_, axis=1), rtol=1e-9, atol=1e-12)
    # the steps are capped at max_step of each range; bounds kept
    one, _ = refine_local(m, start, poses, 1, max_step=0.01, low=[-np.inf, 0.5, -np.inf])
    assert np.all(np.abs(one - np.clip(start, None, None)) <= 0.01 * (m.high_ - m.low_) + 1e-9 + np.abs(
        np.clip(start, [-np.inf, 0.5, -np.inf], None) - start))
    assert one[:, 1].min() >= 0.5
    with pytest.raises(DataError, match="start row 2 column 0"):
        bad = start.copy()
        bad[2, 0] = np.nan
        refine_local(m, bad, poses, 1)
    with pytest.raises(ValueError, match="n_iter"):
        refine_local(m, start, poses, -1)


def test_arm_ik_refined_on_the_babbling_beats_the_knn_position_error(tmp_path, babbling):
    """ArmIK(refine_model="local") at the quick bench's scale: the decoupled and the Markov BP answers refined
    on local fits of the same babbling reach the targets (analytic FK, the scorer) far closer than kNN; the bench's
    shortcut (a fitted BP model given the local forward model) is the same estimator; saving keeps it."""
    from fgkin_robots.bench import _local_refined, pose_errors

    train, test = babbling
    query = test[list(ARM.pose)].to_numpy()
    knn = KNNRegressor(ARM.pose, ARM.joints).fit(train).predict(query)
    for structure, K in (("decoupled", 30), ("markov", 12)):
        ik = ArmIK(K, structure, refine=3, refine_model="local").fit(train)
        pred, info = ik.predict(query, return_info=True)
        ok = ~info["outside"]
        bp_model = copy.copy(ik).set_params(refine=0)    # the same fitted model, its BP answer alone
        bp = bp_model.predict(query)
        assert pose_errors(query[ok], pred[ok])[0] < 0.5 * pose_errors(query[ok], knn[ok])[0]
        assert pose_errors(query[ok], pred[ok])[0] < 0.3 * pose_errors(query[ok], bp[ok])[0]
        assert pred[ok, 1].min() >= 0.0 and np.all(np.isfinite(info["residual"][ok]))
        rows, preds = [], {}
        _local_refined(rows, preds, bp_model, "x", K, train, test)
        np.testing.assert_allclose(next(iter(preds.values()))[[f"{j}_pred" for j in ARM.joints]].to_numpy()[ok],
                                   pred[ok], rtol=0, atol=1e-12)
    ik.save(tmp_path / "ik.fgk")
    np.testing.assert_array_equal(ArmIK.load(tmp_path / "ik.fgk").predict(query), ik.predict(query))
    with pytest.raises(ValueError, match="refine_model"):
        ArmIK(10, "decoupled", refine=1, refine_model="exact").fit(train)


def test_omnibot_refined_on_local_fits_solves_its_linear_forward_map():
    from fgkin_robots import OmnibotIK

    bot = Omnibot()
    train = bot.babble(20000, seed=87)
    ik = OmnibotIK(15, refine=3, refine_model="local").fit(train)
    wheels = np.random.default_rng(88).uniform(-0.6, 0.6, (100, 3)) * np.abs(train[list(bot.wheels)]).max().to_numpy()
    target = bot.forward(wheels)
    pred, info = ik.predict(target, return_info=True)
    # wheels -> body velocity is linear: the local affine fit is exact, and each damped step (damping 1e-3)
    # leaves about a thousandth of the error
    np.testing.assert_allclose(bot.forward(pred), target, rtol=0, atol=1e-6 * np.abs(target).max())
    assert not info["outside"].any() and np.all(info["residual"] < 1e-8)
