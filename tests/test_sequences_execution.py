"""Executing a task-space path on the planar arm through a learned IK: babbling near a task, open and closed loop."""

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots.kinematics import PlanarArm
from fgkin_robots.sequences.execution import babble_near, execute_path, spread_scores


def _fk(q, lengths=(20.0, 20.0, 10.0)):
    """The planar arm's forward kinematics written out (independent of PlanarArm.forward)."""
    l1, l2, l3 = lengths
    a1, a12, a123 = q[:, 0], q[:, 0] + q[:, 1], q.sum(axis=1)
    return np.column_stack([l1 * np.cos(a1) + l2 * np.cos(a12) + l3 * np.cos(a123),
                            l1 * np.sin(a1) + l2 * np.sin(a12) + l3 * np.sin(a123), a123])


def test_babble_near_stays_within_margin_and_limits_and_measures_the_hand():
    rng = np.random.default_rng(0)
    arm = PlanarArm()
    q = np.column_stack([rng.uniform(-1.4, 1.4, 20), rng.uniform(0.1, 2.7, 20), rng.uniform(-3.0, 1.4, 20)])
    q[3] = np.nan   # ignored
    bab = babble_near(arm, q, 3000, margin=0.1, seed=1)
    t = bab[list(arm.joints)].to_numpy()
    assert t.shape == (3000, 3)
    ok = q[np.all(np.isfinite(q), axis=1)]
    dist = np.abs(t[:, None, :] - ok[None]).max(axis=2).min(axis=1)   # brute force: max-norm to the nearest row
    assert dist.max() <= 0.1 + 1e-12
    lo = np.array([a for a, _ in arm.joint_limits])
    hi = np.array([b for _, b in arm.joint_limits])
    assert np.all(t >= lo) and np.all(t <= hi)
    np.testing.assert_allclose(bab[list(arm.pose)].to_numpy(), _fk(t), atol=1e-9)
    # every box gets samples (none is left out)
    assert np.all(np.abs(ok[:, None, :] - t[None]).max(axis=2).min(axis=1) < 0.05)
    again = babble_near(arm, q, 3000, margin=0.1, seed=1)
    np.testing.assert_array_equal(again.to_numpy(), bab.to_numpy())


def test_babble_near_is_uniform_over_the_union_of_overlapping_boxes():
    """Two boxes of side 2m shifted by m along theta1: the overlap is 1/3 of the union's volume, so a uniform
    density puts 1/3 of the samples there (sampling box by box would put 1/2)."""
    arm = PlanarArm()
    m = 0.1
    q = np.array([[0.0, 1.0, -1.0], [m, 1.0, -1.0]])
    t = babble_near(arm, q, 30000, margin=m, seed=2)[list(arm.joints)].to_numpy()
    in_overlap = (t[:, 0] >= 0.0) & (t[:, 0] <= m)
    assert np.mean(in_overlap) == pytest.approx(1 / 3, abs=0.015)


@pytest.mark.parametrize("args, kw, match", [
    (([[np.nan, 0, 0]], 10), {}, "no finite row"),
    (([[0.0, 1.0, -1.0]], 0), {}, "n must be"),
    (([[0.0, 1.0, -1.0]], 10), {"margin": 0.0}, "margin must be positive"),
    (([0.0, 1.0, -1.0], 10), {}, r"\(M, 3\)"),
    (([[5.0, 1.0, -1.0]], 10), {}, "joint limits"),
])
def test_babble_near_bad_input_is_named(args, kw, match):
    with pytest.raises(DataError, match=match):
        babble_near(PlanarArm(), *args, **kw)


class _BiasedIK:
    """An IK with a constant pose bias: it answers the exact inverse of target + bias."""

    def __init__(self, arm, bias, nan_rows=(), nan_after=None):
        self.arm, self.bias, self.nan_rows, self.nan_after, self.calls = arm, np.asarray(bias), nan_rows, nan_after, 0

    def predict(self, p):
        q = np.asarray(self.arm.inverse(np.asarray(p) + self.bias), dtype=float)
        q[list(self.nan_rows)] = np.nan
        if self.nan_after is not None and self.calls >= self.nan_after:
            q[:] = np.nan
        self.calls += 1
        return q


def _reachable_path(n=30):
    s = np.linspace(0, 1, n)
    return np.column_stack([16 + 12 * s, 14 + 8 * np.sin(np.pi * s), -0.3 * s])


def test_open_loop_error_is_the_ik_error_and_closed_loop_shrinks_it_by_one_minus_gain_per_step():
    arm = PlanarArm()
    path = _reachable_path()
    bias = np.array([0.3, -0.2, 0.01])
    _, r0 = execute_path(arm, _BiasedIK(arm, bias), path)
    np.testing.assert_allclose(r0 - path, np.broadcast_to(bias, path.shape), atol=1e-9)
    # target_k - path + bias = (1 - g)^k bias (a linear recursion), so the reached pose misses by that
    q3, r3 = execute_path(arm, _BiasedIK(arm, bias), path, feedback_steps=3, gain=0.7)
    np.testing.assert_allclose(r3 - path, np.broadcast_to(0.3 ** 3 * bias, path.shape), atol=1e-9)
    np.testing.assert_allclose(_fk(q3), r3, atol=1e-9)
    _, r1 = execute_path(arm, _BiasedIK(arm, bias), path, feedback_steps=1, gain=1.0)
    np.testing.assert_allclose(r1, path, atol=1e-9)


def test_targets_the_ik_cannot_answer_keep_the_last_joints():
    arm = PlanarArm()
    path = _reachable_path(10)
    bias = np.array([0.3, -0.2, 0.0])
    q, r = execute_path(arm, _BiasedIK(arm, bias, nan_after=1), path, feedback_steps=2)
    q_open, r_open = execute_path(arm, _BiasedIK(arm, bias), path)
    np.testing.assert_allclose(q, q_open)   # the corrections were never answered: the open-loop move stays
    np.testing.assert_allclose(r, r_open)
    q, r = execute_path(arm, _BiasedIK(arm, bias, nan_rows=[4]), path, feedback_steps=1)
    assert np.all(np.isnan(q[4])) and np.all(np.isnan(r[4]))
    assert np.all(np.isfinite(r[np.arange(10) != 4]))
    sc = spread_scores(r[:, :2], path[:, :2], np.stack([path[:, :2] - 1, path[:, :2] + 1]))
    assert sc["within_spread"] == pytest.approx(0.9)   # the unanswered step counts as outside
    with pytest.raises(DataError, match="gain"):
        execute_path(arm, _BiasedIK(arm, bias), path, gain=0.0)
    with pytest.raises(DataError, match="row 2"):
        execute_path(arm, _BiasedIK(arm, bias), np.where(np.arange(10)[:, None] == 2, np.nan, path))


def test_spread_scores_against_loops():
    rng = np.random.default_rng(3)
    R = rng.normal(0, 1, (5, 12, 2)) + np.linspace(0, 10, 12)[None, :, None]
    path = R.mean(axis=0) + rng.normal(0, 0.3, (12, 2))
    reached = path + rng.normal(0, 0.3, (12, 2))
    sc = spread_scores(reached, path, R)
    inside, excess, dev_max, margin, ik2 = 0, -np.inf, 0.0, np.inf, 0.0
    for t in range(12):
        m = sum(R[i, t] for i in range(5)) / 5
        spread = max(np.hypot(*(R[i, t] - m)) for i in range(5))
        dev = np.hypot(*(reached[t] - m))
        inside += dev <= spread
        excess, dev_max = max(excess, dev - spread), max(dev_max, dev)
        margin = min(margin, spread - np.hypot(*(path[t] - m)))
        ik2 += np.sum((reached[t] - path[t]) ** 2)
    assert sc["within_spread"] == pytest.approx(inside / 12)
    assert sc["max_excess_cm"] == pytest.approx(excess)
    assert sc["max_dev_cm"] == pytest.approx(dev_max)
    assert sc["path_margin_cm"] == pytest.approx(margin)
    assert sc["ik_rmse_cm"] == pytest.approx(np.sqrt(ik2 / 12))
    with pytest.raises(DataError, match="spread_scores"):
        spread_scores(reached, path, R[:, :5])


def _execute(seeds):
    from fgkin_robots.bench_sequences import execute_pick_place
    from fgkin_robots.sequences import load_dataset

    return execute_pick_place(load_dataset("pick-place")[0], task_seeds=seeds)


def test_pick_place_executed_through_learned_iks():
    """The bar: the fg path executed through a learned IK, scored with the analytic FK, within the demos' spread.

    Measured (babbling seed 0): the workspace IK (K=50, 40,000 samples) open loop 94% of steps, IK RMSE 0.40 cm;
    the task IK (K=64, 150,000 samples within 0.15 rad of the demos' joints) open loop 100% (inside by 0.012 cm at
    the closest step), 0.068 cm; closed loop (3 corrections from the measured hand) 100% for both.
    """
    ex = _execute((0,)).set_index(["ik", "execution"])
    assert ex["path_margin_cm"].iloc[0] > 0          # the generated path itself is inside the spread everywhere
    ws = ex.xs("open loop", level="execution").iloc[0]
    task = ex.xs("open loop", level="execution").iloc[1]
    assert ws["ik_rmse_cm"] < 0.6
    assert task["ik_rmse_cm"] < 0.1 and task["ik_rmse_cm"] < ws["ik_rmse_cm"] / 4   # babbling near the task pays
    assert task["within_spread"] == 1.0 and task["max_excess_cm"] <= 0
    for closed in ex.xs("closed loop (hand measured)", level="execution").itertuples():
        assert closed.within_spread == 1.0 and closed.max_excess_cm <= 0
    task_closed = ex.xs("closed loop (hand measured)", level="execution").iloc[1]
    assert task_closed["ik_rmse_cm"] < 0.02


@pytest.mark.slow
def test_pick_place_open_loop_task_ik_within_spread_for_every_babbling_seed():
    """Seeds 1-6 of the task babbling (measured: 100% each, inside by 0.002-0.022 cm at the closest step)."""
    ex = _execute(range(1, 7))
    task = ex[ex.ik.str.startswith("task") & (ex.execution == "open loop")]
    assert len(task) == 6
    assert np.all(task.within_spread == 1.0)
