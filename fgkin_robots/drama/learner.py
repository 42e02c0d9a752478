"""The ``DRAMA`` sequence learner: segmentation -> TC -> PM -> cerebellum (learning), and rehearsal -> M1 ->
spinal cord -> muscles -> simulated arm (reproduction)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from fgkin import DataError

from ..dynamics import HumanArm
from ..sequences.base import Generated, SequenceLearner, UnsupportedConditioningError
from ..sequences.demos import Demonstrations
from .motor import MotorParams, m1_commands, reference, run_motor
from .network import Cerebellum, DecisionModule
from .segmentation import segment

__all__ = ["DRAMA", "Perturbation", "paper_perturbations"]

ARM_DOFS = HumanArm.joint_names


class Perturbation:
    """A force at the hand during rehearsal.

    Parameters
    ----------
    force : float
        Vertical force in N (positive up, negative down, world frame), or for the unit plant a torque
        added to every active DOF (units of the data per s^2).
    onset : float
        Start, s from the beginning of the rehearsal.
    duration : float
        s.
    """

    def __init__(self, force: float, onset: float, duration: float):
        self.force, self.onset, self.duration = float(force), float(onset), float(duration)
        if not (np.isfinite(self.force) and self.onset >= 0 and self.duration > 0):
            raise DataError(f"perturbation: need a finite force, onset >= 0 and duration > 0, got "
                            f"{force!r}, {onset!r}, {duration!r}")

    def __repr__(self):
        return f"Perturbation(force={self.force:.4g} N, onset={self.onset:.3g} s, duration={self.duration:.3g} s)"


def paper_perturbations(arm: HumanArm, onset: float = 1.0):
    """The paper's two perturbations (200 N for 0.2 s, 1200 N for 0.7 s, vertical) scaled to ``arm``.

    The paper does not give the avatar's masses, and 200 N would be about six times the weight of a
    real 3.5 kg arm. We keep the paper's durations and the 1:6 ratio of the forces, and scale them so that
    the smaller one equals the simulated arm's own weight: ``F = F_paper * m_arm g / 200 N`` (for the
    default arm 34 N and 207 N), pushing down like the weights ("20 kg", "120 kgf") of the captions.

    Parameters
    ----------
    arm : HumanArm
        The simulated arm (its mass sets the scale).
    onset : float
        Start of each perturbation (s after the reproduction starts).

    Returns
    -------
    small, large : Perturbation
        The 0.2 s and the 0.7 s push.
    """
    w = arm.arm_mass * float(arm.params["g"])
    s = w / 200.0
    return Perturbation(-200.0 * s, onset, 0.2), Perturbation(-1200.0 * s, onset, 0.7)


def _unit_plant(n, damping):
    return SimpleNamespace(dh=np.zeros((n, 4)), mass=np.ones(n), com=np.zeros((n, 3)),
                           inertia=np.ascontiguousarray(np.tile(np.eye(3), (n, 1, 1))), gravity=np.zeros(3),
                           damping=np.full(n, float(damping)), tool=np.zeros(3), n=n)


class DRAMA(SequenceLearner):
    """DRAMA (Billard & Schaal 2001): one on-line pass over the demonstrations, reproduction on a simulated arm.

    ``fit`` presents the demonstrations one after the other, once (the decision module observing):
    each is segmented (Eqs. 1-4), the TC neurons code the displacement of every segment (Eq. 5), PM
    relays it, and the cerebellum recognises or recruits a feature node and learns the weights and
    delays between nodes (Eqs. 13-14). ``generate`` switches the decision module to reproducing: the
    cerebellum rehearses the learned sequence, M1 turns it into amplitude and frequency commands per
    DOF, the spinal cord and the muscles (Eqs. 6-7) produce torques, and the simulated arm moves; the
    returned trajectory is the arm's.

    Parameters
    ----------
    plant : {"auto", "arm", "unit"}
        "arm": the 3-DOF :class:`~fgkin_robots.dynamics.HumanArm` (dims named ``SFE, SAA, EB`` are its
        joints, in rad; others are held still); "unit": one decoupled unit inertia per DOF, in the
        data's units; "auto": "arm" when the dims include ``SFE, SAA, EB`` and every moving dim is one of them.
    a : float
        Hebbian increment (Eqs. 13-14).
    vigilance : float
        Cosine a PM pattern needs to be recognised by an existing node.
    tolerance : float
        Relative width of the delay tuning in rehearsal.
    ratio, theta_frac, p_frac, smooth, merge : float
        Segmentation parameters (see :func:`~fgkin_robots.drama.segmentation.segment`).
    dt : float
        Simulation step, s.
    bandwidth : float
        Natural frequency of the PM feedback loop, Hz (gains ``kp = I w^2``, ``kd = 2 I w``, ``ki = kp w / 4``).
    arm : HumanArm, optional
        The simulated arm (default ``HumanArm()``).

    Attributes
    ----------
    segments_ : list of Segmentation
        One per demonstration.
    firing_ : list of list of int
        Per demonstration, the cerebellum nodes that fired (recognised, not recruited), in order.
    recognised_ : list of list of int
        Per demonstration, the node that took each segmentation point (recruited or recognised).
    activity_ : list of list of float
        Per demonstration, the activation ``w . x`` of that node when it took the point (0 when recruited).
    firing_rates_ : pandas.DataFrame
        Columns ``t`` (s, over the concatenated presentations) and ``node1 ... nodeK``: each node's
        firing rate (its activation ``w . x`` at its firing, leaky-integrated with a 0.1 s time constant).
    cerebellum_ : Cerebellum
    active_ : ndarray of bool, shape (D,)
        DOFs kept by Eq. 1 in most demonstrations.
    plant_ : str
    events_ : list of (node, time)
        The rehearsed sequence (time from the movement's onset, s).
    """

    supports = frozenset({"context"})
    has_std = False

    def __init__(self, plant: str = "auto", a: float = 0.1, vigilance: float = 0.9, tolerance: float = 0.2,
                 ratio: float = 1.0 / 16.0, theta_frac: float = 1.0 / 16.0, p_frac: float = 1.0 / 8.0,
                 smooth: float | None = None, merge: float | None = None, dt: float = 1e-3, bandwidth: float = 4.0,
                 arm=None):
        self.plant = plant
        self.a = a
        self.vigilance = vigilance
        self.tolerance = tolerance
        self.ratio = ratio
        self.theta_frac = theta_frac
        self.p_frac = p_frac
        self.smooth = smooth
        self.merge = merge
        self.dt = dt
        self.bandwidth = bandwidth
        self.arm = arm

    # ------------------------------------------------------------------ learning
    def _fit(self, demos: Demonstrations) -> None:
        import pandas as pd

        if self.plant not in ("auto", "arm", "unit"):
            raise DataError(f"plant must be 'auto', 'arm' or 'unit', got {self.plant!r}")
        allx = np.vstack(demos.trajectories)
        span = np.ptp(allx, axis=0)
        flat = span == 0
        if flat.any():
            raise DataError(f"dimension {demos.dims[int(np.flatnonzero(flat)[0])]!r} never moves in any demonstration "
                            "(constant); DRAMA segments moving DOFs only: drop it")
        D = demos.n_dims
        segs, actives = [], []
        for i, (x, t) in enumerate(zip(demos.trajectories, demos.times)):
            if len(x) < 3:
                raise DataError(f"demo {i}: {len(x)} samples; segmentation needs at least 3")
            rate = (len(t) - 1) / (t[-1] - t[0])
            try:
                s = segment(x, rate, ratio=self.ratio, theta_frac=self.theta_frac, p_frac=self.p_frac,
                            smooth=self.smooth, merge=self.merge)
            except DataError as e:
                raise DataError(f"demo {i}: {e}") from None
            s.times = s.times + t[0]
            if len(s.points) < 2:
                raise DataError(f"demo {i}: no movement segment found (fewer than two segmentation points)")
            segs.append(s)
            actives.append(s.active)
        self.active_ = np.mean(actives, axis=0) > 0.5
        dims = list(demos.dims)
        if self.plant == "auto":
            moving = {dims[j] for j in range(D) if self.active_[j]}
            arm_ok = set(ARM_DOFS) <= set(dims) and moving <= set(ARM_DOFS)
            self.plant_ = "arm" if arm_ok else "unit"
        else:
            self.plant_ = self.plant
        if self.plant_ == "arm" and not set(ARM_DOFS) <= set(dims):
            raise DataError(f"plant='arm' needs dims {list(ARM_DOFS)}, got {dims}")
        # observe: TC -> PM -> cerebellum; the decision module blocks M1
        decision = DecisionModule("observe")
        cb = Cerebellum(2 * D, a=self.a, vigilance=self.vigilance, tolerance=self.tolerance)
        firing, recognised, spikes, activity = [], [], [], []
        offset = 0.0
        mask2 = np.repeat(self.active_, 2).astype(float)
        for s in segs:
            seg_span = np.ptp(s.smoothed, axis=0)
            scale = np.repeat(np.where(seg_span > 0, seg_span, 1.0), 2)
            cb.start(s.times[0])
            fired, took, acts = [], [], []
            for k in range(1, len(s.points)):
                pm, _ = decision.route(s.tc[k] * mask2, np.zeros(2 * D))  # observing: nothing reaches M1
                j, act = cb.present(pm / scale, pm, s.times[k])
                took.append(j)
                acts.append(act)
                if act > 0:
                    fired.append(j)
                spikes.append((offset + s.times[k] - s.times[0], j, act))
            firing.append(fired)
            recognised.append(took)
            activity.append(acts)
            offset += s.times[-1] - s.times[0] + 0.5
        self.cerebellum_ = cb
        self.segments_ = segs
        self.firing_ = firing
        self.recognised_ = recognised
        self.activity_ = activity
        # firing rates for plotting (Fig. 6): each firing as an impulse of its activation, leaky-integrated
        t = np.arange(0.0, offset, 0.01)
        rates = np.zeros((len(t), max(cb.n_nodes - 1, 0)))
        for ts, j, act in spikes:
            if j > 0:
                sel = t >= ts
                rates[sel, j - 1] += act * np.exp(-(t[sel] - ts) / 0.1)
        frame = pd.DataFrame(rates, columns=[f"node{j}" for j in range(1, cb.n_nodes)])
        frame.insert(0, "t", t)
        self.firing_rates_ = frame
        # what rehearsal needs: the start posture, the time to the onset, the typical number of firings
        # start posture: the mean over demonstrations of the quiet samples before each movement's onset
        self.start_ = np.mean([x[:s.points[0] + 1].mean(axis=0) for s, x in zip(segs, demos.trajectories)], axis=0)
        self.hold_ = np.mean(allx, axis=0)
        self.onset_ = float(np.mean([s.times[0] - t[0] for s, t in zip(segs, demos.times)]))
        self.n_events_ = int(np.median([len(r) for r in recognised]))
        self.horizon_ = float(max(np.max(np.diff(s.times)) for s in segs) * 2.0)
        self.events_ = cb.rehearse(self.n_events_, self.horizon_)
        self.scale_ = span   # every dimension moves (checked above)

    # ------------------------------------------------------------------ reproduction
    def _plant(self):
        """(plant code, dynamics object, unit inertias, indices of the data dims that are simulated joints)."""
        dims = list(self.dims_)
        if self.plant_ == "arm":
            arm = self.arm if self.arm is not None else HumanArm()
            return 0, arm, np.ones(arm.n), [dims.index(d) for d in ARM_DOFS]
        n = self.n_dims_
        return 1, _unit_plant(n, 0.0), np.ones(n), list(range(n))

    def _motor_params(self, code, plant, q_ref):
        w = 2 * np.pi * float(self.bandwidth)
        if code == 0:
            inert = np.array([np.diag(plant.mass_matrix(q)) for q in q_ref[::50]]).mean(axis=0)
            return MotorParams(kp=inert * w ** 2, ki=inert * w ** 3 / 4, kd=2 * inert * w, alpha=[80.0, 80.0, 60.0],
                               beta=1.0, gamma=1.0, delta=0.5)
        inert = np.ones(plant.n)
        return MotorParams(kp=inert * w ** 2, ki=inert * w ** 3 / 4, kd=2 * inert * w, alpha=1e3 * w ** 2 * self.scale_,
                           beta=0.0, gamma=0.0, delta=0.0)

    def rehearse(self, perturbation: Perturbation | None = None, duration: float | None = None):
        """Reproduce the learned movement on the simulated plant.

        Parameters
        ----------
        perturbation : Perturbation, optional
            A vertical force at the hand (arm plant) or a torque on every active DOF (unit plant).
        duration : float, optional
            s (default: the mean demonstration duration).

        Returns
        -------
        dict with ``t`` (T + 1,) s; ``q`` (T + 1, D) the plant's trajectory in the data's dims (dims that
        are not simulated are held at their mean); ``q_ref`` (T + 1, D) the rehearsed reference;
        ``torque``, ``M_f``, ``M_e`` (T, n_joints); ``joints`` the simulated dims; ``events`` the
        rehearsed (node, time) sequence; ``m1`` (K - 1, D, 3) the M1 commands.
        """
        self._check_fitted()
        duration = self.duration_ if duration is None else float(duration)
        cb = self.cerebellum_
        times = [self.onset_ + t for _, t in self.events_]
        pos = [self.start_.copy()]
        for j, _ in self.events_[1:]:
            disp = cb.prototype_displacement(j)
            pos.append(pos[-1] + (disp[0::2] - disp[1::2]))
        pos = np.array(pos)
        pos[:, ~self.active_] = self.hold_[~self.active_]
        dt = float(self.dt)
        T = int(np.ceil(duration / dt))
        tg = np.arange(T + 1) * dt
        qr, vr, ar = reference(tg, np.array(times), pos)
        code, plant, unit_I, idx = self._plant()
        params = self._motor_params(code, plant, qr[:, idx])
        fext = np.zeros((T, 3))
        text = np.zeros((T, len(idx)))
        if perturbation is not None:
            on = (tg[:-1] >= perturbation.onset) & (tg[:-1] < perturbation.onset + perturbation.duration)
            if code == 0:
                fext[on] = plant.base_rotation.T @ np.array([0.0, 0.0, perturbation.force])
            else:
                text[on] = perturbation.force * self.active_[idx]
        out = run_motor(code, plant, unit_I, qr[0, idx], qr[1:, idx], vr[1:, idx], ar[1:, idx], dt, params,
                        fext, text)
        q = np.tile(self.hold_, (T + 1, 1))
        q[:, self.active_] = qr[:, self.active_]
        q[:, idx] = out["q"]
        return {"t": tg, "q": q, "q_ref": qr, "torque": out["torque"], "M_f": out["M_f"], "M_e": out["M_e"],
                "joints": [self.dims_[i] for i in idx], "events": list(self.events_),
                "m1": m1_commands(times, pos)}

    def _generate(self, phase, start, goal, via, context) -> Generated:
        pert = None
        if context is not None:
            if isinstance(context, Perturbation):
                pert = context
            elif isinstance(context, dict) and set(context) <= {"force", "onset", "duration"}:
                pert = Perturbation(**context)
            else:
                raise UnsupportedConditioningError(
                    f"DRAMA's context is a Perturbation or a dict with force, onset, duration; got {context!r}")
        r = self.rehearse(pert)
        ts = phase * self.duration_
        q = np.column_stack([np.interp(ts, r["t"], r["q"][:, j]) for j in range(self.n_dims_)])
        return Generated(q)
