"""Rigid-body dynamics of the serial chain, checked by identities, a closed form and numpy twins."""

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots.dynamics import (
    HumanArm,
    SerialChainDynamics,
    energy_np,
    forward_dynamics_np,
    frames_np,
    mass_matrix_np,
    rnea_np,
    simulate_np,
)


def _two_link(m1=1.3, m2=0.8, l1=0.5, l2=0.4, lc1=0.2, lc2=0.15, I1=0.02, I2=0.01, g=9.81):
    # planar, joint axes along z, gravity along -y of the base; COM on each link's x axis
    dh = [(0, l1, 0, 0), (0, l2, 0, 0)]
    com = [(-(l1 - lc1), 0, 0), (-(l2 - lc2), 0, 0)]
    inertia = [np.diag([1e-3, 1e-3, I1]), np.diag([1e-3, 1e-3, I2])]
    arm = SerialChainDynamics(dh, [m1, m2], com, inertia, gravity=(0, -g, 0))
    return arm, (m1, m2, l1, l2, lc1, lc2, I1, I2, g)


def _two_link_closed_form(p, q, qd, qdd):
    m1, m2, l1, l2, lc1, lc2, I1, I2, g = p
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    M11 = I1 + I2 + m1 * lc1 ** 2 + m2 * (l1 ** 2 + lc2 ** 2 + 2 * l1 * lc2 * c2)
    M12 = I2 + m2 * (lc2 ** 2 + l1 * lc2 * c2)
    M22 = I2 + m2 * lc2 ** 2
    h = m2 * l1 * lc2 * s2
    g1 = (m1 * lc1 + m2 * l1) * g * np.cos(q[0]) + m2 * lc2 * g * np.cos(q[0] + q[1])
    g2 = m2 * lc2 * g * np.cos(q[0] + q[1])
    tau1 = M11 * qdd[0] + M12 * qdd[1] - h * (2 * qd[0] * qd[1] + qd[1] ** 2) + g1
    tau2 = M12 * qdd[0] + M22 * qdd[1] + h * qd[0] ** 2 + g2
    return np.array([[M11, M12], [M12, M22]]), np.array([tau1, tau2])


def test_two_link_matches_closed_form():
    arm, p = _two_link()
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, qd, qdd = rng.uniform(-2, 2, (3, 2))
        M_cf, tau_cf = _two_link_closed_form(p, q, qd, qdd)
        np.testing.assert_allclose(arm.mass_matrix(q), M_cf, atol=1e-12)
        np.testing.assert_allclose(arm.inverse_dynamics(q, qd, qdd), tau_cf, atol=1e-12)


def test_mass_matrix_symmetric_positive_definite_and_matches_twin():
    arm = HumanArm()
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 3)
        M = arm.mass_matrix(q)
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        assert np.linalg.eigvalsh(M).min() > 0
        np.testing.assert_allclose(M, mass_matrix_np(arm.dh, arm.mass, arm.com, arm.inertia, q), atol=1e-12)


def test_rnea_matches_lagrangian_twin():
    arm = HumanArm()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd, qdd = rng.uniform(-2, 2, (3, 3))
        tau = arm.inverse_dynamics(q, qd, qdd) - arm.damping * qd
        ref = rnea_np(arm.dh, arm.mass, arm.com, arm.inertia, arm.gravity, q, qd, qdd)
        np.testing.assert_allclose(tau, ref, atol=1e-6)


def test_frames_match_dh_chain_and_twin():
    arm = HumanArm()
    rng = np.random.default_rng(4)
    q = rng.uniform(-2, 2, (6, 3))
    chain = arm.chain()
    for qi, hand_cm in zip(q, chain.forward(q)):
        R, o = arm.frames(qi)
        R2, o2 = frames_np(arm.dh, qi)
        np.testing.assert_allclose(R, R2, atol=1e-13)
        np.testing.assert_allclose(o, o2, atol=1e-13)
        np.testing.assert_allclose(arm.hand(qi) * 100, hand_cm, atol=1e-10)
    # at rest the hand hangs straight down under the shoulder, in world coordinates
    np.testing.assert_allclose(arm.world(arm.hand(np.zeros(3))), [0, 0, -0.7], atol=1e-12)
    # positive SFE raises the arm forward, positive SAA sideways (to the left)
    assert arm.world(arm.hand([0.5, 0, 0]))[0] > 0.2
    assert arm.world(arm.hand([0, 0.5, 0]))[1] > 0.2


def test_forward_dynamics_inverts_inverse_dynamics_with_hand_force():
    arm = HumanArm()
    rng = np.random.default_rng(5)
    q, qd, qdd = rng.uniform(-1, 1, (3, 3))
    f = np.array([3.0, -2.0, 10.0])
    tau = arm.inverse_dynamics(q, qd, qdd) - arm.jacobian(q).T @ f
    np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau, f), qdd, atol=1e-9)
    np.testing.assert_allclose(forward_dynamics_np(arm, q, qd, tau, f), qdd, atol=1e-5)
    # the Jacobian against finite differences of the hand position
    J = arm.jacobian(q)
    eps = 1e-6
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        np.testing.assert_allclose(J[:, k], (arm.hand(q + e) - arm.hand(q - e)) / (2 * eps), atol=1e-8)


def test_energy_conserved_without_actuation_or_damping():
    arm = HumanArm(damping=0.0)
    q0, qd0 = np.array([1.0, 0.6, 1.2]), np.array([0.5, -1.0, 2.0])
    dt, T = 1e-3, 2000
    q, qd = arm.simulate(q0, qd0, np.zeros((T, 3)), dt)
    e = np.array([sum(arm.energy(a, b)) for a, b in zip(q[::50], qd[::50])])
    np.testing.assert_allclose(arm.energy(q[7], qd[7]), energy_np(arm.dh, arm.mass, arm.com, arm.inertia,
                                                                   arm.gravity, q[7], qd[7]), atol=1e-12)
    ke0 = arm.energy(q0, qd0)[0]
    assert np.abs(e - e[0]).max() < 1e-6 * (ke0 + 1.0)
    assert np.ptp(q[:, 0]) > 0.5  # it moved
    # with damping the energy only decreases
    arm_d = HumanArm(damping=0.5)
    q, qd = arm_d.simulate(q0, qd0, np.zeros((T, 3)), dt)
    e = np.array([sum(arm_d.energy(a, b)) for a, b in zip(q[::20], qd[::20])])
    assert (np.diff(e) < 1e-9).all()


def test_gravity_torque_holds_still_and_simulate_matches_twin():
    arm = HumanArm()
    q0 = np.array([0.8, 0.3, 1.0])
    tau = np.tile(arm.gravity_torque(q0), (200, 1))
    q, _ = arm.simulate(q0, np.zeros(3), tau, 1e-3)
    assert np.abs(q - q0).max() < 1e-10
    rng = np.random.default_rng(6)
    tau = rng.normal(0, 2, (30, 3))
    fext = rng.normal(0, 5, (30, 3))
    q1, v1 = arm.simulate(q0, np.zeros(3), tau, 2e-3, fext)
    q2, v2 = simulate_np(arm, q0, np.zeros(3), tau, 2e-3, fext)
    np.testing.assert_allclose(q1, q2, atol=1e-7)
    np.testing.assert_allclose(v1, v2, atol=1e-5)


def test_bad_parameters_are_named():
    with pytest.raises(DataError, match="mass of link 1"):
        SerialChainDynamics([(0, 1, 0, 0)] * 2, [1.0, 0.0], np.zeros((2, 3)), [np.eye(3)] * 2)
    with pytest.raises(DataError, match="inertia of link 0"):
        SerialChainDynamics([(0, 1, 0, 0)], [1.0], np.zeros((1, 3)), [-np.eye(3)])
    with pytest.raises(DataError, match="q0"):
        HumanArm().simulate([0, np.nan, 0], np.zeros(3), np.zeros((2, 3)), 1e-3)
