"""MuJoCo backend: the MJCF arm generated from the same parameters agrees with the built-in dynamics."""

import os

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots.dynamics import HumanArm
from fgkin_robots.mujoco_backend import MujocoArm, arm_mjcf, can_render, headless_gl

headless_gl()  # offscreen GL backend chosen before mujoco's import reads MUJOCO_GL
mujoco = pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def pair():
    arm = HumanArm()
    return arm, MujocoArm(arm, 1e-3)


def test_mass_matrix_bias_and_hand_agree(pair):
    arm, mj = pair
    rng = np.random.default_rng(11)
    for _ in range(5):
        q, qd = rng.uniform(-1.5, 1.5, (2, 3))
        np.testing.assert_allclose(mj.mass_matrix(q), arm.mass_matrix(q), atol=1e-12)
        bias = arm.inverse_dynamics(q, qd, np.zeros(3)) - arm.damping * qd
        np.testing.assert_allclose(mj.bias(q, qd), bias, atol=1e-12)
        np.testing.assert_allclose(mj.hand(q), arm.world(arm.hand(q)), atol=1e-12)


def test_same_torques_same_trajectory(pair):
    arm, mj = pair
    rng = np.random.default_rng(12)
    tau = rng.normal(0, 2, (500, 3))
    q0 = np.array([0.5, 0.3, 1.0])
    a, va = arm.simulate(q0, np.zeros(3), tau, 1e-3)
    b, vb = mj.simulate(q0, np.zeros(3), tau)
    assert np.ptp(a, axis=0).min() > 0.05
    np.testing.assert_allclose(a, b, atol=1e-9)
    np.testing.assert_allclose(va, vb, atol=1e-8)


def test_hand_force_agrees_to_first_order_in_the_step():
    # MuJoCo applies the hand force as a body wrench fixed over the step (moment taken at the step's start);
    # the built-in RK4 maps it through the Jacobian at every stage, so they differ by O(dt)
    arm = HumanArm()
    q0 = np.array([0.5, 0.3, 1.0])
    errs = []
    for dt in (2e-3, 1e-3):
        T = int(round(0.5 / dt))
        tau = np.tile(arm.gravity_torque(q0), (T, 1))
        f = np.tile([0.0, 0.0, -20.0], (T, 1))
        a, _ = arm.simulate(q0, np.zeros(3), tau, dt, f @ arm.base_rotation)
        b, _ = MujocoArm(arm, dt).simulate(q0, np.zeros(3), tau, f)
        assert np.ptp(a, axis=0).max() > 0.1  # the force does move the arm
        errs.append(np.abs(a - b).max())
    assert errs[0] < 1e-2 and errs[1] < 0.6 * errs[0]


def test_mjcf_is_valid_and_errors():
    xml = arm_mjcf(HumanArm(), 2e-3)
    m = mujoco.MjModel.from_xml_string(xml)
    assert m.nq == 3 and m.opt.timestep == 2e-3
    np.testing.assert_allclose(m.opt.gravity, [0, 0, -9.81])
    with pytest.raises(DataError):
        arm_mjcf(HumanArm(), -1.0)


def test_render_strip(tmp_path):
    ok, why = can_render()
    if not ok:
        pytest.skip(f"no OpenGL context for offscreen rendering: {why}")
    arm = HumanArm()
    mj = MujocoArm(arm)
    q = np.linspace([0, 0, 0], [1.2, 0.5, 1.5], 20)
    img = mj.render_strip(q, n_frames=3, width=96, height=80)
    assert img.shape == (80, 288, 3) and img.dtype == np.uint8
    assert img.std() > 5  # not a blank frame
    assert not np.array_equal(img[:, :96], img[:, -96:])  # the arm moved between the first and last frame
    path = mj.save_strip(str(tmp_path / "strip.png"), q, n_frames=2, width=64, height=64)
    assert os.path.getsize(path) > 0
