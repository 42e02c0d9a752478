"""Rigid-body dynamics of a serial chain of revolute joints (numba), and a 3-DOF human-like arm.

The chain is described by classic Denavit-Hartenberg rows ``(d, a, alpha,
theta_offset)`` (the same convention as :class:`fgkin_robots.kinematics.DHChain`,
``T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha)``, but here in metres, because dynamics
wants SI units). Joint ``i`` turns about ``z_{i-1}``; link ``i`` is rigid with
frame ``i``, its centre of mass and inertia tensor are given in that frame.

Kernels (plain functions over flat arrays, compiled once with ``cache=True``):

- :func:`rnea` recursive Newton-Euler inverse dynamics in the base frame,
- :func:`mass_matrix` the joint-space inertia matrix, column by column from RNEA,
- :func:`forward_dynamics` ``qdd = M^-1 (tau + J^T f - c(q, qd) - g(q) - D qd)``
  with a Cholesky solve,
- :func:`simulate` fixed-step fourth-order Runge-Kutta under given torques
  and hand forces (zero-order hold per step).

Units: m, kg, s, rad, N, N m. Gravity is a vector in the base frame (m/s^2).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fgkin import DataError

from .kinematics import DHChain

__all__ = ["SerialChainDynamics", "HumanArm", "rnea", "mass_matrix", "forward_dynamics", "simulate",
           "frames", "hand_jacobian", "energy"]


# ---------------------------------------------------------------------------------------------- kernels
@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def frames(dh, q, R, o):
    """Rotations and origins of frames 0..n in the base frame (written in place).

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    q : ndarray of shape (n,)
        Joint angles (rad).
    R : ndarray of shape (n + 1, 3, 3)
        Output: rotations.
    o : ndarray of shape (n + 1, 3)
        Output: origins (m).
    """
    n = dh.shape[0]
    for r in range(3):
        for c in range(3):
            R[0, r, c] = 1.0 if r == c else 0.0
        o[0, r] = 0.0
    A = np.empty((3, 3))
    for i in range(n):
        d, a, al, off = dh[i, 0], dh[i, 1], dh[i, 2], dh[i, 3]
        th = q[i] + off
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        A[0, 0], A[0, 1], A[0, 2] = ct, -st * ca, st * sa
        A[1, 0], A[1, 1], A[1, 2] = st, ct * ca, -ct * sa
        A[2, 0], A[2, 1], A[2, 2] = 0.0, sa, ca
        p0, p1, p2 = a * ct, a * st, d
        for r in range(3):
            o[i + 1, r] = o[i, r] + R[i, r, 0] * p0 + R[i, r, 1] * p1 + R[i, r, 2] * p2
            for c in range(3):
                R[i + 1, r, c] = R[i, r, 0] * A[0, c] + R[i, r, 1] * A[1, c] + R[i, r, 2] * A[2, c]


@njit(cache=True)
def rnea(dh, mass, com, inertia, gravity, q, qd, qdd, tau):
    """Recursive Newton-Euler inverse dynamics (no joint damping): the joint torques ``tau`` (n,) that give
    accelerations ``qdd`` at state ``(q, qd)`` under ``gravity`` (base frame), written in place.

    Velocities, accelerations, forces and moments are all expressed in the base frame; the base
    accelerates at ``-gravity`` (the usual trick that puts gravity into every link's acceleration).

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    mass : ndarray of shape (n,)
        Link masses (kg).
    com : ndarray of shape (n, 3)
        Centres of mass in the link frames (m).
    inertia : ndarray of shape (n, 3, 3)
        Inertia tensors about the centres of mass, in the link frames (kg m^2).
    gravity : ndarray of shape (3,)
        Gravity in the base frame (m/s^2).
    q, qd, qdd : ndarray of shape (n,)
        Joint angles (rad), velocities (rad/s) and accelerations (rad/s^2).
    tau : ndarray of shape (n,)
        Output: joint torques (N m).
    """
    n = dh.shape[0]
    R = np.empty((n + 1, 3, 3))
    o = np.empty((n + 1, 3))
    frames(dh, q, R, o)
    w = np.zeros(3)
    wd = np.zeros(3)
    ao = np.empty(3)  # acceleration of the origin of the previous frame
    for k in range(3):
        ao[k] = -gravity[k]
    c = np.empty((n, 3))
    F = np.empty((n, 3))
    N = np.empty((n, 3))
    tmp = np.empty(3)
    tmp2 = np.empty(3)
    r = np.empty(3)
    z = np.empty(3)
    wz = np.empty(3)
    Iw = np.empty((3, 3))
    for i in range(n):
        for k in range(3):
            z[k] = R[i, k, 2]
        _cross(w, z, wz)
        for k in range(3):
            wd[k] = wd[k] + z[k] * qdd[i] + wz[k] * qd[i]
            w[k] = w[k] + z[k] * qd[i]
        # centre of mass of link i, in the base frame
        for k in range(3):
            c[i, k] = o[i + 1, k] + R[i + 1, k, 0] * com[i, 0] + R[i + 1, k, 1] * com[i, 1] + R[i + 1, k, 2] * com[i, 2]
        # acceleration of the centre of mass: a_o(i-1) + wd x r + w x (w x r), r = c - o_{i-1}
        for k in range(3):
            r[k] = c[i, k] - o[i, k]
        _cross(wd, r, tmp)
        _cross(w, r, tmp2)
        _cross(w, tmp2, r)
        for k in range(3):
            F[i, k] = mass[i] * (ao[k] + tmp[k] + r[k])
        # inertia in the base frame and Euler's equation
        for a_ in range(3):
            for b_ in range(3):
                s = 0.0
                for u in range(3):
                    for v in range(3):
                        s += R[i + 1, a_, u] * inertia[i, u, v] * R[i + 1, b_, v]
                Iw[a_, b_] = s
        for k in range(3):
            tmp[k] = Iw[k, 0] * w[0] + Iw[k, 1] * w[1] + Iw[k, 2] * w[2]
        _cross(w, tmp, tmp2)
        for k in range(3):
            N[i, k] = Iw[k, 0] * wd[0] + Iw[k, 1] * wd[1] + Iw[k, 2] * wd[2] + tmp2[k]
        # acceleration of the next origin o_i
        for k in range(3):
            r[k] = o[i + 1, k] - o[i, k]
        _cross(wd, r, tmp)
        _cross(w, r, tmp2)
        _cross(w, tmp2, r)
        for k in range(3):
            ao[k] = ao[k] + tmp[k] + r[k]
    f = np.zeros(3)    # force exerted on link i+1 by link i (outward recursion result)
    m = np.zeros(3)    # moment about o_i
    fn = np.empty(3)
    for i in range(n - 1, -1, -1):
        # moment about o_{i-1}: previous moment + (o_i - o_{i-1}) x f_{i+1} + (c_i - o_{i-1}) x F_i + N_i
        for k in range(3):
            r[k] = o[i + 1, k] - o[i, k]
        _cross(r, f, tmp)
        for k in range(3):
            r[k] = c[i, k] - o[i, k]
        _cross(r, F[i], tmp2)
        for k in range(3):
            m[k] = m[k] + tmp[k] + tmp2[k] + N[i, k]
            fn[k] = f[k] + F[i, k]
        for k in range(3):
            f[k] = fn[k]
        tau[i] = m[0] * R[i, 0, 2] + m[1] * R[i, 1, 2] + m[2] * R[i, 2, 2]


@njit(cache=True)
def mass_matrix(dh, mass, com, inertia, q, M):
    """Joint-space inertia at ``q``: column k is RNEA with ``qdd = e_k``, no velocity, no gravity.

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    mass : ndarray of shape (n,)
        Link masses (kg).
    com : ndarray of shape (n, 3)
        Centres of mass in the link frames (m).
    inertia : ndarray of shape (n, 3, 3)
        Inertia tensors about the centres of mass, in the link frames (kg m^2).
    q : ndarray of shape (n,)
        Joint angles (rad).
    M : ndarray of shape (n, n)
        Output: the inertia matrix (kg m^2), written in place.
    """
    n = dh.shape[0]
    zero = np.zeros(n)
    g0 = np.zeros(3)
    e = np.zeros(n)
    col = np.empty(n)
    for k in range(n):
        e[:] = 0.0
        e[k] = 1.0
        rnea(dh, mass, com, inertia, g0, q, zero, e, col)
        for i in range(n):
            M[i, k] = col[i]


@njit(cache=True)
def hand_jacobian(dh, q, tool, J):
    """Positional Jacobian of the hand point, in the base frame (written in place).

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    q : ndarray of shape (n,)
        Joint angles (rad).
    tool : ndarray of shape (3,)
        The point, in the last frame (m).
    J : ndarray of shape (3, n)
        Output: the Jacobian (m / rad).
    """
    n = dh.shape[0]
    R = np.empty((n + 1, 3, 3))
    o = np.empty((n + 1, 3))
    frames(dh, q, R, o)
    p = np.empty(3)
    for k in range(3):
        p[k] = o[n, k] + R[n, k, 0] * tool[0] + R[n, k, 1] * tool[1] + R[n, k, 2] * tool[2]
    z = np.empty(3)
    r = np.empty(3)
    col = np.empty(3)
    for i in range(n):
        for k in range(3):
            z[k] = R[i, k, 2]
            r[k] = p[k] - o[i, k]
        _cross(z, r, col)
        for k in range(3):
            J[k, i] = col[k]


@njit(cache=True)
def _cholesky_solve(M, b, x):
    n = M.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                L[i, i] = np.sqrt(s) if s > 0 else np.nan
            else:
                L[i, j] = s / L[j, j]
    y = np.empty(n)
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True)
def forward_dynamics(dh, mass, com, inertia, gravity, damping, tool, q, qd, tau, fext, qdd):
    """Joint accelerations under joint torques and a hand force (written in place).

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    mass : ndarray of shape (n,)
        Link masses (kg).
    com : ndarray of shape (n, 3)
        Centres of mass in the link frames (m).
    inertia : ndarray of shape (n, 3, 3)
        Inertia tensors about the centres of mass, in the link frames (kg m^2).
    gravity : ndarray of shape (3,)
        Gravity in the base frame (m/s^2).
    damping : ndarray of shape (n,)
        Viscous joint damping (N m s / rad).
    tool : ndarray of shape (3,)
        Hand point in the last frame (m).
    q : ndarray of shape (n,)
        Joint angles (rad).
    qd : ndarray of shape (n,)
        Joint velocities (rad/s).
    tau : ndarray of shape (n,)
        Joint torques (N m).
    fext : ndarray of shape (3,)
        Force at the hand point (N, base frame).
    qdd : ndarray of shape (n,)
        Output: accelerations (rad/s^2).
    """
    n = dh.shape[0]
    zero = np.zeros(n)
    h = np.empty(n)
    rnea(dh, mass, com, inertia, gravity, q, qd, zero, h)
    M = np.empty((n, n))
    mass_matrix(dh, mass, com, inertia, q, M)
    J = np.empty((3, n))
    hand_jacobian(dh, q, tool, J)
    b = np.empty(n)
    for i in range(n):
        b[i] = tau[i] - h[i] - damping[i] * qd[i] + J[0, i] * fext[0] + J[1, i] * fext[1] + J[2, i] * fext[2]
    _cholesky_solve(M, b, qdd)


@njit(cache=True)
def rk4_step(dh, mass, com, inertia, gravity, damping, tool, q, qd, tau, fext, dt):
    """One fourth-order Runge-Kutta step with ``tau`` and ``fext`` held; updates ``q``, ``qd`` in place.

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    mass : ndarray of shape (n,)
        Link masses (kg).
    com : ndarray of shape (n, 3)
        Centres of mass in the link frames (m).
    inertia : ndarray of shape (n, 3, 3)
        Inertia tensors about the centres of mass, in the link frames (kg m^2).
    gravity : ndarray of shape (3,)
        Gravity in the base frame (m/s^2).
    damping : ndarray of shape (n,)
        Viscous joint damping (N m s / rad).
    tool : ndarray of shape (3,)
        Hand point in the last frame (m).
    q : ndarray of shape (n,)
        Joint angles (rad).
    qd : ndarray of shape (n,)
        Joint velocities (rad/s).
    tau : ndarray of shape (n,)
        Joint torques (N m).
    fext : ndarray of shape (3,)
        Force at the hand point (N, base frame).
    dt : float
        Step (s).
    """
    n = q.shape[0]
    k1q = qd.copy()
    k1v = np.empty(n)
    forward_dynamics(dh, mass, com, inertia, gravity, damping, tool, q, qd, tau, fext, k1v)
    q2 = q + 0.5 * dt * k1q
    v2 = qd + 0.5 * dt * k1v
    k2v = np.empty(n)
    forward_dynamics(dh, mass, com, inertia, gravity, damping, tool, q2, v2, tau, fext, k2v)
    q3 = q + 0.5 * dt * v2
    v3 = qd + 0.5 * dt * k2v
    k3v = np.empty(n)
    forward_dynamics(dh, mass, com, inertia, gravity, damping, tool, q3, v3, tau, fext, k3v)
    q4 = q + dt * v3
    v4 = qd + dt * k3v
    k4v = np.empty(n)
    forward_dynamics(dh, mass, com, inertia, gravity, damping, tool, q4, v4, tau, fext, k4v)
    for i in range(n):
        q[i] += dt / 6.0 * (k1q[i] + 2 * v2[i] + 2 * v3[i] + v4[i])
        qd[i] += dt / 6.0 * (k1v[i] + 2 * k2v[i] + 2 * k3v[i] + k4v[i])


@njit(cache=True)
def simulate(dh, mass, com, inertia, gravity, damping, tool, q0, qd0, tau_seq, fext_seq, dt, q_out, qd_out):
    """Integrate under a torque and hand-force sequence, one RK4 step of ``dt`` per row.

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    mass : ndarray of shape (n,)
        Link masses (kg).
    com : ndarray of shape (n, 3)
        Centres of mass in the link frames (m).
    inertia : ndarray of shape (n, 3, 3)
        Inertia tensors about the centres of mass, in the link frames (kg m^2).
    gravity : ndarray of shape (3,)
        Gravity in the base frame (m/s^2).
    damping : ndarray of shape (n,)
        Viscous joint damping (N m s / rad).
    tool : ndarray of shape (3,)
        Hand point in the last frame (m).
    q0, qd0 : ndarray of shape (n,)
        Initial joint angles (rad) and velocities (rad/s).
    tau_seq : ndarray of shape (T, n)
        Joint torques per step (N m).
    fext_seq : ndarray of shape (T, 3)
        Hand forces per step (N, base frame).
    dt : float
        Step (s).
    q_out, qd_out : ndarray of shape (T + 1, n)
        Output: the states, row 0 the initial one.
    """
    q = q0.copy()
    qd = qd0.copy()
    q_out[0] = q
    qd_out[0] = qd
    for t in range(tau_seq.shape[0]):
        rk4_step(dh, mass, com, inertia, gravity, damping, tool, q, qd, tau_seq[t], fext_seq[t], dt)
        q_out[t + 1] = q
        qd_out[t + 1] = qd


@njit(cache=True)
def energy(dh, mass, com, inertia, gravity, q, qd):
    """Kinetic and potential energy at a state; potential ``-sum_i m_i g^T c_i``.

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    mass : ndarray of shape (n,)
        Link masses (kg).
    com : ndarray of shape (n, 3)
        Centres of mass in the link frames (m).
    inertia : ndarray of shape (n, 3, 3)
        Inertia tensors about the centres of mass, in the link frames (kg m^2).
    gravity : ndarray of shape (3,)
        Gravity in the base frame (m/s^2).
    q : ndarray of shape (n,)
        Joint angles (rad).
    qd : ndarray of shape (n,)
        Joint velocities (rad/s).

    Returns
    -------
    kinetic, potential : float
        J.
    """
    n = dh.shape[0]
    M = np.empty((n, n))
    mass_matrix(dh, mass, com, inertia, q, M)
    ke = 0.0
    for i in range(n):
        for j in range(n):
            ke += 0.5 * qd[i] * M[i, j] * qd[j]
    R = np.empty((n + 1, 3, 3))
    o = np.empty((n + 1, 3))
    frames(dh, q, R, o)
    pe = 0.0
    for i in range(n):
        for k in range(3):
            ck = o[i + 1, k] + R[i + 1, k, 0] * com[i, 0] + R[i + 1, k, 1] * com[i, 1] + R[i + 1, k, 2] * com[i, 2]
            pe -= mass[i] * gravity[k] * ck
    return ke, pe


# ---------------------------------------------------------------------------------------------- classes
def _vec(x, n, what):
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    a = a.reshape(-1)
    if a.shape[0] != n:
        raise DataError(f"{what}: expected {n} values, got {a.shape[0]}")
    if not np.isfinite(a).all():
        raise DataError(f"{what}: values must be finite, got {a}")
    return a


class SerialChainDynamics:
    """Dynamics of a serial chain of revolute joints built on DH rows.

    Parameters
    ----------
    dh : array_like of shape (n, 4)
        Rows ``(d, a, alpha, theta_offset)``: m, m, rad, rad.
    mass : array_like of shape (n,)
        Link masses in kg (positive).
    com : array_like of shape (n, 3)
        Centre of mass of link i in frame i, m.
    inertia : array_like of shape (n, 3, 3)
        Inertia tensor of link i about its centre of mass, in frame i, kg m^2 (symmetric positive definite).
    gravity : array_like of shape (3,)
        Gravity in the base frame, m/s^2.
    damping : float or array_like of shape (n,)
        Viscous joint damping, N m s / rad.
    tool : array_like of shape (3,)
        Hand point in the last frame, m (where external forces act).
    base_rotation : array_like of shape (3, 3), optional
        Columns are the base frame's axes in world coordinates (for display and MJCF export).
    names : sequence of str, optional
        Joint names.

    Raises
    ------
    DataError
        Shapes that do not match, non-finite values, non-positive masses or an inertia
        that is not symmetric positive definite (naming the link).
    """

    def __init__(self, dh, mass, com, inertia, gravity=(0.0, 0.0, -9.81), damping=0.0, tool=(0.0, 0.0, 0.0),
                 base_rotation=None, names=None):
        self.dh = np.ascontiguousarray(np.asarray(dh, dtype=float))
        if self.dh.ndim != 2 or self.dh.shape[1] != 4:
            raise DataError(f"dh must have shape (n, 4), got {self.dh.shape}")
        n = self.n = self.dh.shape[0]
        self.mass = _vec(mass, n, "mass")
        if (self.mass <= 0).any():
            raise DataError(f"mass of link {int(np.flatnonzero(self.mass <= 0)[0])} must be positive")
        self.com = np.ascontiguousarray(np.asarray(com, dtype=float).reshape(n, 3))
        self.inertia = np.ascontiguousarray(np.asarray(inertia, dtype=float).reshape(n, 3, 3))
        for i in range(n):
            Ii = self.inertia[i]
            if not np.allclose(Ii, Ii.T) or np.linalg.eigvalsh(0.5 * (Ii + Ii.T)).min() <= 0:
                raise DataError(f"inertia of link {i} must be symmetric positive definite, got {Ii.tolist()}")
        self.gravity = _vec(gravity, 3, "gravity")
        self.damping = _vec(damping, n, "damping")
        self.tool = _vec(tool, 3, "tool")
        self.base_rotation = np.eye(3) if base_rotation is None else np.asarray(base_rotation, dtype=float)
        self.names = tuple(names) if names is not None else tuple(f"q{i}" for i in range(n))

    # ---- helpers
    def _state(self, q, what="q"):
        return np.ascontiguousarray(_vec(q, self.n, what))

    @property
    def total_mass(self) -> float:
        """Sum of the link masses, kg."""
        return float(self.mass.sum())

    def chain(self) -> DHChain:
        """The same kinematics as a :class:`~fgkin_robots.kinematics.DHChain`.

        Returns
        -------
        DHChain
            With lengths in cm (the kinematics module's unit).
        """
        dh = self.dh.copy()
        dh[:, :2] *= 100.0
        return DHChain(dh, names=list(self.names))

    def frames(self, q):
        """Frames 0..n in the base frame.

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).

        Returns
        -------
        R : ndarray of shape (n + 1, 3, 3)
            Rotations.
        o : ndarray of shape (n + 1, 3)
            Origins (m).

        Raises
        ------
        DataError
            A state of the wrong length or with non-finite values.
        """
        R = np.empty((self.n + 1, 3, 3))
        o = np.empty((self.n + 1, 3))
        frames(self.dh, self._state(q), R, o)
        return R, o

    def hand(self, q):
        """The hand point in the base frame.

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).

        Returns
        -------
        ndarray of shape (3,)
            Position (m).

        Raises
        ------
        DataError
            A state of the wrong length or with non-finite values.
        """
        R, o = self.frames(q)
        return o[-1] + R[-1] @ self.tool

    def inverse_dynamics(self, q, qd, qdd):
        """Joint torques for a motion (RNEA plus joint damping).

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).
        qd : array_like of shape (n,)
            Joint velocities (rad/s).
        qdd : array_like of shape (n,)
            Joint accelerations (rad/s^2).

        Returns
        -------
        ndarray of shape (n,)
            Torques (N m).

        Raises
        ------
        DataError
            A state of the wrong length or with non-finite values.
        """
        tau = np.empty(self.n)
        qd = self._state(qd, "qd")
        rnea(self.dh, self.mass, self.com, self.inertia, self.gravity, self._state(q), qd,
             self._state(qdd, "qdd"), tau)
        return tau + self.damping * qd

    def gravity_torque(self, q):
        """Torques that hold the chain still at ``q`` against gravity.

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).

        Returns
        -------
        ndarray of shape (n,)
            Torques (N m).

        Raises
        ------
        DataError
            A state of the wrong length or with non-finite values.
        """
        z = np.zeros(self.n)
        tau = np.empty(self.n)
        rnea(self.dh, self.mass, self.com, self.inertia, self.gravity, self._state(q), z, z, tau)
        return tau

    def mass_matrix(self, q):
        """Joint-space inertia matrix.

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).

        Returns
        -------
        ndarray of shape (n, n)
            Symmetric positive definite, kg m^2.

        Raises
        ------
        DataError
            A state of the wrong length or with non-finite values.
        """
        M = np.empty((self.n, self.n))
        mass_matrix(self.dh, self.mass, self.com, self.inertia, self._state(q), M)
        return M

    def jacobian(self, q):
        """Positional Jacobian of the hand point.

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).

        Returns
        -------
        ndarray of shape (3, n)
            In m / rad, base frame.

        Raises
        ------
        DataError
            A state of the wrong length or with non-finite values.
        """
        J = np.empty((3, self.n))
        hand_jacobian(self.dh, self._state(q), self.tool, J)
        return J

    def forward_dynamics(self, q, qd, tau, fext=(0.0, 0.0, 0.0)):
        """Joint accelerations under torques and a hand force.

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).
        qd : array_like of shape (n,)
            Joint velocities (rad/s).
        tau : array_like of shape (n,)
            Joint torques (N m).
        fext : array_like of shape (3,)
            Force on the hand point (N, base frame).

        Returns
        -------
        ndarray of shape (n,)
            Accelerations (rad/s^2).

        Raises
        ------
        DataError
            A state of the wrong length or with non-finite values.
        """
        out = np.empty(self.n)
        forward_dynamics(self.dh, self.mass, self.com, self.inertia, self.gravity, self.damping, self.tool,
                         self._state(q), self._state(qd, "qd"), self._state(tau, "tau"),
                         np.ascontiguousarray(_vec(fext, 3, "fext")), out)
        return out

    def energy(self, q, qd):
        """Kinetic and potential energy.

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).
        qd : array_like of shape (n,)
            Joint velocities (rad/s).

        Returns
        -------
        kinetic : float
            J.
        potential : float
            J (zero at the base's height).

        Raises
        ------
        DataError
            A state of the wrong length or with non-finite values.
        """
        return energy(self.dh, self.mass, self.com, self.inertia, self.gravity, self._state(q), self._state(qd, "qd"))

    def simulate(self, q0, qd0, tau, dt, fext=None):
        """Fixed-step RK4 integration under a torque sequence.

        Parameters
        ----------
        q0, qd0 : array_like of shape (n,)
            Initial joint angles (rad) and velocities (rad/s).
        tau : array_like of shape (T, n)
            Joint torques (N m), held constant over each step.
        dt : float
            Step in s.
        fext : array_like of shape (T, 3), optional
            Force at the hand point (N, base frame) per step.

        Returns
        -------
        q, qd : ndarray of shape (T + 1, n)
        """
        tau = np.ascontiguousarray(np.asarray(tau, dtype=float).reshape(-1, self.n))
        if not np.isfinite(tau).all():
            raise DataError("tau: torques must be finite")
        if not (np.isfinite(dt) and dt > 0):
            raise DataError(f"dt must be a positive step in s, got {dt!r}")
        T = tau.shape[0]
        f = np.zeros((T, 3)) if fext is None else np.ascontiguousarray(np.asarray(fext, dtype=float).reshape(T, 3))
        q_out = np.empty((T + 1, self.n))
        qd_out = np.empty((T + 1, self.n))
        simulate(self.dh, self.mass, self.com, self.inertia, self.gravity, self.damping, self.tool,
                 self._state(q0, "q0"), self._state(qd0, "qd0"), tau, f, float(dt), q_out, qd_out)
        return q_out, qd_out

    def world(self, v):
        """Base-frame vectors in world coordinates.

        Parameters
        ----------
        v : array_like of shape (..., 3)
            Vectors in the base frame.

        Returns
        -------
        ndarray of shape (..., 3)
            The same vectors in world coordinates (``base_rotation``).
        """
        return np.asarray(v) @ self.base_rotation.T


def _rod_inertia(m, length, radius):
    """Inertia of a solid cylinder along x about its centre, kg m^2."""
    ix = 0.5 * m * radius ** 2
    it = m * (3 * radius ** 2 + length ** 2) / 12.0
    return np.diag([ix, it, it])


class HumanArm(SerialChainDynamics):
    """A 3-DOF human-like left arm: shoulder flexion/extension (SFE), shoulder abduction/adduction (SAA), elbow (EB).

    World frame: x forward, y to the subject's left, z up, shoulder at the origin. At ``q = 0`` the
    arm hangs along the body. Positive SFE raises the arm forward, positive SAA raises it sideways
    (outwards, to the left), positive EB bends the elbow (forearm forward when the arm hangs).

    DH rows (m, rad): SFE ``(0, 0, -pi/2, 0)``, SAA ``(0, L_u, pi/2, 0)``, EB ``(0, L_f, 0, 0)``; the base
    frame's x axis points down, so gravity is ``(+g, 0, 0)`` in the base frame. Segments are solid
    cylinders; the forearm segment includes the hand (hand point at its end). The massless virtual
    link between the two shoulder axes gets a token 10 g so both backends accept it.

    Default values are for a 70 kg adult (segment masses and centres of mass after the usual
    anthropometric tables: upper arm 2.8% of body mass with its centre at 43.6% of its length,
    forearm and hand 2.2% at 68.2% of the elbow-wrist length).

    Parameters
    ----------
    upper_length, forearm_length : float
        m (shoulder-elbow 0.30, elbow-hand 0.40).
    upper_mass, forearm_mass : float
        kg (1.96, 1.54).
    upper_com, forearm_com : float
        Centre of mass as a fraction of the segment length from the proximal joint.
    radius : float
        Segment radius for the inertia, m.
    damping : float or (3,)
        Joint damping, N m s/rad.
    g : float
        Gravity, m/s^2.
    """

    joint_names = ("SFE", "SAA", "EB")

    def __init__(self, upper_length=0.30, forearm_length=0.40, upper_mass=1.96, forearm_mass=1.54,
                 upper_com=0.436, forearm_com=0.50, radius=0.04, damping=(0.3, 0.3, 0.2), g=9.81):
        h = np.pi / 2
        dh = [(0.0, 0.0, -h, 0.0), (0.0, upper_length, h, 0.0), (0.0, forearm_length, 0.0, 0.0)]
        m_virtual = 0.01
        mass = [m_virtual, upper_mass, forearm_mass]
        com = [(0.0, 0.0, 0.0), (-(1 - upper_com) * upper_length, 0.0, 0.0),
               (-(1 - forearm_com) * forearm_length, 0.0, 0.0)]
        inertia = [np.eye(3) * 1e-5, _rod_inertia(upper_mass, upper_length, radius),
                   _rod_inertia(forearm_mass, forearm_length, radius)]
        base = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
        super().__init__(dh, mass, com, inertia, gravity=(g, 0.0, 0.0), damping=damping, base_rotation=base,
                         names=self.joint_names)
        self.params = dict(upper_length=upper_length, forearm_length=forearm_length, upper_mass=upper_mass,
                           forearm_mass=forearm_mass, upper_com=upper_com, forearm_com=forearm_com, radius=radius,
                           damping=damping, g=g)

    @property
    def arm_mass(self) -> float:
        """Mass of the real segments (upper arm plus forearm and hand), kg."""
        return float(self.mass[1:].sum())


# ------------------------------------------------------------------------------------------ numpy twins
def frames_np(dh, q):
    """Plain-numpy twin of :func:`frames` (products of 4x4 DH transforms).

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    q : ndarray of shape (n,)
        Joint angles (rad).

    Returns
    -------
    R : ndarray of shape (n + 1, 3, 3)
        Rotations of frames 0..n.
    o : ndarray of shape (n + 1, 3)
        Their origins (m).
    """
    T = np.eye(4)
    Rs, os_ = [T[:3, :3].copy()], [T[:3, 3].copy()]
    for (d, a, al, off), qi in zip(dh, q):
        th = qi + off
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        A = np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])
        T = T @ A
        Rs.append(T[:3, :3].copy())
        os_.append(T[:3, 3].copy())
    return np.array(Rs), np.array(os_)


def jacobians_np(dh, com, q):
    """Centre-of-mass linear and angular Jacobians of every link (numpy, geometric).

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows.
    com : ndarray of shape (n, 3)
        Centres of mass in the link frames (m).
    q : ndarray of shape (n,)
        Joint angles (rad).

    Returns
    -------
    Jv : ndarray of shape (n, 3, n)
        Linear Jacobians (m / rad).
    Jw : ndarray of shape (n, 3, n)
        Angular Jacobians (1 / 1).
    R : ndarray of shape (n + 1, 3, 3)
        The frames' rotations.
    """
    R, o = frames_np(dh, q)
    n = len(dh)
    Jv = np.zeros((n, 3, n))
    Jw = np.zeros((n, 3, n))
    for i in range(n):
        c = o[i + 1] + R[i + 1] @ com[i]
        for k in range(i + 1):
            z = R[k][:, 2]
            Jv[i, :, k] = np.cross(z, c - o[k])
            Jw[i, :, k] = z
    return Jv, Jw, R


def mass_matrix_np(dh, mass, com, inertia, q):
    """Twin of :func:`mass_matrix` from the Jacobians: ``sum m Jv^T Jv + Jw^T R I R^T Jw``.

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    mass : ndarray of shape (n,)
        Link masses (kg).
    com : ndarray of shape (n, 3)
        Centres of mass in the link frames (m).
    inertia : ndarray of shape (n, 3, 3)
        Inertia tensors about the centres of mass, in the link frames (kg m^2).
    q : ndarray of shape (n,)
        Joint angles (rad).

    Returns
    -------
    ndarray of shape (n, n)
        The joint-space inertia matrix (kg m^2).
    """
    Jv, Jw, R = jacobians_np(dh, com, q)
    M = np.zeros((len(dh), len(dh)))
    for i in range(len(dh)):
        Iw = R[i + 1] @ inertia[i] @ R[i + 1].T
        M += mass[i] * Jv[i].T @ Jv[i] + Jw[i].T @ Iw @ Jw[i]
    return M


def rnea_np(dh, mass, com, inertia, gravity, q, qd, qdd, eps=1e-6):
    """Twin of :func:`rnea` by the Lagrangian: ``M qdd + (dM/dt) qd - 1/2 d(qd^T M qd)/dq + g(q)``,
    the derivatives of M by central differences (accurate to about ``eps^2``).

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    mass : ndarray of shape (n,)
        Link masses (kg).
    com : ndarray of shape (n, 3)
        Centres of mass in the link frames (m).
    inertia : ndarray of shape (n, 3, 3)
        Inertia tensors about the centres of mass, in the link frames (kg m^2).
    gravity : ndarray of shape (3,)
        Gravity in the base frame (m/s^2).
    q : ndarray of shape (n,)
        Joint angles (rad).
    qd : ndarray of shape (n,)
        Joint velocities (rad/s).
    qdd : ndarray of shape (n,)
        Joint accelerations (rad/s^2).
    eps : float
        Step of the central differences (rad).

    Returns
    -------
    ndarray of shape (n,)
        Joint torques (N m), without damping.
    """
    q, qd, qdd = (np.asarray(v, dtype=float) for v in (q, qd, qdd))
    n = len(q)
    M = mass_matrix_np(dh, mass, com, inertia, q)
    dM = np.zeros((n, n, n))  # dM[k] = dM/dq_k
    for k in range(n):
        e = np.zeros(n)
        e[k] = eps
        dM[k] = (mass_matrix_np(dh, mass, com, inertia, q + e)
                 - mass_matrix_np(dh, mass, com, inertia, q - e)) / (2 * eps)
    Mdot = np.tensordot(qd, dM, axes=1)
    dKE = np.array([0.5 * qd @ dM[k] @ qd for k in range(n)])
    Jv, _, _ = jacobians_np(dh, com, q)
    grav = -sum(mass[i] * Jv[i].T @ np.asarray(gravity) for i in range(n))
    return M @ qdd + Mdot @ qd - dKE + grav


def energy_np(dh, mass, com, inertia, gravity, q, qd):
    """Twin of :func:`energy` from the link velocities: ``sum 1/2 m |v_c|^2 + 1/2 w^T R I R^T w`` and
    ``-sum m g^T c``.

    Parameters
    ----------
    dh : ndarray of shape (n, 4)
        DH rows (m, m, rad, rad).
    mass : ndarray of shape (n,)
        Link masses (kg).
    com : ndarray of shape (n, 3)
        Centres of mass in the link frames (m).
    inertia : ndarray of shape (n, 3, 3)
        Inertia tensors about the centres of mass, in the link frames (kg m^2).
    gravity : ndarray of shape (3,)
        Gravity in the base frame (m/s^2).
    q : ndarray of shape (n,)
        Joint angles (rad).
    qd : ndarray of shape (n,)
        Joint velocities (rad/s).

    Returns
    -------
    kinetic : float
        J.
    potential : float
        J.
    """
    Jv, Jw, R = jacobians_np(dh, com, q)
    _, o = frames_np(dh, q)
    qd = np.asarray(qd, float)
    ke = pe = 0.0
    for i in range(len(dh)):
        v, w = Jv[i] @ qd, Jw[i] @ qd
        ke += 0.5 * mass[i] * v @ v + 0.5 * w @ (R[i + 1] @ inertia[i] @ R[i + 1].T) @ w
        pe -= mass[i] * np.asarray(gravity) @ (o[i + 1] + R[i + 1] @ com[i])
    return ke, pe


def forward_dynamics_np(arm: SerialChainDynamics, q, qd, tau, fext=(0.0, 0.0, 0.0)):
    """Twin of :func:`forward_dynamics` with ``numpy.linalg.solve`` on the Lagrangian terms.

    Parameters
    ----------
    arm : SerialChainDynamics
        The chain.
    q : ndarray of shape (n,)
        Joint angles (rad).
    qd : ndarray of shape (n,)
        Joint velocities (rad/s).
    tau : array_like of shape (n,)
        Joint torques (N m).
    fext : array_like of shape (3,)
        Force on the hand point (N, base frame).

    Returns
    -------
    ndarray of shape (n,)
        Joint accelerations (rad/s^2).
    """
    n = arm.n
    h = rnea_np(arm.dh, arm.mass, arm.com, arm.inertia, arm.gravity, q, qd, np.zeros(n))
    M = mass_matrix_np(arm.dh, arm.mass, arm.com, arm.inertia, q)
    R, o = frames_np(arm.dh, q)
    p = o[-1] + R[-1] @ arm.tool
    J = np.column_stack([np.cross(R[k][:, 2], p - o[k]) for k in range(n)])
    return np.linalg.solve(M, np.asarray(tau) - h - arm.damping * np.asarray(qd) + J.T @ np.asarray(fext))


def simulate_np(arm: SerialChainDynamics, q0, qd0, tau, dt, fext=None):
    """Twin of :func:`simulate`: the same RK4 scheme on :func:`forward_dynamics_np`.

    Parameters
    ----------
    arm : SerialChainDynamics
        The chain.
    q0, qd0 : array_like of shape (n,)
        Initial joint angles (rad) and velocities (rad/s).
    tau : array_like of shape (T, n)
        Joint torques (N m) per step.
    dt : float
        Step (s).
    fext : array_like of shape (T, 3), optional
        Hand force (N, base frame) per step.

    Returns
    -------
    q, qd : ndarray of shape (T + 1, n)
        Joint angles and velocities at every step, the start included.
    """
    q, v = np.array(q0, float), np.array(qd0, float)
    tau = np.asarray(tau, float)
    fext = np.zeros((len(tau), 3)) if fext is None else np.asarray(fext, float)
    qs, vs = [q.copy()], [v.copy()]
    for t in range(len(tau)):
        f = lambda qq, vv, t=t: forward_dynamics_np(arm, qq, vv, tau[t], fext[t])
        a1 = f(q, v)
        a2 = f(q + 0.5 * dt * v, v + 0.5 * dt * a1)
        v2 = v + 0.5 * dt * a1
        v3 = v + 0.5 * dt * a2
        a3 = f(q + 0.5 * dt * v2, v3)
        v4 = v + dt * a3
        a4 = f(q + dt * v3, v4)
        q = q + dt / 6 * (v + 2 * v2 + 2 * v3 + v4)
        v = v + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        qs.append(q.copy())
        vs.append(v.copy())
    return np.array(qs), np.array(vs)
