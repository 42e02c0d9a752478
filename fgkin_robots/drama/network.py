"""The DRAMA network: time-delayed associative connections, their Hebbian rules, the cerebellum and the
decision module (Billard & Schaal 2001, section 2.2; Billard & Hayes 1999 for DRAMA).

A DRAMA connection from unit i to unit j carries a weight ``w_ij`` (synaptic strength) and a delay
``tau_ij`` (the time the activity takes to propagate). Learning is Hebbian:

- Eq. 13: ``dw_ij = a y_i y_j``: the weight grows by ``a`` with every co-activation;
- Eq. 14: ``tau_ij <- (tau_ij w_ij / a + lag) / (w_ij / a + 1)`` when ``y_i y_j > 0``.

*Interpretation of Eq. 14:* the extracted equation reads ``(tau (w/a) + y_i(t)) / (w/a + 1) * y_i y_j``.
In DRAMA the trace ``y_i(t)`` of a unit that fired decays with the time since it fired, so the term
added to the numerator stands for the observed lag between i's firing and j's; the trailing product
``y_i y_j`` says that the rule only applies when both units are active (otherwise the delay is kept,
not zeroed). Since ``w / a`` counts the previous co-activations (Eq. 13 with binary activity), the rule
makes ``tau`` the running mean of the observed lags: the delay moves toward the observed lag with a
weight ``w/a`` on its past, exactly as the paper describes.

The cerebellum is a DRAMA network over "nodes" that each stand for one combined movement feature of
all DOFs (a pattern of PM activity at a segmentation point). A new PM pattern is compared with each
node's input weights (cosine of the normalised vectors); the best node fires if the match exceeds
``vigilance``, otherwise a new node is recruited. The input weights follow Eq. 13 too, so they grow
with every recognition (the increase of firing during training of the paper's Fig. 6) and their
direction is the node's prototype. Recurrent connections between nodes learn the sequence: when node
j fires, every node i that fired since j's own previous firing (and j itself, through its
self-connection) co-activates with j at the lag since i's last firing (Eqs. 13-14); a node consumes its
input when it fires, so each connection sees one lag per presentation. Rehearsal replays the sequence:
a node's activation is the sum over nodes that fired of ``w_ij`` times a tuning of the elapsed time
around ``tau_ij`` (the threshold function ``delta(tau_ij, y_i)`` of Eqs. 8-9, here a Gaussian of width
``tolerance * tau_ij`` so the time variations between demonstrations are absorbed), normalised by
the node's live afferent weight; the earliest peak that reaches ``rel_threshold`` fires.
"""

from __future__ import annotations

import numpy as np

from fgkin import DataError

__all__ = ["DramaConnections", "Cerebellum", "DecisionModule"]


class DramaConnections:
    """Weights and delays of the connections from ``n_pre`` to ``n_post`` units, with Eqs. 13-14.

    Parameters
    ----------
    n_pre, n_post : int
    a : float
        Weight increment per co-activation (Eq. 13).
    """

    def __init__(self, n_pre: int, n_post: int, a: float = 0.1):
        if not a > 0:
            raise DataError(f"the Hebbian increment a must be positive, got {a!r}")
        self.a = float(a)
        self.w = np.zeros((n_pre, n_post))
        self.tau = np.zeros((n_pre, n_post))

    def grow(self, n_pre: int, n_post: int) -> None:
        """Add units (new connections start at zero weight and delay).

        Parameters
        ----------
        n_pre : int
            New number of pre units (>= the current one).
        n_post : int
            New number of post units (>= the current one).
        """
        w = np.zeros((n_pre, n_post))
        t = np.zeros((n_pre, n_post))
        w[:self.w.shape[0], :self.w.shape[1]] = self.w
        t[:self.w.shape[0], :self.w.shape[1]] = self.tau
        self.w, self.tau = w, t

    def hebbian(self, y_pre, y_post, lag) -> None:
        """Apply Eq. 14 (delays, with the weights before this step) then Eq. 13 (weights).

        Parameters
        ----------
        y_pre : array_like of shape (n_pre,)
        y_post : array_like of shape (n_post,)
        lag : float or array_like of shape (n_pre,)
            Observed lag (s) from each pre unit's firing to now.
        """
        y_pre = np.asarray(y_pre, float)
        y_post = np.asarray(y_post, float)
        co = np.outer(y_pre, y_post)
        lag = np.broadcast_to(np.asarray(lag, float).reshape(-1, 1) if np.ndim(lag) else lag, co.shape)
        n = self.w / self.a
        on = co > 0
        self.tau = np.where(on, (self.tau * n + np.where(on, lag, 0.0)) / (n + 1.0), self.tau)
        self.w = self.w + self.a * co

    def delayed_input(self, elapsed, tolerance: float, floor: float, mask=None):
        """Input to every post unit when the pre units fired some time ago.

        ``sum_i mask_ij w_ij exp(-((elapsed_i - tau_ij) / (tolerance tau_ij + floor))^2 / 2)``.

        Parameters
        ----------
        elapsed : array_like of shape (n_pre,) or (G, n_pre)
            Time since each pre unit fired (s; inf: never).
        tolerance : float
            Width of the delay tuning, relative to the delay.
        floor : float
            Smallest width (s).
        mask : array_like of bool, shape (n_pre, n_post), optional
            The connections that are live (default all).

        Returns
        -------
        ndarray of shape (n_post,) or (G, n_post)
            The inputs.
        """
        e = np.asarray(elapsed, float)
        width = tolerance * self.tau + floor
        with np.errstate(invalid="ignore", divide="ignore"):
            z = (e[..., :, None] - self.tau) / width
        k = np.where(np.isfinite(z), np.exp(-0.5 * np.where(np.isfinite(z), z, 0.0) ** 2), 0.0)
        w = self.w if mask is None else self.w * mask
        return (w * k).sum(axis=-2)


class Cerebellum:
    """The cerebellum module: a DRAMA network of feature nodes learning the time series of PM activity.

    Node 0 is the start node: it fires at the first segmentation point of every presentation (the onset
    of the movement), so the delays from it time the first segment.

    Parameters
    ----------
    n_inputs : int
        PM units (two per DOF).
    a : float
        Hebbian increment (Eqs. 13-14).
    vigilance : float
        Smallest cosine between a PM pattern and a node's prototype for the node to recognise it.
    tolerance : float
        Relative width of the delay tuning in rehearsal.
    """

    def __init__(self, n_inputs: int, a: float = 0.1, vigilance: float = 0.9, tolerance: float = 0.2):
        self.n_inputs = int(n_inputs)
        self.a = float(a)
        self.vigilance = float(vigilance)
        self.tolerance = float(tolerance)
        self.w_in = np.zeros((1, self.n_inputs))      # PM -> node weights (Eq. 13), row 0: start node
        self.amp = np.zeros((1, self.n_inputs))       # Hebbian sum of raw PM outputs (for rehearsal)
        self.count = np.zeros(1)
        self.rec = DramaConnections(1, 1, a)          # node -> node weights and delays
        self._last = np.full(1, -np.inf)

    @property
    def n_nodes(self) -> int:
        return self.w_in.shape[0]

    def _add_node(self) -> int:
        n = self.n_nodes + 1
        self.w_in = np.vstack([self.w_in, np.zeros(self.n_inputs)])
        self.amp = np.vstack([self.amp, np.zeros(self.n_inputs)])
        self.count = np.append(self.count, 0.0)
        self.rec.grow(n, n)
        self._last = np.append(self._last, -np.inf)
        return n - 1

    def start(self, t: float) -> None:
        """A new presentation begins: traces reset, the start node fires.

        Parameters
        ----------
        t : float
            Time (s).
        """
        self._last[:] = -np.inf
        self._fire(0, t)

    @staticmethod
    def live(last):
        """Connections that carry activity.

        Parameters
        ----------
        last : ndarray of shape (n,)
            Last firing time of each node (-inf: never).

        Returns
        -------
        ndarray of bool, shape (n, n)
            True for i -> j when i fired after j last fired (j consumed its
            earlier input when it fired), and on the diagonal for the
            self-connection of a node that has fired.
        """
        fin = np.isfinite(last)
        m = fin[:, None] & (last[:, None] > last[None, :])
        m |= np.diag(fin)
        return m

    def _fire(self, j: int, t: float) -> None:
        fired = self.live(self._last)[:, j]
        if fired.any():
            post = np.zeros(self.n_nodes)
            post[j] = 1.0
            self.rec.hebbian(fired.astype(float), post, np.where(fired, t - self._last, 0.0))
        self._last[j] = t

    def match(self, x):
        """Cosine of a PM pattern with each feature node's prototype.

        Parameters
        ----------
        x : array_like of shape (n_pm,)
            The PM pattern.

        Returns
        -------
        ndarray of shape (n_nodes - 1,)
            Cosines (node 0, the start node, excluded); -1 where undefined.
        """
        x = np.asarray(x, float)
        nx = np.linalg.norm(x)
        nw = np.linalg.norm(self.w_in[1:], axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            c = self.w_in[1:] @ x / (nw * nx)
        return np.nan_to_num(c, nan=-1.0)

    def present(self, x, raw, t: float, learn: bool = True) -> tuple[int, float]:
        """Present one PM pattern at a segmentation point.

        Parameters
        ----------
        x : array_like of shape (n_inputs,)
            PM activity normalised per DOF (used for recognition).
        raw : array_like of shape (n_inputs,)
            PM activity in joint units (rad), stored for rehearsal.
        t : float
            Time, s.
        learn : bool
            Update weights and delays (False: only recognise).

        Returns
        -------
        node, activity : the node that fired and its activation ``w_in . x`` (before this update).
        """
        x = np.asarray(x, float)
        c = self.match(x)
        if len(c) and c.max() >= self.vigilance:
            j = int(np.argmax(c)) + 1
        elif learn:
            j = self._add_node()
        else:
            return -1, 0.0
        activity = float(self.w_in[j] @ x)
        if learn:
            self.w_in[j] += self.a * x                # Eq. 13 with y_j = 1 (the winner)
            self.amp[j] += self.a * np.asarray(raw, float)
            self.count[j] += 1
            self._fire(j, t)
        else:
            self._last[j] = t
        return j, activity

    def prototype_displacement(self, j: int) -> np.ndarray:
        """Mean raw PM pattern of a node over its recognitions (``amp / (a count)``).

        Parameters
        ----------
        j : int
            The feature node.

        Returns
        -------
        ndarray of shape (n_pm,)
            The mean displacement pattern (rad).
        """
        return self.amp[j] / (self.a * max(self.count[j], 1.0))

    def rehearse(self, max_events: int, horizon: float, dt: float = 0.005, rel_threshold: float = 0.8):
        """Replay the learned sequence from the start node.

        Parameters
        ----------
        max_events : int
            Most feature firings to produce.
        horizon : float
            Longest wait (s) for the next firing; rehearsal stops when nothing fires within it.
        dt : float
            Time resolution, s.
        rel_threshold : float
            A node's activation is normalised by the total weight of its live connections (1: every live
            input arrives at its learned delay); the next firing is the earliest peak of the strongest
            node whose normalised activation reaches this value.

        Returns
        -------
        list of (node, time) pairs, the start node first at time 0.
        """
        last = np.full(self.n_nodes, -np.inf)
        last[0] = 0.0
        events = [(0, 0.0)]
        t = 0.0
        steps = np.arange(1, int(np.ceil(horizon / dt)) + 1) * dt
        for _ in range(int(max_events)):
            grid = t + steps
            live = self.live(last)
            A = self.rec.delayed_input(grid[:, None] - last[None, :], self.tolerance, 2 * dt, live)
            total = (self.rec.w * live).sum(axis=0)
            A = np.where(total > 0, A / np.where(total > 0, total, 1.0), 0.0)
            A[:, 0] = 0.0
            S = A.max(axis=1)
            ok = np.flatnonzero(S >= rel_threshold)
            if not len(ok):
                break
            g = int(ok[0])
            while g + 1 < len(S) and S[g + 1] >= S[g]:
                g += 1
            j = int(np.argmax(A[g]))
            t = float(grid[g])
            last[j] = t
            events.append((j, t))
        return events


class DecisionModule:
    """The if-then switch between observing and reproducing (section 2.2).

    While observing, TC (visual) activity reaches PM and the cerebellum but is blocked from flowing down
    to M1; while reproducing, PM is driven by the cerebellum's rehearsal and M1 receives PM's output.

    Parameters
    ----------
    mode : {"observe", "reproduce"}
        The initial mode.
    """

    modes = ("observe", "reproduce")

    def __init__(self, mode: str = "observe"):
        self.set_mode(mode)

    def set_mode(self, mode: str) -> None:
        """Switch between observing and reproducing.

        Parameters
        ----------
        mode : {"observe", "reproduce"}
            The new mode.

        Raises
        ------
        DataError
            Another mode.
        """
        if mode not in self.modes:
            raise DataError(f"decision module: mode must be one of {self.modes}, got {mode!r}")
        self.mode = mode

    def route(self, tc, rehearsal):
        """PM input and M1 input for the current mode: ``(pm, m1)``.

        Observing: ``pm = tc`` and ``m1 = 0`` (TC is blocked from M1). Reproducing: ``pm = rehearsal`` and
        ``m1 = rehearsal``.

        Parameters
        ----------
        tc : array_like
            TC (visual) activity.
        rehearsal : array_like
            The cerebellum's rehearsal, of the same shape.

        Returns
        -------
        pm, m1 : ndarray
            Inputs of PM and of M1.
        """
        tc = np.asarray(tc, float)
        rehearsal = np.asarray(rehearsal, float)
        if self.mode == "observe":
            return tc, np.zeros_like(tc)
        return rehearsal, rehearsal
