"""Simulated demonstrations of Dimitri's three combined gestures (Tatsch et al., section 3.2).

The robot: both arms from the DH table (Table 2; :func:`~fgkin_robots.kinematics.dimitri_right_arm`,
the left arm its mirror image), of whose eight chain joints the four the
experiment records (Fig. 12: roll, pitch, yaw, elbow) move and the others stay
at zero, and a pan-tilt neck that tracks a 60 mm cube on the table.

Frame (the arm chain's base frame, cm): x forward, y to the right arm's side,
z up. The table top is the plane z = ``TABLE_Z``; the cube sits in front of the
robot between the hands, at y = 0 (centre), +9 cm or -9 cm.

Primitives, as task-space via-points of the hands solved by IK on the chains
(damped least squares towards the home posture, joint limits +-90 degrees) and
joined by minimum-jerk motions in joint space:

- HP: both hands at the home position;
- PUSH: the right hand goes behind the cube, pushes it 8 cm forward, lifts off;
- TOUCH: the right hand goes above the cube, touches its top, lifts off;
- HIT: the hands hit the table beside the cube in turn, right, left, right, left.

Sequences A = HP/PUSH/HP/HIT/HP, B = HP/TOUCH/HP/HIT/HP, C = HP/TOUCH/HP/PUSH/HP,
each with the cube at the three positions: 9 demonstrations. Demonstrator
variability: every segment's duration scaled by a random factor and every
via-point moved by Gaussian noise; the neck follows the cube with a first-order
lag; sensor noise on all ten angles. Everything is seeded.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from fgkin import DataError

from .kinematics import DHChain, UnreachableError, dimitri_right_arm  # noqa: F401 (UnreachableError re-exported)
from .sequences.demos import Demonstrations

__all__ = ["MirroredChain", "dimitri_left_arm", "dimitri_arms", "ARM_JOINTS", "NECK", "DIMS", "SEQUENCES",
           "CUBE_OFFSETS", "dimitri_gestures", "dimitri_gesture_labels", "dimitri_repetitions", "solve_ik", "TABLE_Z"]

#: the chain joints (0-based, of the eight in :func:`dimitri_right_arm`) that move: roll, pitch, yaw, elbow
ACTIVE = (1, 2, 3, 5)
ARM_JOINTS = ("RR", "RP", "RY", "RE", "LR", "LP", "LY", "LE")
NECK = ("pan", "tilt")
DIMS = ARM_JOINTS + NECK
SEQUENCES = {"A": ("HP", "PUSH", "HP", "HIT", "HP"), "B": ("HP", "TOUCH", "HP", "HIT", "HP"),
             "C": ("HP", "TOUCH", "HP", "PUSH", "HP")}
CUBE_OFFSETS = {"centre": 0.0, "up": 9.0, "down": -9.0}  # cm along y
TABLE_Z = -26.0  # cm
CUBE = 6.0  # cube edge, cm
CUBE_X = 30.0  # cube centre, cm forward
HEAD = np.array([0.0, 0.0, 30.0])  # neck pivot, cm
HOME = np.array([15.0, 20.0, -14.0])  # right hand home position (left: y mirrored)
LIMIT = np.pi / 2
_H = 1e-6
_PROBE = np.vstack([_H * np.eye(4), -_H * np.eye(4)])
_STARTS = np.random.default_rng(12345).uniform(-0.8 * LIMIT, 0.8 * LIMIT, (24, 4))


class MirroredChain:
    """The mirror image of a chain in the plane ``axis = 0`` of its base frame.

    A joint vector q puts the hand at ``M forward_base(q)``, M flipping that
    axis (the same angles give the mirrored posture, as for a symmetric
    humanoid).

    Parameters
    ----------
    chain : DHChain
        The chain to mirror.
    axis : int
        The base-frame axis flipped (0, 1 or 2).
    """

    def __init__(self, chain: DHChain, axis: int = 1):
        self.chain = chain
        self.axis = int(axis)
        self.n_joints = chain.n_joints

    def forward(self, q):
        """End-effector positions.

        Parameters
        ----------
        q : array_like of shape (N, n_joints)
            Joint angles (rad).

        Returns
        -------
        ndarray of shape (N, 3)
            Positions (cm), mirrored.
        """
        p = self.chain.forward(q).copy()
        p[:, self.axis] *= -1.0
        return p


def dimitri_left_arm() -> MirroredChain:
    """Dimitri's left arm: the right arm (Table 2) mirrored in the base frame's x-z plane.

    Returns
    -------
    MirroredChain
        The left arm.
    """
    return MirroredChain(dimitri_right_arm(), axis=1)


def dimitri_arms():
    """Both of Dimitri's arms.

    Returns
    -------
    right : DHChain
        :func:`~fgkin_robots.kinematics.dimitri_right_arm`.
    left : MirroredChain
        :func:`dimitri_left_arm`.
    """
    return dimitri_right_arm(), dimitri_left_arm()


def _full(q4):
    q = np.zeros((np.atleast_2d(q4).shape[0], 8))
    q[:, ACTIVE] = np.atleast_2d(q4)
    return q


def solve_ik(chain, target, q_start, q_rest=None, reg: float = 0.05, tol: float = 0.5) -> np.ndarray:
    """Joint angles of the moving joints that put the hand at a target.

    Damped least squares (scipy's trust-region reflective solver) from ``q_start``
    with a pull of weight ``reg`` (cm per rad) towards ``q_rest`` and the joints
    within +-90 degrees.

    Parameters
    ----------
    chain : DHChain or MirroredChain
        One of Dimitri's arms.
    target : array_like of shape (3,)
        Hand position (cm).
    q_start : array_like of shape (4,)
        Starting angles of the four moving joints (rad).
    q_rest : array_like of shape (4,), optional
        Rest posture the solution is pulled towards (default zeros).
    reg : float
        Weight of that pull (cm per rad).
    tol : float
        Largest accepted miss (cm).

    Returns
    -------
    ndarray of shape (4,)
        The joint angles (rad).

    Raises
    ------
    UnreachableError
        The best solution misses the target by more than ``tol`` cm.
    """
    q_rest = np.zeros(4) if q_rest is None else np.asarray(q_rest, float)
    target = np.asarray(target, float)

    def res(q):
        return np.concatenate([chain.forward(_full(q))[0] - target, reg * (q - q_rest)])

    def jac(q):  # central differences of the hand position, all 8 probes in one batched forward call
        p = chain.forward(_full(q[None] + _PROBE))
        return np.vstack([((p[:4] - p[4:]) / (2 * _H)).T, reg * np.eye(4)])

    best, miss = None, np.inf
    # from q_start first (continuity along a motion), then from fixed spread-out starts
    for q0 in np.vstack([np.asarray(q_start, float)[None], _STARTS]):
        sol = least_squares(res, np.clip(q0, -LIMIT + 1e-6, LIMIT - 1e-6), bounds=(-LIMIT, LIMIT), xtol=1e-10, jac=jac)
        m = float(np.linalg.norm(sol.fun[:3]))   # the hand's miss: residuals at sol.x, no new forward call
        if m < miss:
            best, miss = sol.x, m
        if miss <= tol:
            break
    if miss > tol:
        raise UnreachableError(f"hand target {np.round(target, 2).tolist()} cm is out of reach ({miss:.2f} cm off)")
    return best


def _mirror(p):
    return np.array([p[0], -p[1], p[2]])


def _primitive(name, cube, rng, jitter):
    """Via-points of one primitive: list of (duration s, right-hand target, left-hand target, cube after)."""
    def j(p):
        return np.asarray(p, float) + rng.normal(0, jitter, 3)

    home_r, home_l = HOME, _mirror(HOME)
    top = TABLE_Z + CUBE
    c = cube.copy()
    if name == "HP":
        return [(1.0, j(home_r), j(home_l), c)]
    if name == "PUSH":
        behind = c + np.array([-CUBE / 2 - 2.0, 0, 0])
        pushed = c + np.array([8.0, 0, 0])
        z = TABLE_Z + CUBE / 2
        return [(1.2, j([behind[0], c[1], top + 3.0]), j(home_l), c),
                (0.8, j([behind[0], c[1], z]), j(home_l), c),
                (1.2, j([pushed[0] - CUBE / 2 - 2.0, c[1], z]), j(home_l), pushed),
                (0.8, j([pushed[0] - CUBE / 2 - 2.0, c[1], top + 3.0]), j(home_l), pushed)]
    if name == "TOUCH":
        return [(1.2, j([c[0], c[1], top + 3.0]), j(home_l), c),
                (0.8, j([c[0], c[1], top + 0.5]), j(home_l), c),
                (0.5, j([c[0], c[1], top + 0.5]), j(home_l), c),
                (0.8, j([c[0], c[1], top + 3.0]), j(home_l), c)]
    if name == "HIT":
        right = np.array([24.0, 14.0, TABLE_Z + 1.0])  # fixed spots on the table
        left = _mirror(right)
        up = np.array([0, 0, 6.0])
        out = []
        for _ in range(2):
            out += [(0.7, j(right), j(left + up), c), (0.6, j(right + up), j(left + up), c),
                    (0.7, j(right + up), j(left), c), (0.6, j(right + up), j(left + up), c)]
        return out
    raise DataError(f"unknown primitive {name!r}")


def _min_jerk(q0, q1, n):
    s = np.linspace(0.0, 1.0, n + 1)[1:, None]
    return q0 + (q1 - q0) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def _neck(cube, lag_s, rate, rng, noise):
    d = cube - HEAD
    pan = np.arctan2(d[:, 1], d[:, 0])
    tilt = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1]))
    target = np.column_stack([pan, tilt])
    a = 1.0 - np.exp(-1.0 / (lag_s * rate))
    out = np.empty_like(target)
    out[0] = target[0]
    for t in range(1, len(target)):
        out[t] = out[t - 1] + a * (target[t] - out[t - 1])
    return out + rng.normal(0, noise, out.shape)


def _sequence(seq, cube_y, rng, rate, timing, jitter, joint_noise, neck_noise, arms):
    right, left = arms
    cube = np.array([CUBE_X, cube_y, TABLE_Z + CUBE / 2])
    qr = qr_home = solve_ik(right, HOME, np.zeros(4))
    ql = ql_home = solve_ik(left, _mirror(HOME), np.zeros(4))
    rows, cubes = [np.concatenate([qr, ql])], [cube.copy()]
    for prim in SEQUENCES[seq]:
        for dur, pr, pl, cube_after in _primitive(prim, cube, rng, jitter):
            n = max(2, int(round(dur * rate * rng.uniform(1 - timing, 1 + timing))))
            qr1 = solve_ik(right, pr, qr, qr_home)
            ql1 = solve_ik(left, pl, ql, ql_home)
            rows.extend(_min_jerk(np.concatenate([qr, ql]), np.concatenate([qr1, ql1]), n))
            cubes.extend(_min_jerk(cube, cube_after, n))
            qr, ql, cube = qr1, ql1, cube_after.copy()
    q = np.array(rows) + rng.normal(0, joint_noise, (len(rows), 8))
    return np.hstack([q, _neck(np.array(cubes), 0.15, rate, rng, neck_noise)])


def dimitri_gesture_labels() -> list[str]:
    """Labels of the 9 training sequences.

    Returns
    -------
    list of str
        In the order of :func:`dimitri_gestures`: ``A-centre``, ``A-up``, ...
    """
    return [f"{s}-{c}" for s in SEQUENCES for c in CUBE_OFFSETS]


def dimitri_gestures(seed: int = 0, *, rate: float = 10.0, timing: float = 0.1, jitter: float = 0.5,
                     joint_noise: float = 0.004, neck_noise: float = 0.003) -> Demonstrations:
    """The 9 training sequences of the MTRNN experiment: A, B, C x cube at centre, 9 cm up, 9 cm down.

    Parameters
    ----------
    seed : int
        Seed of the demonstrator variability and the sensor noise.
    rate : float
        Sampling rate in Hz (default 10: sequences of about 130-160 samples).
    timing : float
        Each segment's duration is scaled by U(1 - timing, 1 + timing).
    jitter : float
        Standard deviation (cm) of the Gaussian displacement of every via-point.
    joint_noise, neck_noise : float
        Standard deviation (rad) of the sensor noise on the arm joints / the neck angles.

    Returns
    -------
    Demonstrations
        9 demonstrations with dimensions ``RR, RP, RY, RE, LR, LP, LY, LE, pan, tilt``
        (rad), in the order of :func:`dimitri_gesture_labels`.
    """
    args = _check_args(rate, timing, jitter, joint_noise, neck_noise)
    return Demonstrations(list(_gestures(int(seed), *args)), dims=list(DIMS), rate=args[0])


def _check_args(rate, timing, jitter, joint_noise, neck_noise):
    if not (np.isfinite(rate) and rate > 0):
        raise DataError(f"rate must be a positive number of Hz, got {rate!r}")
    for name, v in (("timing", timing), ("jitter", jitter), ("joint_noise", joint_noise),
                    ("neck_noise", neck_noise)):
        if not (np.isfinite(v) and v >= 0) or (name == "timing" and v >= 1):
            raise DataError(f"{name} must be >= 0 (timing < 1), got {v!r}")
    return float(rate), float(timing), float(jitter), float(joint_noise), float(neck_noise)


def dimitri_repetitions(sequence: int, seeds, *, rate: float = 10.0, timing: float = 0.1, jitter: float = 0.5,
                        joint_noise: float = 0.004, neck_noise: float = 0.003) -> Demonstrations:
    """Several demonstrations of one of the 9 sequences: sequence ``sequence`` of :func:`dimitri_gestures` per seed.

    Every seed gives the same gesture (the same primitives in the same order, the cube at the same
    position) with its own demonstrator variability (segment durations, via-points) and sensor noise:
    repetitions of that sequence by the same demonstrator.

    Parameters
    ----------
    sequence : int
        Index of the sequence, in the order of :func:`dimitri_gesture_labels` (0..8).
    seeds : sequence of int
        One repetition per seed; repetition k equals ``dimitri_gestures(seeds[k])[sequence]``.
    rate, timing, jitter, joint_noise, neck_noise : float
        As for :func:`dimitri_gestures`.

    Returns
    -------
    Demonstrations
        ``len(seeds)`` demonstrations with the dimensions of :func:`dimitri_gestures` (rad).

    Raises
    ------
    DataError
        A sequence index outside 0..8, no seed, or a parameter out of range.
    """
    n = len(SEQUENCES) * len(CUBE_OFFSETS)
    if isinstance(sequence, (bool, np.bool_)) or not isinstance(sequence, (int, np.integer)) or not 0 <= sequence < n:
        raise DataError(f"sequence must be an index in 0..{n - 1}, got {sequence!r}")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise DataError("dimitri_repetitions: no seed given")
    args = _check_args(rate, timing, jitter, joint_noise, neck_noise)
    # the sequences are drawn one after the other from one generator: the first k are a prefix of the nine
    reps = [_gestures(s, *args, n_sequences=int(sequence) + 1)[int(sequence)] for s in seeds]
    return Demonstrations(reps, dims=list(DIMS), rate=args[0], min_demos=1)


_PREFIXES: dict = {}   # (seed, parameters) -> (sequences generated so far, the generator's state after them)
_MAX_CACHED = 64


def _gestures(seed, rate, timing, jitter, joint_noise, neck_noise, n_sequences=9):
    """The first ``n_sequences`` sequences of one seed, as read-only arrays.

    The sequences are drawn one after the other from one generator, so fewer sequences are a prefix of the
    nine; the prefix and the generator's state after it are cached (the IK takes about 0.1 s per sequence),
    and a longer request continues from there.
    """
    key = (seed, rate, timing, jitter, joint_noise, neck_noise)
    seqs, rng = _PREFIXES.pop(key, ([], None))
    if rng is None:
        rng = np.random.default_rng(seed)
    order = [(s, y) for s in SEQUENCES for y in CUBE_OFFSETS.values()]
    if len(seqs) < n_sequences:
        arms = dimitri_arms()
        while len(seqs) < n_sequences:
            a = _sequence(*order[len(seqs)], rng, rate, timing, jitter, joint_noise, neck_noise, arms)
            a.flags.writeable = False
            seqs.append(a)
    _PREFIXES[key] = (seqs, rng)          # most recent last
    while len(_PREFIXES) > _MAX_CACHED:
        del _PREFIXES[next(iter(_PREFIXES))]
    return tuple(seqs[:n_sequences])
