"""The motor side of the model: M1's three-neuron networks, the spinal cord (Eq. 6), the muscles (Eq. 7) and the
closed loop with the simulated arm (Billard & Schaal 2001, section 2.2).

Per DOF, the chain from the rehearsed sequence to the joint torque is:

1. **M1** (three neurons per DOF): two amplitude neurons (flexor / positive and extensor / negative
   direction) whose activity is the displacement to produce in the current segment, and one frequency
   neuron whose activity is the segment's rate ``1 / (2 T)`` (the segment is half an oscillation of the
   joint). :func:`m1_commands` computes them; :func:`reference` turns them into the joint reference
   through the segmentation points, a monotone cubic (zero velocity where the DOF reverses, a smooth
   pass where it continues): this is our reading of how the spinal oscillation shapes one segment.
2. **PM feedback** (the ``delta(y_S, y_TC pi/8)`` term of Eqs. 8-9, which the paper itself calls "the PID
   control term"): *interpretation:* the threshold function comparing the joint's actual deviation with
   the demonstrated one is read as the error between the two, fed back with proportional, integral and
   derivative gains.
3. **First-order inverse dynamics** (Eqs. 10-12): the M1 drive scales the desired acceleration by the
   limb's moment of inertia about the DOF, ``I_l(t)``; we take the diagonal of the joint-space inertia
   matrix at the current posture (Eq. 11 uses the relaxed posture; Eq. 12 is garbled in the extraction
   and would make the elbow's inertia vanish at rest, so it is not used). The avatar also cancels the
   internal torques (gravity; the paper: "receiving torques to cancel the internal perturbations"), and
   the drive pre-compensates the muscles' passive spring and damper at the reference.
4. **Spinal cord** (Eq. 6): per DOF a flexor and an extensor motoneuron, leaky integrators
   ``tau dm/dt = -m + sum w x`` with output ``x = 1 / (1 + exp(-(m + b)))``; the flexor receives ``+2 u / alpha``
   and the extensor ``-2 u / alpha`` from M1 (reciprocal innervation). *Interpretation:* the extracted
   text gives the output as ``(1 + e^(m + b))^-1``; we use the usual increasing sigmoid.
5. **Muscles** (Eq. 7): ``T = alpha (M_f - M_e) - beta (M_f + M_e + gamma) dphi - delta d(dphi)/dt``,
   with ``dphi`` the joint angle minus its rest angle (zero). *Interpretation:* the extracted equation has
   ``+`` signs throughout; a spring-damper muscle restores toward rest, so the stiffness and damping
   terms are written with their restoring sign and positive coefficients. With ``b = 0`` the pair's
   outputs sum to 1, so ``alpha (M_f - M_e) = alpha tanh(u / alpha)``: the command, saturated at the
   muscle's largest torque ``alpha``.

The loop runs in one numba kernel (:func:`motor_loop`) on the arm dynamics of :mod:`fgkin_robots.dynamics`
(fixed-step RK4), or on decoupled unit inertias for data that are not arm joint angles.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

from ..dynamics import mass_matrix, rk4_step, rnea

__all__ = ["MotorParams", "m1_commands", "reference", "motor_loop", "motor_loop_np", "run_motor"]


def m1_commands(times, positions):
    """M1 activities per segment: amplitude (positive direction), amplitude (negative direction), frequency.

    Parameters
    ----------
    times : array_like of shape (K,)
        Segmentation times (s), increasing.
    positions : array_like of shape (K, D)
        Joint targets at those times.

    Returns
    -------
    ndarray of shape (K - 1, D, 3)
        ``[..., 0]`` and ``[..., 1]``: displacement in the positive / negative direction (rad);
        ``[..., 2]``: frequency ``1 / (2 T)`` of the half-oscillation (Hz).
    """
    t = np.asarray(times, float)
    p = np.asarray(positions, float)
    d = np.diff(p, axis=0)
    T = np.diff(t)[:, None]
    return np.stack([np.maximum(d, 0), np.maximum(-d, 0), np.broadcast_to(0.5 / T, d.shape)], axis=-1)


def reference(t_grid, times, positions):
    """Joint reference through the segmentation points: position, velocity and acceleration on ``t_grid``.

    A cubic Hermite curve with the monotone (PCHIP) slopes at the inner points and zero slope at the first
    and last (the movement starts and ends at rest); before the first point and after the last the
    reference holds still.

    Parameters
    ----------
    t_grid : array_like of shape (G,)
        Times to evaluate (s).
    times : array_like of shape (P,)
        Times of the segmentation points (s), increasing.
    positions : array_like of shape (P, D)
        Joint angles at those points (rad).

    Returns
    -------
    q, qd, qdd : ndarray of shape (G, D)
        Position (rad), velocity (rad/s) and acceleration (rad/s^2).
    """
    t_grid = np.asarray(t_grid, float)
    times = np.asarray(times, float)
    positions = np.asarray(positions, float)
    if len(times) < 2:
        q = np.broadcast_to(positions[0], (len(t_grid), positions.shape[1])).copy()
        return q, np.zeros_like(q), np.zeros_like(q)
    # monotone cubic (PCHIP) slopes at the points, zero at the first and last (the start and the stop are rest)
    slopes = PchipInterpolator(times, positions, axis=0)(times, 1)
    slopes[0] = 0.0
    slopes[-1] = 0.0
    f = CubicHermiteSpline(times, positions, slopes, axis=0)
    tc = np.clip(t_grid, times[0], times[-1])
    inside = ((t_grid >= times[0]) & (t_grid <= times[-1]))[:, None]
    return f(tc), f(tc, 1) * inside, f(tc, 2) * inside


class MotorParams:
    """Gains of the motor loop, one value per DOF (arrays of shape (n,)).

    Parameters
    ----------
    kp, ki, kd : array_like
        PID gains of the PM feedback (N m / rad, N m / (rad s), N m s / rad).
    alpha : array_like
        Largest muscle torque (Eq. 7), N m.
    beta, gamma, delta : array_like
        Muscle stiffness gain (N m / rad), tonic term, damping (N m s / rad) of Eq. 7.
    tau_spinal : float
        Time constant of the spinal motoneurons (Eq. 6), s.
    bias : float
        Motoneuron bias b (Eq. 6).
    i_limit : array_like
        Anti-windup bound of the integral term, N m.
    """

    def __init__(self, kp, ki, kd, alpha, beta, gamma, delta, tau_spinal=0.01, bias=0.0, i_limit=None):
        n = len(np.atleast_1d(kp))
        f = lambda v: np.ascontiguousarray(np.broadcast_to(np.asarray(v, float), (n,)).copy())
        self.kp, self.ki, self.kd = f(kp), f(ki), f(kd)
        self.alpha, self.beta, self.gamma, self.delta = f(alpha), f(beta), f(gamma), f(delta)
        self.tau_spinal = float(tau_spinal)
        self.bias = float(bias)
        self.i_limit = f(0.5 * self.alpha if i_limit is None else i_limit)


@njit(cache=True)
def _sig(x):
    return 1.0 / (1.0 + np.exp(-x))


@njit(cache=True)
def motor_loop(plant, dh, mass, com, inertia, gravity, damping, tool, unit_inertia, q0, qref, vref, aref, fext,
               text, dt, kp, ki, kd, alpha, beta, gamma, delta, tau_sp, bias, i_limit,
               q_out, qd_out, torque_out, mf_out, me_out):
    """The closed loop PM feedback + inverse dynamics -> spinal cord (Eq. 6) -> muscles (Eq. 7) -> plant.

    ``plant`` 0: the serial chain (``dh`` ...; hand force ``fext`` (T, 3) in the base frame, gravity
    compensated); 1: decoupled inertias ``unit_inertia`` (n,) with damping. ``text`` (T, n) are external
    joint torques. References ``qref, vref, aref`` are (T, n), one row per step of ``dt``. Outputs: states
    ``q_out, qd_out`` (T + 1, n), muscle torques and motoneuron outputs (T, n).

    Parameters
    ----------
    plant : int
        0: the serial chain; 1: decoupled inertias.
    dh, mass, com, inertia, gravity, damping, tool : ndarray
        The chain, as :class:`~fgkin_robots.dynamics.SerialChainDynamics` holds it (SI units).
    unit_inertia : ndarray of shape (n,)
        Inertias of the decoupled plant (kg m^2).
    q0 : ndarray of shape (n,)
        Initial joint angles (rad).
    qref, vref, aref : ndarray of shape (T, n)
        Reference positions (rad), velocities (rad/s), accelerations (rad/s^2).
    fext : ndarray of shape (T, 3)
        Hand force per step (N, base frame).
    text : ndarray of shape (T, n)
        External joint torques per step (N m).
    dt : float
        Step (s).
    kp, ki, kd, alpha, beta, gamma, delta, i_limit : ndarray of shape (n,)
        The gains of :class:`MotorParams`.
    tau_sp, bias : float
        Spinal time constant (s) and motoneuron bias (:class:`MotorParams`).
    q_out, qd_out : ndarray of shape (T + 1, n)
        Output: joint angles and velocities.
    torque_out, mf_out, me_out : ndarray of shape (T, n)
        Output: muscle torques (N m) and flexor / extensor motoneuron outputs.
    """
    n = q0.shape[0]
    T = qref.shape[0]
    q = q0.copy()
    qd = np.zeros(n)
    q_out[0] = q
    qd_out[0] = qd
    zero = np.zeros(n)
    g = np.zeros(n)
    M = np.empty((n, n))
    integ = np.zeros(n)
    mf = np.zeros(n)
    me = np.zeros(n)
    u = np.zeros(n)
    tau = np.zeros(n)
    acc = np.empty(n)
    for t in range(T):
        if plant == 0:
            rnea(dh, mass, com, inertia, gravity, q, zero, zero, g)
            mass_matrix(dh, mass, com, inertia, q, M)
        for i in range(n):
            I_l = M[i, i] if plant == 0 else unit_inertia[i]
            e = qref[t, i] - q[i]
            integ[i] += ki[i] * e * dt
            if integ[i] > i_limit[i]:
                integ[i] = i_limit[i]
            elif integ[i] < -i_limit[i]:
                integ[i] = -i_limit[i]
            Mf = _sig(mf[i] + bias)
            Me = _sig(me[i] + bias)
            passive = beta[i] * (Mf + Me + gamma[i]) * qref[t, i] + delta[i] * vref[t, i]
            u[i] = I_l * aref[t, i] + kp[i] * e + integ[i] + kd[i] * (vref[t, i] - qd[i]) + passive
            if plant == 0:
                u[i] += g[i]
            if t == 0:  # start the motoneurons at their steady state (no start-up transient)
                mf[i] = 2.0 * u[i] / alpha[i]
                me[i] = -mf[i]
            else:
                mf[i] += dt / tau_sp * (-mf[i] + 2.0 * u[i] / alpha[i])
                me[i] += dt / tau_sp * (-me[i] - 2.0 * u[i] / alpha[i])
            Mf = _sig(mf[i] + bias)
            Me = _sig(me[i] + bias)
            tau[i] = alpha[i] * (Mf - Me) - beta[i] * (Mf + Me + gamma[i]) * q[i] - delta[i] * qd[i]
            torque_out[t, i] = tau[i]
            mf_out[t, i] = Mf
            me_out[t, i] = Me
        if plant == 0:
            for i in range(n):
                acc[i] = tau[i] + text[t, i]
            rk4_step(dh, mass, com, inertia, gravity, damping, tool, q, qd, acc, fext[t], dt)
        else:
            for i in range(n):  # exact step of I qdd = tau - d qd (torque held), semi-implicit in the damping
                qd[i] = (qd[i] + dt * (tau[i] + text[t, i]) / unit_inertia[i]) \
                    / (1.0 + dt * damping[i] / unit_inertia[i])
                q[i] += dt * qd[i]
        q_out[t + 1] = q
        qd_out[t + 1] = qd


def motor_loop_np(plant, arm, unit_inertia, q0, qref, vref, aref, fext, text, dt, p: MotorParams):
    """Plain-numpy twin of :func:`motor_loop` (on :func:`fgkin_robots.dynamics.forward_dynamics_np`).

    Parameters
    ----------
    plant : int
        0: the serial chain ``arm`` (gravity compensated, hand force
        ``fext``); 1: decoupled inertias ``unit_inertia`` with damping.
    arm : SerialChainDynamics
        The simulated body (its ``dh``, ``mass``, ... arrays; unused but
        required for ``plant`` 1).
    unit_inertia : ndarray of shape (n,)
        Inertias of the decoupled plant (kg m^2).
    q0 : ndarray of shape (n,)
        Initial joint angles (rad).
    qref, vref, aref : ndarray of shape (T, n)
        Reference positions (rad), velocities (rad/s) and accelerations
        (rad/s^2), one row per step.
    fext : ndarray of shape (T, 3)
        Hand force per step (N, base frame).
    text : ndarray of shape (T, n)
        External joint torques per step (N m).
    dt : float
        Step (s).
    p : MotorParams
        The gains.

    Returns
    -------
    dict of str to ndarray
        ``q``, ``qd`` (T + 1, n); ``torque``, ``M_f``, ``M_e`` (T, n).
    """
    from ..dynamics import forward_dynamics_np, mass_matrix_np, rnea_np

    n = len(q0)
    q, qd = np.array(q0, float), np.zeros(n)
    integ, mf, me = np.zeros(n), np.zeros(n), np.zeros(n)
    qs, taus = [q.copy()], []
    sig = lambda x: 1 / (1 + np.exp(-x))
    for t in range(len(qref)):
        if plant == 0:
            g = rnea_np(arm.dh, arm.mass, arm.com, arm.inertia, arm.gravity, q, np.zeros(n), np.zeros(n))
            I_l = np.diag(mass_matrix_np(arm.dh, arm.mass, arm.com, arm.inertia, q))
        else:
            g, I_l = np.zeros(n), np.asarray(unit_inertia, float)
        e = qref[t] - q
        integ = np.clip(integ + p.ki * e * dt, -p.i_limit, p.i_limit)
        Mf, Me = sig(mf + p.bias), sig(me + p.bias)
        u = I_l * aref[t] + p.kp * e + integ + p.kd * (vref[t] - qd) + p.beta * (Mf + Me + p.gamma) * qref[t] \
            + p.delta * vref[t] + g
        if t == 0:
            mf, me = 2 * u / p.alpha, -2 * u / p.alpha
        else:
            mf = mf + dt / p.tau_spinal * (-mf + 2 * u / p.alpha)
            me = me + dt / p.tau_spinal * (-me - 2 * u / p.alpha)
        Mf, Me = sig(mf + p.bias), sig(me + p.bias)
        tau = p.alpha * (Mf - Me) - p.beta * (Mf + Me + p.gamma) * q - p.delta * qd
        taus.append(tau)
        if plant == 0:
            fd = lambda qq, vv, t=t, tau=tau: forward_dynamics_np(arm, qq, vv, tau + text[t], fext[t])
            a1 = fd(q, qd)
            v2 = qd + 0.5 * dt * a1
            a2 = fd(q + 0.5 * dt * qd, v2)
            v3 = qd + 0.5 * dt * a2
            a3 = fd(q + 0.5 * dt * v2, v3)
            v4 = qd + dt * a3
            a4 = fd(q + dt * v3, v4)
            q = q + dt / 6 * (qd + 2 * v2 + 2 * v3 + v4)
            qd = qd + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        else:
            qd = (qd + dt * (tau + text[t]) / unit_inertia) / (1 + dt * arm.damping / unit_inertia)
            q = q + dt * qd
        qs.append(q.copy())
    return np.array(qs), np.array(taus)


def run_motor(plant, arm, unit_inertia, q0, qref, vref, aref, dt, params: MotorParams, fext=None, text=None):
    """Run :func:`motor_loop`.

    Parameters
    ----------
    plant : int
        0: the serial chain ``arm`` (gravity compensated, hand force
        ``fext``); 1: decoupled inertias ``unit_inertia`` with damping.
    arm : SerialChainDynamics
        The simulated body (its ``dh``, ``mass``, ... arrays; unused but
        required for ``plant`` 1).
    unit_inertia : ndarray of shape (n,)
        Inertias of the decoupled plant (kg m^2).
    q0 : ndarray of shape (n,)
        Initial joint angles (rad).
    qref, vref, aref : ndarray of shape (T, n)
        Reference positions (rad), velocities (rad/s) and accelerations
        (rad/s^2), one row per step.
    dt : float
        Step (s).
    params : MotorParams
        The gains.
    fext : array_like of shape (T, 3), optional
        Hand force per step (N, base frame; default none).
    text : array_like of shape (T, n), optional
        External joint torques per step (N m; default none).

    Returns
    -------
    dict of str to ndarray
        ``q``, ``qd`` (T + 1, n): joint angles (rad) and velocities
        (rad/s); ``torque`` (N m), ``M_f``, ``M_e`` (motoneuron outputs), (T, n).
    """
    T, n = qref.shape
    fext = np.zeros((T, 3)) if fext is None else np.ascontiguousarray(fext, dtype=float)
    text = np.zeros((T, n)) if text is None else np.ascontiguousarray(text, dtype=float)
    out = {k: np.empty((T + 1, n)) for k in ("q", "qd")}
    out.update({k: np.empty((T, n)) for k in ("torque", "M_f", "M_e")})
    c = np.ascontiguousarray
    motor_loop(int(plant), arm.dh, arm.mass, arm.com, arm.inertia, arm.gravity, arm.damping, arm.tool,
               c(unit_inertia, dtype=float), c(q0, dtype=float), c(qref), c(vref), c(aref), fext, text, float(dt),
               params.kp, params.ki, params.kd, params.alpha, params.beta, params.gamma, params.delta,
               params.tau_spinal, params.bias, params.i_limit, out["q"], out["qd"], out["torque"], out["M_f"],
               out["M_e"])
    return out
