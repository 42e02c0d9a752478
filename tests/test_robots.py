import numpy as np
import pandas as pd
import pytest

import fgkin
import fgkin_robots
from fgkin_robots import (
    ArmIK,
    DHChain,
    KNNRegressor,
    Omnibot,
    OmnibotFK,
    OmnibotIK,
    PlanarArm,
    UnreachableError,
    bench,
    dimitri_right_arm,
    nrmse,
)


def test_omnibot_forward_inverse_round_trip_and_known_motions():
    bot = Omnibot()
    rng = np.random.default_rng(0)
    q = rng.uniform(-500, 500, (50, 3))
    np.testing.assert_allclose(bot.inverse(bot.forward(q)), q, atol=1e-9)
    # equal wheel speeds spin the robot in place: no translation, w = r * omega / L
    v = bot.forward([[60.0, 60.0, 60.0]])[0]
    assert abs(v[0]) < 1e-12 and abs(v[1]) < 1e-12
    assert v[2] == pytest.approx(2 * np.pi * bot.wheel_radius / bot.base_radius)  # 60 rpm = 1 rev/s
    # pure translation along the wheel-1 rolling direction (the y axis): wheel 1 alone at full speed
    q_y = bot.inverse([[0.0, 10.0, 0.0]])[0]
    assert q_y[0] == pytest.approx(10.0 * 60 / (2 * np.pi * bot.wheel_radius))
    assert q_y.sum() == pytest.approx(0.0, abs=1e-9)  # no rotation: the three rim speeds cancel
    # world frame: rotating the pose by alpha rotates the velocity
    a = rng.uniform(-np.pi, np.pi, 50)
    vw = bot.forward(q, alpha=a)
    vr = bot.forward(q)
    np.testing.assert_allclose(np.hypot(vw[:, 0], vw[:, 1]), np.hypot(vr[:, 0], vr[:, 1]))
    np.testing.assert_allclose(bot.inverse(vw, alpha=a), q, atol=1e-9)


def test_omnibot_babble_is_seeded_integer_and_noisy():
    bot = Omnibot()
    a, b = bot.babble(200, seed=3, hold=4), bot.babble(200, seed=3, hold=4)
    pd.testing.assert_frame_equal(a, b)
    assert np.all(a[list(bot.wheels)] == np.round(a[list(bot.wheels)]))
    assert a[list(bot.wheels)].abs().max().max() <= 500
    assert (a.m1.iloc[:4] == a.m1.iloc[0]).all()  # held for 4 samples
    np.testing.assert_allclose(bot.forward(a[list(bot.wheels)].to_numpy()), a[list(bot.body)].to_numpy())
    n = bot.babble(20000, seed=3, noise=0.1)
    resid = n[list(bot.body)].to_numpy() - bot.forward(n[list(bot.wheels)].to_numpy())
    span = np.array([hi - lo for lo, hi in bot.velocity_ranges().values()])
    np.testing.assert_allclose(resid.std(axis=0) / span, 0.1, rtol=0.03)


def test_arm_ik_fk_identities():
    arm = PlanarArm()
    rng = np.random.default_rng(1)
    lo = [a for a, _ in arm.joint_limits]
    hi = [b for _, b in arm.joint_limits]
    t = rng.uniform(lo, hi, (500, 3))
    t[:, 1] = np.clip(t[:, 1], 1e-3, None)
    p = arm.forward(t)
    np.testing.assert_allclose(arm.inverse(p), t, atol=1e-8)
    np.testing.assert_allclose(arm.forward(arm.inverse(p)), p, atol=1e-9)
    # known pose: stretched along x
    np.testing.assert_allclose(arm.forward([[0, 0, 0]]), [[50, 0, 0]])
    np.testing.assert_allclose(arm.forward([[np.pi / 2, 0, 0]]), [[0, 50, np.pi / 2]], atol=1e-12)


def test_rectangle_is_reachable_elbow_down_with_defaults_only():
    xs, ys = np.meshgrid(np.arange(10, 30.01, 0.5), np.arange(10, 30.01, 0.5))
    rect = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    t = PlanarArm().inverse(rect)
    assert np.all(t[:, 1] >= 0)
    with pytest.raises(UnreachableError, match="out of reach"):
        PlanarArm(link_lengths=(10, 10, 5)).inverse(rect)
    with pytest.raises(UnreachableError, match="row 0 .* out of reach"):
        PlanarArm().inverse([[100.0, 0.0, 0.0]])


def test_dataframes_in_and_out_and_errors():
    arm = PlanarArm()
    df = pd.DataFrame({"theta1": [0.1], "theta2": [0.5], "theta3": [-0.2]})
    out = arm.forward(df)
    assert list(out.columns) == ["x", "y", "alpha"]
    with pytest.raises(fgkin.DataError, match="missing columns"):
        arm.forward(df.drop(columns="theta3"))
    with pytest.raises(fgkin.DataError, match="'theta2' row 0 is nan"):
        arm.forward([[0.1, np.nan, 0.0]])


def test_dh_chain_planar_special_case_and_dimitri():
    # a DH chain with zero twists and offsets is a planar arm
    arm = PlanarArm()
    chain = DHChain([(0, 20, 0, 0), (0, 20, 0, 0), (0, 10, 0, 0)])
    t = np.random.default_rng(2).uniform(-1, 1, (20, 3))
    np.testing.assert_allclose(chain.forward(t)[:, :2], arm.forward(t)[:, :2], atol=1e-12)
    d = dimitri_right_arm()
    assert d.n_joints == 8
    T = d.transforms(np.zeros((3, 8)))
    np.testing.assert_allclose(T[:, :3, :3] @ np.transpose(T[:, :3, :3], (0, 2, 1)), np.tile(np.eye(3), (3, 1, 1)),
                               atol=1e-12)
    # reach is bounded by the sum of link lengths and offsets
    reach = np.linalg.norm(d.forward(np.random.default_rng(3).uniform(-3, 3, (200, 8))), axis=1)
    assert reach.max() <= d.dh[:, :2].sum() + 1e-9


def test_nrmse_definition():
    t = np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]])
    p = t + np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 1.5]])
    np.testing.assert_allclose(nrmse(t, p), [1.0 / 4, np.sqrt(1.5**2 / 3) / 4])


def test_estimators_follow_sklearn_habits():
    bot = Omnibot()
    m = OmnibotIK(n_states=15)
    with pytest.raises(fgkin.NotFittedError, match="call fit"):
        m.predict(np.zeros((1, 3)))
    train = bot.babble(20000, seed=4)
    assert m.fit(train) is m
    test = bot.babble(300, seed=5)
    pred_df = m.predict(test[list(bot.body)])
    assert isinstance(pred_df, pd.DataFrame) and list(pred_df.columns) == list(bot.wheels)
    pred_arr = m.predict(test[list(bot.body)].to_numpy())
    np.testing.assert_allclose(pred_arr, pred_df.to_numpy())
    err = nrmse(test[list(bot.wheels)].to_numpy(), pred_arr)
    assert np.all(err < 0.04)  # 15 neurons, 20k samples
    with pytest.warns(fgkin_robots.OutOfRangeWarning, match="outside the learned range"):
        far = m.predict([[1e6, 0, 0]])
    assert np.isnan(far).all()
    with pytest.raises(fgkin.DataError, match="outside the learned range"):
        fgkin_robots.OmnibotIK(n_states=15, strict=True).fit(train).predict([[1e6, 0, 0]])
    fk = OmnibotFK(n_states=15).fit(train)
    assert np.all(nrmse(test[list(bot.body)].to_numpy(), fk.predict(test[list(bot.wheels)].to_numpy())) < 0.05)


@pytest.mark.parametrize("structure", ["full", "decoupled"])
def test_arm_ik_learns_the_elbow_down_inverse(structure):
    arm = PlanarArm()
    train = arm.babble(60000, seed=6)
    test = arm.babble(300, seed=7)
    ik = ArmIK(n_states=30, structure=structure).fit(train)
    pred = ik.predict(test[list(arm.pose)].to_numpy())
    err = nrmse(test[list(arm.joints)].to_numpy(), pred)
    assert np.all(err < 0.06), err
    # the poses reached by the predicted joints are close to the targets
    reached = arm.forward(pred)
    assert np.median(np.hypot(*(reached[:, :2] - test[["x", "y"]].to_numpy()).T)) < 2.0


def test_knn_baseline_is_a_working_regressor():
    arm = PlanarArm()
    train = arm.babble(20000, seed=8)
    test = arm.babble(200, seed=9)
    knn = KNNRegressor(arm.pose, arm.joints).fit(train)
    assert knn.k_ in knn.ks
    assert np.all(nrmse(test[list(arm.joints)].to_numpy(), knn.predict(test)) < 0.08)


def test_bench_quick_writes_results(tmp_path, capsys):
    assert bench.main(["--quick", "--out", str(tmp_path)]) == 0
    df = pd.read_csv(tmp_path / "results.csv")
    assert set(bench.COLUMNS) <= set(df.columns)
    fg = df[(df.robot == "arm") & (df.model == "fg-decoupled") & (df.n_states == 50) & (df.noise == 0)]
    assert len(fg) == 3 and fg.nrmse.max() < 4.0
    # refined on the learned forward model, the K = 50 arm IK beats the kNN on every joint
    ref = df[(df.robot == "arm") & (df.model == "fg-decoupled+fk") & (df.noise == 0)].set_index("target")
    knn = df[(df.robot == "arm") & (df.model == "knn") & (df.noise == 0)].set_index("target")
    assert len(ref) == 3 and (ref.nrmse < knn.nrmse.loc[ref.index]).all()
    om = df[(df.robot == "omnibot") & (df.model == "fg") & (df.n_states == 50) & (df.noise == 0)]
    assert om.nrmse.max() < 2.0
    for png in ("omnibot_ik_m1", "arm_ik_theta1", "arm_ik_refined_theta2"):
        assert (tmp_path / f"{png}.png").exists(), png
    assert len(list((tmp_path / "predictions").glob("*.csv"))) >= 10
    assert "IK NRMSE" in capsys.readouterr().out
    # end-effector errors beside the joint NRMSE for every arm model, a knn+fk row, inputs in the predictions
    arm = df[(df.robot == "arm") & (df.model != "closed-form")]
    assert arm.pos_rmse_cm.notna().all() and (arm.pos_max_cm >= arm.pos_rmse_cm).all()
    assert arm.orient_rmse_rad.notna().all() and {"knn+fk", "fg-markov", "fg-full"} <= set(arm.model)
    pred = pd.read_csv(tmp_path / "predictions" / "arm_knn_K0_noise0.csv")
    truth = pred[["theta1_true", "theta2_true", "theta3_true"]].to_numpy()
    np.testing.assert_allclose(PlanarArm().forward(truth), pred[["x", "y", "alpha"]].to_numpy(), atol=1e-9)
    knn = df[(df.robot == "arm") & (df.model == "knn") & (df.noise == 0)].iloc[0]
    reached = PlanarArm().forward(pred[["theta1_pred", "theta2_pred", "theta3_pred"]].to_numpy())
    miss = np.hypot(reached[:, 0] - pred.x, reached[:, 1] - pred.y)
    assert knn.pos_rmse_cm == pytest.approx(np.sqrt(np.mean(miss**2)), rel=1e-9)
    # refined on local fits of the babbling, the factor graphs' answers reach the targets closer than kNN
    pos = arm.groupby("model").pos_rmse_cm.first()
    assert pos["fg-decoupled+ll"] < 0.5 * pos["knn"] and pos["fg-markov+ll"] < 0.5 * pos["knn"], pos
    assert pos["knn+ll"] < 0.5 * pos["knn"] and pos["fg-decoupled+ll"] < pos["fg-decoupled+fk"], pos


def test_average_holds_keeps_the_middle_and_reduces_noise():
    from fgkin_robots.preprocess import average_holds

    # measurements equal to the row's position in its block: the average of the kept middle is closed-form
    hold, n_blocks = 10, 4
    df = pd.DataFrame({"cmd": np.repeat(np.arange(n_blocks, dtype=float), hold),
                       "pos": np.tile(np.arange(hold, dtype=float), n_blocks)})
    out = average_holds(df, hold, ["cmd"], keep=0.5)
    assert list(out.columns) == ["cmd", "pos"] and len(out) == n_blocks
    np.testing.assert_array_equal(out.cmd, np.arange(n_blocks))
    np.testing.assert_allclose(out.pos, np.mean([2, 3, 4, 5, 6]))     # rows 2..6 of 0..9
    np.testing.assert_allclose(average_holds(df, hold, ["cmd"], keep=1.0).pos, 4.5)

    omni = Omnibot()
    noise, hold = 0.1, 64
    raw = omni.babble(3000 * hold, hold=hold, noise=noise, seed=3)
    avg = average_holds(raw, hold, omni.wheels)
    span = np.array([hi - lo for lo, hi in omni.velocity_ranges().values()])
    resid = (avg[list(omni.body)].to_numpy() - omni.forward(avg[list(omni.wheels)].to_numpy())) / span
    np.testing.assert_allclose(resid.std(axis=0), noise / np.sqrt(hold / 2), rtol=0.1)


def test_average_holds_errors_name_the_problem():
    from fgkin import DataError
    from fgkin_robots.preprocess import average_holds

    df = pd.DataFrame({"cmd": np.repeat([1.0, 2.0], 5), "m": np.arange(10.0)})
    with pytest.raises(DataError, match="not whole blocks"):
        average_holds(df.iloc[:9], 5, ["cmd"])
    bad = df.copy()
    bad.loc[7, "cmd"] = 3.0
    with pytest.raises(DataError, match="'cmd' changes within a block at row 7"):
        average_holds(bad, 5, ["cmd"])
    bad = df.copy()
    bad.loc[4, "m"] = np.nan
    with pytest.raises(DataError, match="'m' row 4"):
        average_holds(bad, 5, ["cmd"])
    with pytest.raises(DataError, match="missing command columns"):
        average_holds(df, 5, ["wheel"])
    with pytest.raises(DataError, match="keep"):
        average_holds(df, 5, ["cmd"], keep=0.0)
    with pytest.raises(DataError, match="hold"):
        average_holds(df, 0, ["cmd"])


@pytest.mark.parametrize("noise", [0.0, 0.15])
def test_width_chosen_on_a_validation_split(noise):
    """Candidates 0.5 and 1.5: clean babbling needs the narrow curves, noisy
    babbling the wide ones (they average the noise out); the validation split
    must pick the width that is also better on held-out queries."""
    bot = Omnibot()
    train = bot.babble(20000, noise=noise, seed=11)
    test = bot.babble(500, seed=12)
    truth, query = test[list(bot.wheels)].to_numpy(), test[list(bot.body)].to_numpy()
    m = OmnibotIK(n_states=30, width_factor=(0.5, 1.5)).fit(train)
    assert set(m.validation_nrmse_) == {0.5, 1.5}
    assert m.width_factor_ == min(m.validation_nrmse_, key=m.validation_nrmse_.get)
    assert m.width_factor_ == (0.5 if noise == 0 else 1.5)
    fixed = {w: nrmse(truth, OmnibotIK(n_states=30, width_factor=w).fit(train).predict(query)).mean()
             for w in (0.5, 1.5)}
    assert min(fixed, key=fixed.get) == m.width_factor_
    np.testing.assert_allclose(nrmse(truth, m.predict(query)).mean(), fixed[m.width_factor_])
    with pytest.raises(ValueError, match="decoupled"):
        ArmIK(15, "full", pose_width_factor=(0.4, 0.8)).fit(PlanarArm().babble(1000))


def test_omnibot_factor_graph_beats_knn_at_k50():
    """The README's claim at a smaller scale: from 50,000 babbling samples the
    K = 50 factor graph's wheel NRMSE is below the validated kNN's on every
    wheel (0.46% vs 0.59% mean in the learning curve)."""
    bot = Omnibot()
    train = bot.babble(50000, seed=21)
    test = bot.babble(1000, seed=22)
    inside = np.all([(test[c] >= train[c].min()) & (test[c] <= train[c].max()) for c in bot.body], axis=0)
    test = test[inside]
    truth, query = test[list(bot.wheels)].to_numpy(), test[list(bot.body)].to_numpy()
    fg = nrmse(truth, OmnibotIK(n_states=50).fit(train).predict(query))
    knn = nrmse(truth, KNNRegressor(bot.body, bot.wheels).fit(train).predict(query))
    assert np.all(fg < knn), (fg, knn)


def test_full_arm_model_posterior_equals_a_dense_numpy_posterior():
    """Fig. 7c's model answered by BP on the engine, against the posterior over
    the K^3 joint grid written out densely: prior(theta) * prod_p e_p . P(p | theta)."""
    arm = PlanarArm()
    train = arm.babble(20000, seed=31)
    K = 6
    ik = ArmIK(K, "full").fit(train)
    q = arm.babble(40, seed=32)
    q = q[np.all([(q[c] >= ik.codes_[c].low) & (q[c] <= ik.codes_[c].high) for c in arm.pose], axis=0)]
    bel, log_z = ik.beliefs(q[list(arm.pose)], return_log_z=True)
    joints, pose = [ik.codes_[j] for j in arm.joints], [ik.codes_[p] for p in arm.pose]
    prior, *counts = fgkin.count_tables([joints] + [joints + [p] for p in pose], train)
    prior = prior + ik.pseudo_count
    prior[:, joints[1].centres < 0, :] = 0.0
    prior /= prior.sum()
    cond = [(c + ik.pseudo_count) / (c + ik.pseudo_count).sum(axis=3, keepdims=True) for c in counts]
    for r in range(len(q)):
        post = prior.copy()
        for p, c in zip(pose, cond):
            post *= c @ p.encode([q[p.name].iloc[r]])[0]
        z = post.sum()
        post /= z
        for j, axes in zip(arm.joints, ((1, 2), (0, 2), (0, 1))):
            np.testing.assert_allclose(bel[j][r], post.sum(axis=axes), rtol=1e-9, atol=1e-15)
        assert log_z[r] == pytest.approx(np.log(z), rel=1e-9)
