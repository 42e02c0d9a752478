"""DRAMA: segmentation, the cerebellum's firing pattern, reproduction on the simulated arm, perturbations."""

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots.drama import figure_eight, segment
from fgkin_robots.drama.segmentation import small_motion_mask, tc_outputs


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_segmentation_finds_known_boundaries_within_10_percent(seed):
    f = figure_eight(seed=seed)
    worst = 0.0
    for x, b, P in zip(f.demos, f.boundaries, f.period):
        s = segment(x)
        assert list(s.active) == [True, True, False, True]  # SHR (interaction torques only) is filtered out
        assert len(s.times) == len(b), (s.times, b)
        worst = max(worst, np.abs(s.times - b).max() / P)
    assert worst < 0.10
    assert worst < 0.05  # in fact far better than the paper's 10%


def test_eq1_filter_and_tc_outputs():
    x = np.column_stack([np.linspace(0, 1.6, 50), np.linspace(0, 0.09, 50), np.linspace(0, 0.11, 50)])
    assert list(small_motion_mask(x)) == [True, False, True]  # 0.09 < 1.6 / 16 = 0.1 <= 0.11
    tc = tc_outputs(x, np.array([0, 20, 49]), [True, False, True])
    np.testing.assert_allclose(tc[0], 0)
    np.testing.assert_allclose(tc[1], [x[20, 0], 0, 0, 0, x[20, 2], 0])
    y = x.copy()
    y[30:, 0] = 2 * y[30, 0] - y[30:, 0]  # reverses: negative neuron of DOF 0
    tc = tc_outputs(y, np.array([0, 30, 49]), [True, True, True])
    assert tc[2, 1] == pytest.approx(y[30, 0] - y[49, 0]) and tc[2, 0] == 0


def test_segmentation_errors():
    with pytest.raises(DataError, match="no DOF moves"):
        segment(np.ones((20, 2)))
    with pytest.raises(DataError, match="row 3 column 1"):
        x = np.zeros((10, 2))
        x[3, 1] = np.nan
        segment(x)
    with pytest.raises(DataError, match="T >= 3"):
        segment(np.zeros((1, 2)))


# ---------------------------------------------------------------------------------------------- network
from fgkin_robots.drama.learner import DRAMA, Perturbation, paper_perturbations  # noqa: E402
from fgkin_robots.drama.network import Cerebellum, DecisionModule, DramaConnections  # noqa: E402
from fgkin_robots.dynamics import HumanArm  # noqa: E402
from fgkin_robots.sequences import trajectory_nrmse  # noqa: E402


def test_hebbian_rules_eq13_eq14_running_mean_of_lags():
    c = DramaConnections(2, 2, a=0.1)
    lags = [0.3, 0.5, 0.4]
    for lag in lags:
        c.hebbian([1.0, 0.0], [0.0, 1.0], lag)
    assert c.w[0, 1] == pytest.approx(0.1 * 3)           # Eq. 13: a per co-activation
    assert c.tau[0, 1] == pytest.approx(np.mean(lags))   # Eq. 14: running mean of the lags
    assert c.w[1, 1] == 0 and c.tau[1, 1] == 0           # no co-activation, nothing learned
    # delayed input peaks at the learned delay
    e = np.array([[0.4, np.inf]])
    assert c.delayed_input(e, 0.2, 0.0)[0, 1] == pytest.approx(0.3)
    assert c.delayed_input(np.array([[0.8, np.inf]]), 0.2, 0.0)[0, 1] < 0.01


def test_cerebellum_learns_and_rehearses_a_sequence_with_repeated_nodes():
    # patterns A B C B A with lags; the rehearsal must recover order and timing
    rng = np.random.default_rng(7)
    pats = {"A": [1, 0, 1, 0], "B": [1, 0, 0, 1], "C": [0, 1, 0, 1]}
    seq, lags = "ABCBA", np.array([0.3, 0.2, 0.4, 0.2, 0.3])
    cb = Cerebellum(4, a=0.1)
    for _ in range(5):
        cb.start(0.0)
        t = 0.0
        for s, lag in zip(seq, lags * rng.uniform(0.9, 1.1)):
            t += lag
            x = np.array(pats[s], float) * rng.uniform(0.8, 1.2, 4)
            cb.present(x, x, t)
    assert cb.n_nodes == 4  # start node + A, B, C
    ev = cb.rehearse(5, 1.0)
    names = {1: "A", 2: "B", 3: "C"}
    assert "".join(names[j] for j, _ in ev[1:]) == seq
    np.testing.assert_allclose(np.diff([t for _, t in ev]), lags, atol=0.04)


def test_decision_module_blocks_tc_from_m1_while_observing():
    d = DecisionModule()
    pm, m1 = d.route([1.0, 2.0], [5.0, 6.0])
    assert list(pm) == [1, 2] and not m1.any()
    d.set_mode("reproduce")
    pm, m1 = d.route([1.0, 2.0], [5.0, 6.0])
    assert list(pm) == [5, 6] and list(m1) == [5, 6]
    with pytest.raises(DataError, match="mode"):
        d.set_mode("dream")


# ---------------------------------------------------------------------------------------------- learner
@pytest.fixture(scope="module")
def fitted():
    f = figure_eight(seed=0)
    return f, DRAMA().fit(f.demos)


def test_cerebellum_settles_into_one_firing_pattern(fitted):
    f, m = fitted
    # the first presentation recruits the nodes; from the second on the same complete pattern fires
    assert m.firing_[1] == m.recognised_[0]
    for later in m.firing_[2:]:
        assert later == m.firing_[1]
    pattern = m.firing_[1]
    assert pattern == [1, 2, 3, 4, 3, 2, 1]  # four features A B C D, visited A B C D C B A
    assert m.cerebellum_.n_nodes - 1 == 4
    # firing grows with training (Fig. 6): each node's activation at a given place in the sequence increases
    act = np.array(m.activity_[1:])
    assert (np.diff(act, axis=0) > 0).all()
    rates = m.firing_rates_
    assert rates.iloc[:, 1:].to_numpy().max() > 0
    assert list(rates.columns) == ["t", "node1", "node2", "node3", "node4"]
    assert len(m.segments_) == 6


def _active(m):
    return [i for i, d in enumerate(m.dims_) if m.active_[i]]


def test_reproduction_within_spread_of_demos(fitted):
    f, m = fitted
    g = m.generate()
    n = len(g)
    act = _active(m)
    mean = f.demos.mean(n)[:, act]
    gen = g[list(m.dims_)].to_numpy()[:, act]
    spread = [trajectory_nrmse(mean, d[:, act]) for d in f.demos.resample(n)]
    err = trajectory_nrmse(mean, gen)
    assert err < np.mean(spread), (err, spread)
    # the still DOF (SHR) is held
    assert np.ptp(g["SHR"]) == 0


@pytest.mark.parametrize("which", [0, 1])
def test_perturbation_recovery(fitted, which):
    f, m = fitted
    arm = HumanArm()
    p = paper_perturbations(arm, onset=1.0)[which]
    assert abs(p.force) == pytest.approx(arm.arm_mass * 9.81 * (1 if which == 0 else 6))
    base, pert = m.rehearse(), m.rehearse(p)
    act = _active(m)
    dev = np.abs(pert["q"][:, act] - base["q"][:, act]) / np.ptp(base["q"][:, act], axis=0)
    end = p.onset + p.duration
    during = (pert["t"] >= p.onset) & (pert["t"] <= end + 0.1)
    assert dev[during].max() > 0.05           # the force does push the arm off its path
    bad = np.flatnonzero((dev.max(axis=1) > 0.05) & (pert["t"] >= end))
    recovery = pert["t"][bad[-1] + 1] - end if len(bad) else 0.0
    assert recovery < 1.0                     # back within 5% of the motion and stays there
    assert dev[-1].max() < 0.01


def test_generate_with_context_perturbation_and_errors(fitted):
    f, m = fitted
    g = m.generate(50, context={"force": -30.0, "onset": 1.0, "duration": 0.2})
    assert g.shape == (50, 6)
    from fgkin_robots.sequences import UnsupportedConditioningError
    with pytest.raises(UnsupportedConditioningError):
        m.generate(start=np.zeros(4))
    with pytest.raises(UnsupportedConditioningError, match="Perturbation"):
        m.generate(context="push")
    with pytest.raises(DataError, match="perturbation"):
        Perturbation(10.0, -1.0, 0.2)


def test_bad_inputs_raise_named_errors():
    f = figure_eight(n_reps=2)
    x = [d.copy() for d in f.demos]
    y = [np.column_stack([d, np.full(len(d), 0.3)]) for d in x]
    with pytest.raises(DataError, match="'x4' never moves"):
        DRAMA().fit(y)
    with pytest.raises(DataError, match="demo 1: 1 sample"):
        DRAMA().fit([x[0], x[1][:1]])
    z = [x[0], x[1].copy()]
    z[1][5, 2] = np.nan
    with pytest.raises(DataError, match="demo 1 row 5"):
        DRAMA().fit(z)
    with pytest.raises(DataError, match="demo 0: 2 samples"):
        DRAMA().fit([x[0][:2], x[1]])
    with pytest.raises(DataError, match="plant"):
        DRAMA(plant="robot").fit(f.demos)


def test_unit_plant_on_generic_data():
    # data that are not arm angles: two dims in cm, a bump and a ramp; the unit plant reproduces them
    rng = np.random.default_rng(3)
    demos = []
    for _ in range(4):
        n = int(rng.integers(180, 220))
        s = np.linspace(0, 1, n)
        u = np.clip((s - 0.1) / 0.8, 0, 1)
        u = u * u * (3 - 2 * u)  # smooth start and stop
        demos.append(np.column_stack([10 * np.sin(np.pi * u) ** 2, 5 * u]) + rng.normal(0, 0.005, (n, 2)))
    m = DRAMA().fit(demos)
    assert m.plant_ == "unit"
    r = m.rehearse()
    assert trajectory_nrmse(r["q_ref"], r["q"]) < 0.01  # the unit plant tracks the rehearsed reference
    # the reference passes through the mean segmentation points (start, peak of the bump, stop)
    pts = np.mean([s.smoothed[s.points] for s in m.segments_], axis=0)
    at = [int(round((m.onset_ + t) / m.dt)) for _, t in m.events_]
    np.testing.assert_allclose(r["q_ref"][at], pts, atol=0.02 * 10)
    g = m.generate(200)[["x0", "x1"]].to_numpy()
    from fgkin_robots.sequences import Demonstrations
    mean = Demonstrations(demos).mean(200)
    # one cubic per segment is a coarse model of a sin^2 bump (the paper's "qualitatively good" reproduction)
    assert trajectory_nrmse(mean, g) < 0.1


def test_motor_loop_matches_numpy_twin():
    from fgkin_robots.drama.motor import MotorParams, motor_loop_np, run_motor

    arm = HumanArm()
    T, dt = 60, 2e-3
    t = np.arange(T) * dt
    qr = np.column_stack([0.5 + 0.2 * np.sin(3 * t), 0.3 + 0.1 * t, 1.0 - 0.2 * t ** 2])
    vr = np.column_stack([0.6 * np.cos(3 * t), 0.1 + 0 * t, -0.4 * t])
    ar = np.column_stack([-1.8 * np.sin(3 * t), 0 * t, -0.4 + 0 * t])
    p = MotorParams(kp=[60, 50, 20], ki=[100, 80, 30], kd=[5, 4, 2], alpha=[80, 80, 60], beta=1.0, gamma=1.0,
                    delta=0.5, bias=-0.3)
    fext = np.tile([0.0, 0.0, 20.0], (T, 1))
    text = np.tile([0.5, -0.2, 0.1], (T, 1))
    out = run_motor(0, arm, np.ones(3), qr[0] + 0.01, qr, vr, ar, dt, p, fext, text)
    q_np, tau_np = motor_loop_np(0, arm, np.ones(3), qr[0] + 0.01, qr, vr, ar, fext, text, dt, p)
    np.testing.assert_allclose(out["torque"], tau_np, atol=1e-5)
    np.testing.assert_allclose(out["q"], q_np, atol=1e-7)
    # the muscles of Eq. 7 with b = 0 give alpha tanh(u / alpha) + the restoring spring-damper
    assert np.all(np.abs(out["M_f"] - out["M_e"]) < 1)


def test_registered():
    from sklearn.base import clone

    from fgkin_robots.sequences import get_learner, registered_learners

    spec = registered_learners()["drama"]
    assert spec.datasets == ("figure-eight", "dimitri")   # fitted per gesture on "dimitri"
    m = get_learner("drama", **spec.test_params)
    assert isinstance(m, DRAMA) and clone(m).get_params()["dt"] == spec.test_params["dt"]


@pytest.mark.slow
@pytest.mark.parametrize("period", [2.0, 5.0, 9.0])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_whole_pipeline_across_speeds_and_seeds(period, seed):
    # segmentation within 10%, one firing pattern from the second presentation, reproduction within the spread
    f = figure_eight(seed=seed, period=period)
    m = DRAMA().fit(f.demos)
    for s, b, P in zip(m.segments_, f.boundaries, f.period):
        assert len(s.times) == len(b) and np.abs(s.times - b).max() < 0.10 * P
    assert all(fr == m.firing_[1] for fr in m.firing_[2:])
    g = m.generate()
    act = _active(m)
    mean = f.demos.mean(len(g))[:, act]
    spread = np.mean([trajectory_nrmse(mean, d[:, act]) for d in f.demos.resample(len(g))])
    assert trajectory_nrmse(mean, g[list(m.dims_)].to_numpy()[:, act]) < spread


def test_figure_eight_without_shr_is_learned_on_the_arm():
    from fgkin_robots.drama import figure_eight_demos

    d = figure_eight_demos(n_reps=3, seed=4, with_shr=False)
    assert d.dims == ("SFE", "SAA", "EB") and d.n_demos == 3
    np.testing.assert_array_equal(d[0], figure_eight(n_reps=3, seed=4).demos[0][:, [0, 1, 3]])
    m = DRAMA().fit(d)
    assert m.plant_ == "arm" and m.active_.all()


def test_figure_eight_cases_for_the_benchmark_registry():
    pytest.importorskip("fgkin_robots.sequences.datasets")
    from fgkin_robots.drama.data import figure_eight_cases

    (case,) = figure_eight_cases()
    assert case.demos.dims == ("SFE", "SAA", "EB") and case.demos.n_demos == 6
    assert len(case.info["boundaries"]) == 6
