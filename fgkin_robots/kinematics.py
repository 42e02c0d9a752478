"""Analytic kinematics: the ground truth the learned models are measured against.

Angles in radians, lengths in cm, velocities in cm/s and rad/s, wheel
commands in rpm. Every method takes and returns (N, 3) arrays, or DataFrames
with the documented column names.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from fgkin._typing import ArrayLike
from fgkin.errors import DataError

from ._data import as_array as _as_array
from ._data import to_output as _out

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Omnibot", "PlanarArm", "DHChain", "dimitri_right_arm", "UnreachableError"]


class UnreachableError(DataError):
    """A pose the arm cannot reach (with its elbow-down branch and joint limits).

    Examples
    --------
    >>> from fgkin_robots import PlanarArm
    >>> PlanarArm().inverse([[100.0, 0.0, 0.0]])               # the arm is 50 cm long
    Traceback (most recent call last):
    ...
    fgkin_robots.kinematics.UnreachableError: pose at row 0 (...) is out of reach (wrist at distance 90.000 cm)
    """


class Omnibot:
    """Three-wheel omnidirectional robot, wheels 120 degrees apart (eqs. 10-12).

    Wheel i sits at angle ``2 pi i / 3`` from the robot's x axis, at distance
    ``base_radius`` from its centre, and rolls perpendicular to that radius:
    its rim speed is ``-sin(a_i) vx + cos(a_i) vy + L w``.

    Parameters
    ----------
    wheel_radius : float
        cm (default 3.0).
    base_radius : float
        Centre-to-wheel distance L in cm (default 10.0).
    max_rpm : int
        Commands are integers in [-max_rpm, max_rpm] (default 500).

    Examples
    --------
    >>> from fgkin_robots import Omnibot
    >>> bot = Omnibot()
    >>> bot.forward([[100.0, 100.0, 100.0]]).round(3)         # all wheels alike: spin on the spot (rad/s)
    array([[ 0.   , -0.   ,  3.142]])
    >>> bot.inverse([[10.0, 0.0, 0.0]]).round(2)              # 10 cm/s along x (rpm)
    array([[  0.  , -27.57,  27.57]])
    >>> bot.babble(2, seed=0).columns.tolist()
    ['m1', 'm2', 'm3', 'vx', 'vy', 'w']
    """

    wheels = ("m1", "m2", "m3")
    body = ("vx", "vy", "w")
    world = ("vx_w", "vy_w", "w_w")

    def __init__(self, wheel_radius: float = 3.0, base_radius: float = 10.0, max_rpm: int = 500):
        self.wheel_radius = float(wheel_radius)
        self.base_radius = float(base_radius)
        self.max_rpm = int(max_rpm)
        a = 2 * np.pi * np.arange(3) / 3
        rpm_per_cms = 60.0 / (2 * np.pi * self.wheel_radius)
        # J maps body velocity (vx, vy, w) to wheel rpm; K = J^-1 maps rpm to body velocity
        self.J = rpm_per_cms * np.column_stack([-np.sin(a), np.cos(a), np.full(3, self.base_radius)])
        self.K = np.linalg.inv(self.J)

    @staticmethod
    def G(alpha: ArrayLike) -> np.ndarray:
        """Rotation from the robot frame to the world frame.

        Parameters
        ----------
        alpha : float or array_like of shape (N,)
            Heading of the robot (rad).

        Returns
        -------
        ndarray of shape (N, 3, 3)
            One rotation (about the vertical axis; w unchanged) per angle.
        """
        alpha = np.asarray(alpha, dtype=float).reshape(-1)
        c, s = np.cos(alpha), np.sin(alpha)
        G = np.zeros((alpha.size, 3, 3))
        G[:, 0, 0], G[:, 0, 1], G[:, 1, 0], G[:, 1, 1], G[:, 2, 2] = c, -s, s, c, 1.0
        return G

    def forward(self, wheels: ArrayLike | pd.DataFrame, alpha: ArrayLike | None = None) -> np.ndarray | pd.DataFrame:
        """Wheel commands to body velocity; in the world frame if ``alpha`` is given.

        Parameters
        ----------
        wheels : array_like of shape (N, 3) or DataFrame
            Commands m1, m2, m3 (rpm).
        alpha : array_like of shape (N,), optional
            Heading of the robot (rad), for world-frame velocities.

        Returns
        -------
        ndarray of shape (N, 3) or DataFrame
            (vx, vy in cm/s, w in rad/s), or (vx_w, vy_w, w_w) with
            ``alpha``; a DataFrame for a DataFrame.

        Raises
        ------
        DataError
            Not three columns (or a DataFrame without them), or non-finite values.
        """
        q, frame = _as_array(wheels, self.wheels, "Omnibot.forward")
        v = q @ self.K.T
        if alpha is not None:
            v = np.einsum("nij,nj->ni", self.G(alpha), v)
            return _out(v, self.world, frame)
        return _out(v, self.body, frame)

    def inverse(self, velocity: ArrayLike | pd.DataFrame, alpha: ArrayLike | None = None) -> np.ndarray | pd.DataFrame:
        """Body (or, with ``alpha``, world) velocity to wheel commands (not rounded).

        Parameters
        ----------
        velocity : array_like of shape (N, 3) or DataFrame
            (vx, vy in cm/s, w in rad/s), or world-frame (vx_w, vy_w, w_w)
            with ``alpha``.
        alpha : array_like of shape (N,), optional
            Heading of the robot (rad).

        Returns
        -------
        ndarray of shape (N, 3) or DataFrame
            Commands m1, m2, m3 (rpm).

        Raises
        ------
        DataError
            Not three columns (or a DataFrame without them), or non-finite values.

        Examples
        --------
        >>> import numpy as np
        >>> from fgkin_robots import Omnibot
        >>> bot = Omnibot()
        >>> v = bot.forward([[100.0, -50.0, 20.0]])
        >>> bool(np.allclose(bot.inverse(v), [[100.0, -50.0, 20.0]]))
        True
        """
        cols = self.body if alpha is None else self.world
        v, frame = _as_array(velocity, cols, "Omnibot.inverse")
        if alpha is not None:
            v = np.einsum("nji,nj->ni", self.G(alpha), v)  # G is a rotation: G^-1 = G^T
        return _out(v @ self.J.T, self.wheels, frame)

    def velocity_ranges(self) -> dict[str, tuple[float, float]]:
        """Bounding box of the body velocities reachable with commands in range.

        Returns
        -------
        dict of str to (float, float)
            Column (vx, vy, w) -> (low, high), in cm/s and rad/s.
        """
        half = np.abs(self.K).sum(axis=1) * self.max_rpm
        return {c: (-h, h) for c, h in zip(self.body, half)}

    def babble(self, n: int, *, hold: int = 1, noise: float = 0.0, seed: int = 0) -> pd.DataFrame:
        """Motor babbling: random integer commands, each held for ``hold`` samples, and the motion.

        Parameters
        ----------
        n : int
            Number of samples.
        hold : int
            Samples per command (the same command measured repeatedly).
        noise : float
            Standard deviation of additive Gaussian noise on the measured
            velocities, as a fraction of each velocity's range (0 to 0.2).
        seed : int

        Returns
        -------
        DataFrame with columns ``m1, m2, m3`` (rpm, exact) and ``vx, vy, w`` (measured).
        """
        import pandas as pd

        rng = np.random.default_rng(seed)
        n_cmd = -(-n // hold)
        q = rng.integers(-self.max_rpm, self.max_rpm + 1, (n_cmd, 3)).repeat(hold, axis=0)[:n].astype(float)
        v = q @ self.K.T
        if noise:
            span = np.array([hi - lo for lo, hi in self.velocity_ranges().values()])
            v = v + rng.normal(0, 1, v.shape) * noise * span
        df = pd.DataFrame(np.hstack([q, v]), columns=list(self.wheels + self.body))
        return df


class PlanarArm:
    """Planar arm with three revolute joints (the paper's arm, sections 3.3 and 4.2).

    Forward kinematics: ``x = l1 c1 + l2 c12 + l3 c123``,
    ``y = l1 s1 + l2 s12 + l3 s123``, ``alpha = theta1 + theta2 + theta3``.
    The inverse is the closed-form elbow-down branch (``theta2 >= 0``: the
    elbow bends towards negative y of the shoulder-wrist line for a forward
    reach).

    Parameters
    ----------
    link_lengths : (l1, l2, l3)
        cm, default (20, 20, 10), which makes the rectangle [10, 30] x [10, 30]
        with alpha = 0 reachable elbow-down.
    joint_limits : sequence of 3 (low, high) pairs, radians
        Default theta1 in [-pi/2, pi/2], theta2 in [0, 0.9 pi], theta3 in [-pi, pi/2].

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots import PlanarArm
    >>> arm = PlanarArm()
    >>> arm.forward([[0.0, np.pi / 2, 0.0]]).round(3)        # x, y (cm), alpha (rad)
    array([[20.   , 30.   ,  1.571]])
    >>> q = arm.inverse([[20.0, 20.0, 0.0]])
    >>> q.round(3), arm.forward(q).round(3)
    (array([[ 0.13 ,  1.955, -2.085]]), array([[20., 20.,  0.]]))
    """

    joints = ("theta1", "theta2", "theta3")
    pose = ("x", "y", "alpha")

    def __init__(self, link_lengths: Sequence[float] = (20.0, 20.0, 10.0),
                 joint_limits: Sequence[tuple[float, float]] | None = None):
        self.link_lengths = tuple(float(v) for v in link_lengths)
        if len(self.link_lengths) != 3 or min(self.link_lengths) <= 0:
            raise DataError(f"link_lengths must be three positive lengths, got {link_lengths}")
        if joint_limits is None:
            joint_limits = ((-np.pi / 2, np.pi / 2), (0.0, 0.9 * np.pi), (-np.pi, np.pi / 2))
        self.joint_limits = tuple((float(a), float(b)) for a, b in joint_limits)

    def forward(self, joints: ArrayLike | pd.DataFrame) -> np.ndarray | pd.DataFrame:
        """Joint angles to gripper poses.

        Parameters
        ----------
        joints : array_like of shape (N, 3) or DataFrame
            theta1, theta2, theta3 (rad).

        Returns
        -------
        ndarray of shape (N, 3) or DataFrame
            (x, y in cm, alpha in rad); a DataFrame for a DataFrame.

        Raises
        ------
        DataError
            Not three columns (or a DataFrame without them), or non-finite values.
        """
        t, frame = _as_array(joints, self.joints, "PlanarArm.forward")
        l1, l2, l3 = self.link_lengths
        a1, a12, a123 = t[:, 0], t[:, 0] + t[:, 1], t.sum(axis=1)
        x = l1 * np.cos(a1) + l2 * np.cos(a12) + l3 * np.cos(a123)
        y = l1 * np.sin(a1) + l2 * np.sin(a12) + l3 * np.sin(a123)
        return _out(np.column_stack([x, y, a123]), self.pose, frame)

    def inverse(self, poses: ArrayLike | pd.DataFrame, *, check_limits: bool = True) -> np.ndarray | pd.DataFrame:
        """Gripper poses to the elbow-down joint angles (closed form).

        Parameters
        ----------
        poses : array_like of shape (N, 3) or DataFrame
            (x, y in cm, alpha in rad).
        check_limits : bool
            Refuse answers outside the joint limits.

        Returns
        -------
        ndarray of shape (N, 3) or DataFrame
            theta1, theta2 (>= 0), theta3 (rad).

        Raises
        ------
        UnreachableError
            Naming the first unreachable row (out of reach, or outside the
            joint limits when ``check_limits``).
        DataError
            Not three columns, or non-finite values.

        Examples
        --------
        >>> import numpy as np
        >>> from fgkin_robots import PlanarArm
        >>> arm = PlanarArm()
        >>> q = np.array([[0.3, 1.0, -0.5]])
        >>> bool(np.allclose(arm.inverse(arm.forward(q)), q))
        True
        """
        p, frame = _as_array(poses, self.pose, "PlanarArm.inverse")
        wrist, c2, (t1, t2, t3) = self._elbow_down(p)
        bad = (c2 > 1 + 1e-12) | (c2 < -1 - 1e-12)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise UnreachableError(f"pose at row {i} {tuple(np.round(p[i], 4))} is out of reach "
                                   f"(wrist at distance {wrist[i]:.3f} cm)")
        t3 = (t3 + np.pi) % (2 * np.pi) - np.pi
        t = np.column_stack([t1, t2, t3])
        if check_limits:
            for j, (lo, hi) in enumerate(self.joint_limits):
                out = (t[:, j] < lo - 1e-9) | (t[:, j] > hi + 1e-9)
                if out.any():
                    i = int(np.flatnonzero(out)[0])
                    raise UnreachableError(f"pose at row {i} needs {self.joints[j]} = {t[i, j]:.4f} rad, "
                                           f"outside its limits [{lo:.4f}, {hi:.4f}]")
        return _out(t, self.joints, frame)

    def _elbow_down(self, p):
        """The closed-form elbow-down solution of poses ``p`` (N, 3) (the cosine of theta2 clipped into [-1, 1]):
        (wrist distance (N,) in cm, cos(theta2) before clipping (N,), (theta1 wrapped into [-pi, pi), theta2 >= 0,
        theta3 = alpha - theta1 - theta2 not wrapped))."""
        l1, l2, l3 = self.link_lengths
        xw = p[:, 0] - l3 * np.cos(p[:, 2])
        yw = p[:, 1] - l3 * np.sin(p[:, 2])
        c2 = (xw**2 + yw**2 - l1**2 - l2**2) / (2 * l1 * l2)
        t2 = np.arccos(np.clip(c2, -1, 1))  # elbow-down: theta2 >= 0
        t1 = np.arctan2(yw, xw) - np.arctan2(l2 * np.sin(t2), l1 + l2 * np.cos(t2))
        t1 = (t1 + np.pi) % (2 * np.pi) - np.pi
        return np.hypot(xw, yw), c2, (t1, t2, p[:, 2] - t1 - t2)

    def babble(self, n: int, *, noise: float = 0.0, seed: int = 0, hold: int = 1) -> pd.DataFrame:
        """Motor babbling: random joint angles within the limits and the gripper poses reached.

        Parameters
        ----------
        n : int
            Number of samples.
        noise : float
            Standard deviation of Gaussian noise added to the measured poses,
            as a fraction of each pose variable's range.
        seed : int
            Seed of the random joint angles and noise.
        hold : int
            Samples per joint configuration.

        Returns
        -------
        pandas.DataFrame
            Columns ``theta1, theta2, theta3`` (rad, exact) and ``x, y``
            (cm), ``alpha`` (rad), measured.
        """
        import pandas as pd

        rng = np.random.default_rng(seed)
        n_cmd = -(-n // hold)
        lo = np.array([a for a, _ in self.joint_limits])
        hi = np.array([b for _, b in self.joint_limits])
        t = (lo + (hi - lo) * rng.random((n_cmd, 3))).repeat(hold, axis=0)[:n]
        p = self.forward(t)
        if noise:
            span = p.max(axis=0) - p.min(axis=0)
            p = p + rng.normal(0, 1, p.shape) * noise * span
        return pd.DataFrame(np.hstack([t, p]), columns=list(self.joints + self.pose))


class DHChain:
    """Serial chain from Denavit-Hartenberg parameters (forward kinematics).

    Parameters
    ----------
    dh : array_like of shape (n, 4)
        Rows ``(d, a, alpha, theta_offset)`` per link: offset along z (cm),
        length along x (cm), twist (rad) and joint-angle offset (rad), in the
        classic convention T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha).
    fixed : sequence of bool, optional
        Links whose angle is fixed at its offset (not a joint).
    names : sequence of str, optional
        Names of the joints.

    Raises
    ------
    DataError
        A table that is not of shape (n, 4).

    Examples
    --------
    Two links of 10 and 5 cm in a plane, the second joint at 90 degrees:

    >>> import numpy as np
    >>> from fgkin_robots import DHChain
    >>> chain = DHChain([[0.0, 10.0, 0.0, 0.0], [0.0, 5.0, 0.0, 0.0]])
    >>> chain.n_joints, chain.forward([[0.0, np.pi / 2]]).round(3)
    (2, array([[10.,  5.,  0.]]))
    """

    def __init__(self, dh: ArrayLike, fixed: Sequence[bool] | None = None, names: Sequence[str] | None = None):
        self.dh = np.asarray(dh, dtype=float)
        if self.dh.ndim != 2 or self.dh.shape[1] != 4:
            raise DataError(f"DH table must have shape (n, 4), got {self.dh.shape}")
        self.fixed = np.zeros(len(self.dh), bool) if fixed is None else np.asarray(fixed, bool)
        self.n_joints = int((~self.fixed).sum())
        self.names = names

    def transforms(self, q: ArrayLike) -> np.ndarray:
        """Homogeneous transforms base -> end effector.

        Parameters
        ----------
        q : array_like of shape (N, n_joints)
            Joint angles (rad).

        Returns
        -------
        ndarray of shape (N, 4, 4)
            One transform per row (translations in cm).

        Raises
        ------
        DataError
            Rows with another number of joint angles.
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if q.shape[1] != self.n_joints:
            raise DataError(f"expected {self.n_joints} joint angles per row, got {q.shape[1]}")
        T = np.tile(np.eye(4), (q.shape[0], 1, 1))
        j = 0
        for (d, a, al, off), fx in zip(self.dh, self.fixed):
            th = np.full(q.shape[0], off) if fx else q[:, j] + off
            j += 0 if fx else 1
            ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
            A = np.zeros((q.shape[0], 4, 4))
            A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 0, 3] = ct, -st * ca, st * sa, a * ct
            A[:, 1, 0], A[:, 1, 1], A[:, 1, 2], A[:, 1, 3] = st, ct * ca, -ct * sa, a * st
            A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = sa, ca, d
            A[:, 3, 3] = 1.0
            T = T @ A
        return T

    def forward(self, q: ArrayLike) -> np.ndarray:
        """End-effector positions.

        Parameters
        ----------
        q : array_like of shape (N, n_joints)
            Joint angles (rad).

        Returns
        -------
        ndarray of shape (N, 3)
            Positions in cm, in the base frame.

        Raises
        ------
        DataError
            Rows with another number of joint angles.
        """
        return self.transforms(q)[:, :3, 3]


def dimitri_right_arm() -> DHChain:
    """Dimitri's right arm: rows 09-17 of Table 2 of Tatsch et al.

    Returns
    -------
    DHChain
        Eight revolute joints (d, a, alpha from the table; row 17 is a fixed
        9.4 cm tool link).

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots import dimitri_right_arm
    >>> arm = dimitri_right_arm()
    >>> arm.n_joints, arm.forward(np.zeros((1, 8))).round(2)  # gripper position (cm) at the zero posture
    (8, array([[48.5, 14. ,  1.6]]))
    """
    h = np.pi / 2
    dh = [(9.6, 9.4, h, 0), (6.0, 0, h, 0), (0, 0, h, 0), (0, 11.5, -h, 0), (8.0, 0, h, 0),
          (14.5, 0, h, 0), (0, 18.2, -h, 0), (5.5, 0, h, 0), (0, 9.4, 0, 0)]
    return DHChain(dh, fixed=[False] * 8 + [True], names=[f"joint{i}" for i in range(9, 17)])
