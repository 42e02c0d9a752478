"""Factor-graph kinematic models learned from motor babbling (scikit-learn style)."""

from __future__ import annotations

import copy
from collections.abc import Sequence

import numpy as np
from scipy.spatial import cKDTree

import fgkin
from fgkin import DataError, NotFittedError
from fgkin.grid import grid_marginals

from ._data import as_array, make_codes, output_width, rows_in_range, to_output
from .kinematics import Omnibot, PlanarArm
from .markov import MarkovChainIK

__all__ = ["StarModel", "OmnibotIK", "OmnibotFK", "ArmIK", "ArmFK", "KNNRegressor", "make_codes", "rows_in_range"]


def check_query(code, values):
    """Query values for a learned code, or a DataError naming the column and first row outside its range."""
    v = np.asarray(values, dtype=float)
    bad = ~((v >= code.low) & (v <= code.high))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataError(f"query column {code.name!r} row {i}: {v[i]:.6g} is outside the learned range "
                        f"[{code.low:.6g}, {code.high:.6g}]")
    return v


def _fit_forward(model, forward_cls, df):
    """With ``model.refine`` steps, learn the forward model the answers are
    refined on (``model.forward_``, widths from ``model.forward_widths``)."""
    if int(model.refine) != model.refine or model.refine < 0:
        raise ValueError(f"refine must be a number of steps >= 0, got {model.refine!r}")
    model.__dict__.pop("forward_", None)   # none left from an earlier fit on other data
    if model.refine:
        jw, pw = model.forward_widths
        model.forward_ = forward_cls(model.n_states, width_factor=jw,
                                     output_width_factor=output_width(model.n_states, pw)).fit(df)


def _refined(model, start, target, low=None):
    """``start`` after ``model.refine`` Gauss-Newton steps on ``model.forward_``
    (recording ``model.residual_``), or ``start`` itself without refinement."""
    if not model.refine:
        model.__dict__.pop("residual_", None)   # no stale residuals from an earlier refined call
        return start
    if not hasattr(model, "forward_"):
        raise NotFittedError(f"{type(model).__name__}: refine > 0 needs the forward model; fit with refine > 0")
    from .refine import refine_on

    out, model.residual_ = refine_on(model.forward_, start, target, model.refine, low=low)
    return out


class StarModel:
    """One star-shaped factor graph per output: f(inputs..., output) learned as
    joint soft counts (Fig. 6's decoupling); a query is exact BP with the
    inputs' population codes as soft evidence, batched over queries.

    With joint counts the answer is the data-weighted average of the outputs
    of training samples near the query (in the code's resolution), so cells
    the babbling never visited carry no weight.

    Parameters
    ----------
    inputs, outputs : sequence of str
        Column names.
    n_states : int
        Neurons per population code.
    width_factor : float or sequence of float
        Tuning width of the input codes relative to the spacing of their
        centres. A sequence is a set of candidates: ``fit`` then picks the one
        with the lowest NRMSE on a validation split (like choosing k for a
        kNN), useful when the training data are noisy and wider curves
        average the noise out.
    output_width_factor : float, optional
        The same for the output codes (default: ``width_factor``).
    validation_fraction, max_validation, seed
        The validation split when choosing a width: that fraction of the rows,
        at most ``max_validation`` of them, drawn with ``seed``.

    Attributes
    ----------
    codes_, graphs_ : the learned codes and one factor graph per output.
    width_factor_ : float, the input width used.
    validation_nrmse_ : dict width -> mean validation NRMSE in % (only when choosing).
    """

    def __init__(self, inputs: Sequence[str], outputs: Sequence[str], n_states: int = 50,
                 pseudo_count: float = 1e-9, decode: str = "peak", margin: float = 0.0,
                 width_factor: float | Sequence[float] = 1.0, output_width_factor: float | None = None,
                 validation_fraction: float = 0.2, max_validation: int = 2000, seed: int = 0):
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        self.n_states = n_states
        self.pseudo_count = pseudo_count
        self.decode = decode
        self.margin = margin
        self.width_factor = width_factor
        self.output_width_factor = output_width_factor
        self.validation_fraction = validation_fraction
        self.max_validation = max_validation
        self.seed = seed

    def fit(self, df):
        """Learn the tables from a babbling DataFrame; returns self."""
        widths = [float(w) for w in np.atleast_1d(self.width_factor)]
        if len(widths) > 1:
            self.validation_nrmse_ = self._validate(df, widths)
            self.width_factor_ = min(self.validation_nrmse_, key=self.validation_nrmse_.get)
        else:
            self.width_factor_ = widths[0]
        self._fit_tables(df, self.width_factor_)
        return self

    def _validate(self, df, widths):
        from .metrics import nrmse

        perm = np.random.default_rng(self.seed).permutation(len(df))
        nv = max(1, min(self.max_validation, int(len(df) * self.validation_fraction)))
        val, train = df.iloc[perm[:nv]], df.iloc[perm[nv:]]
        scores = {}
        for w in widths:
            probe = copy.copy(self)
            probe._fit_tables(train, w)
            inside = rows_in_range(probe.codes_, val, self.inputs)
            pred = StarModel.predict(probe, val.loc[inside, list(self.inputs)].to_numpy())   # the BP answer
            scores[w] = float(np.mean(nrmse(val.loc[inside, list(self.outputs)].to_numpy(), pred)) * 100)
        return scores

    def _output_width(self, width):
        """Tuning width of the output codes (in spacings) for input width ``width``."""
        return width if self.output_width_factor is None else self.output_width_factor

    def _fit_tables(self, df, width):
        ow = self._output_width(width)
        codes = (make_codes(df, self.inputs, self.n_states, self.margin, width)
                 + make_codes(df, self.outputs, self.n_states, self.margin, ow))
        self.codes_ = {c.name: c for c in codes}
        self.graphs_ = {}
        scopes = [[self.codes_[c] for c in self.inputs + (o,)] for o in self.outputs]
        for o, scope, counts in zip(self.outputs, scopes, fgkin.count_tables(scopes, df)):
            g = fgkin.FactorGraph(scope)
            g.add_factor([c.name for c in scope], counts + self.pseudo_count, name=f"f_{o}")
            self.graphs_[o] = g

    def _check(self):
        if not hasattr(self, "graphs_"):
            raise NotFittedError(f"{type(self).__name__}: call fit before predict")

    def beliefs(self, x):
        """Posterior beliefs over each output's neurons: {output: (N, K)}."""
        self._check()
        a, _ = as_array(x, self.inputs, f"{type(self).__name__}.predict")
        ev = {}
        for j, c in enumerate(self.inputs):
            ev[c] = self.codes_[c].encode(check_query(self.codes_[c], a[:, j]))
        return {o: fgkin.infer(g, ev, query=[o], compute_log_z=False).marginals[o]
                for o, g in self.graphs_.items()}

    def predict(self, x):
        """Decoded outputs for queries x (N, len(inputs)) or a DataFrame; same type back."""
        _, frame = as_array(x, self.inputs, f"{type(self).__name__}.predict")
        b = self.beliefs(x)
        out = np.column_stack([self.codes_[o].decode(np.atleast_2d(b[o]), self.decode) for o in self.outputs])
        return to_output(out, self.outputs, frame)


class OmnibotIK(StarModel):
    """Inverse kinematics of the omnidirectional robot: body velocity (vx, vy, w)
    to wheel commands (m1, m2, m3), one factor f(vx, vy, w, m_i) per wheel (Fig. 6).
    ``width_factor`` may be a sequence of candidates chosen on a validation split
    (see :class:`StarModel`). The output curves are wide: by default
    ``max(1, 2.5 (K - 1) / 49)`` spacings, about 5% of the wheel's range (2.5
    spacings at K = 50). They smooth the posterior over the wheel's neurons, a
    mixture of the nearby samples' codes, so that its peak follows their
    average. Chosen on a validation split of independent babbling
    (``benchmarks/kinematics_choices.py``): mean NRMSE
    0.354% at 1.0 and 0.306% at 2.5 spacings for K = 50; at K = 15 1.0 is best
    (1.361%; 2.5 gives 1.513%).

    ``refine`` and ``forward_widths`` work as in :class:`ArmIK`: ``fit`` also
    learns the forward model (:class:`OmnibotFK`, ``forward_``) and ``predict``
    takes that many Gauss-Newton steps on it from the BP answer, recording
    ``residual_``. A width validation split scores the BP answer."""

    def __init__(self, n_states: int = 50, *, width_factor: float | Sequence[float] = 0.5,
                 output_width_factor: float | None = None, refine: int = 0,
                 forward_widths: tuple[float | Sequence[float], float] = (0.5, 2.5), **kw):
        super().__init__(Omnibot.body, Omnibot.wheels, n_states, width_factor=width_factor,
                         output_width_factor=output_width_factor, **kw)
        self.refine = refine
        self.forward_widths = forward_widths

    def _output_width(self, width):
        if self.output_width_factor is None:
            return output_width(self.n_states, 2.5)
        return self.output_width_factor

    def fit(self, df):
        """Learn the tables (and, with ``refine``, the forward model) from babbling; returns self."""
        _fit_forward(self, OmnibotFK, df)
        return super().fit(df)

    def predict(self, x):
        """Wheel commands for body velocities x (N, 3) or a DataFrame; same type back.
        With ``refine``, the BP answer refined on the learned forward model."""
        a, frame = as_array(x, self.inputs, "OmnibotIK.predict")
        out = _refined(self, super().predict(a), a)
        return to_output(out, self.outputs, frame)


class OmnibotFK(StarModel):
    """Forward kinematics of the omnidirectional robot: wheels to body velocity."""

    def __init__(self, n_states: int = 50, **kw):
        super().__init__(Omnibot.wheels, Omnibot.body, n_states, **kw)


class ArmFK(StarModel):
    """Forward model of the arm, Fig. 7c: each pose variable (x, y, alpha) a
    factor of the three joints, f(theta1, theta2, theta3, p)."""

    def __init__(self, n_states: int = 50, **kw):
        super().__init__(PlanarArm.joints, PlanarArm.pose, n_states, **kw)


class ArmIK:
    """Inverse kinematics of the planar arm: gripper pose (x, y, alpha) to joints.

    Parameters
    ----------
    n_states : int
        Neurons per population code.
    structure : {"full", "decoupled", "markov"}
        ``"full"`` (default): the fully constrained model of Fig. 7c. Each pose
        variable p has a factor P(p | theta1, theta2, theta3) learned from the
        babbling (the forward model, smooth everywhere), the joints a prior
        P(theta) from the babbling times the elbow-down constraint
        (theta2 >= 0). A query puts the pose's population codes on x, y and
        alpha and computes the exact sum-product posterior over the K^3 joint
        grid (what BP on this loopy graph approximates; K^3 cells are far
        fewer than loopy BP would visit on these 4-ary factors), then decodes
        each joint's marginal.
        ``"decoupled"``: one star factor f(x, y, alpha, theta_i) per joint
        (:class:`StarModel`, narrow pose codes), exact BP on each tree; the
        more accurate of the two in the benchmark.
        ``"markov"``: the Markov chain theta1 -> theta2 -> theta3 of Fig. 8
        with the pose as evidence, solved by Algorithm 1
        (:class:`fgkin_robots.markov.MarkovChainIK`); iterations and final
        KL divergence per query are in ``n_iter_`` and ``divergence_``.
    width_factor : float, optional
        Tuning width of the joint codes relative to their spacing; default 0.6
        for ``"full"`` (the joints are its parents) and, for ``"decoupled"``
        (the joints are its outputs, where wide curves smooth the posterior
        mixture), ``max(1, 3.0 (K - 1) / 49)``: 3.0 at K = 50, about 6% of each
        joint's range (validation NRMSE at K = 50: 1.73% at 1.0, 1.47% at 3.0;
        at K = 30: 2.30% at 1.0, 2.17% at 1.8; ``benchmarks/kinematics_choices.py``).
    pose_width_factor : float or sequence of float
        Tuning width of the pose codes relative to their spacing. With
        ``"decoupled"`` a sequence is a set of candidates chosen on a
        validation split (:class:`StarModel`); the choice is then in
        ``model_.width_factor_``.
    decode : str
        Readout of the joints' marginals (see :meth:`fgkin.PopulationCode.decode`).
    elbow_down : bool
        Zero prior mass on theta2 < 0 (and, when refining, theta2 kept >= 0).
    refine : int
        Gauss-Newton steps on the learned forward model after the BP answer
        (default 0: the paper's models as they are). With ``refine > 0``,
        ``fit`` also learns the forward model of Fig. 7c as star factors
        f(theta1, theta2, theta3, p) (:class:`ArmFK`), and ``predict`` moves
        each BP answer so that the decoded forward model reproduces the queried
        pose (:func:`fgkin_robots.refine.refine_inverse`: finite-difference
        Jacobians of the learned model, damping 1e-3, steps of at most two
        spacings of the joint codes). The BP posterior has the resolution of
        its codes and is biased where the inverse bends sharply (near the
        stretched arm); the forward mapping is smooth over the uniformly
        babbled joints, so its learned model is several times more accurate
        (``benchmarks/kinematics_choices.py`` prints the validation figures
        behind these defaults).
    forward_widths : (float or sequence of float, float)
        Tuning widths of that forward model: its joint codes (in spacings; a
        sequence is a set of candidates chosen on a validation split of the
        forward model's own predictions, see :class:`StarModel`) and its pose
        codes (spacings at K = 50, the same fraction of the range at other K,
        see :func:`output_width`).

    Attributes
    ----------
    model_ : the fitted decoupled or Markov model (None for ``"full"``).
    forward_ : :class:`ArmFK`, the learned forward model (only with ``refine``).
    residual_ : ndarray of shape (N,)
        After a refined ``predict``: the distance between the learned forward
        model's pose at each answer and the query, in fractions of each pose
        variable's range (Euclidean over x, y, alpha).
    """

    def __init__(self, n_states: int = 50, structure: str = "full", *, width_factor: float | None = None,
                 pose_width_factor: float = 0.4, decode: str = "peak", elbow_down: bool = True,
                 pseudo_count: float = 1e-3, refine: int = 0,
                 forward_widths: tuple[float | Sequence[float], float] = (0.5, 2.5)):
        if structure not in ("full", "decoupled", "markov"):
            raise ValueError(f"structure must be 'full', 'decoupled' or 'markov', got {structure!r}")
        self.n_states = n_states
        self.structure = structure
        self.width_factor = width_factor
        self.pose_width_factor = pose_width_factor
        self.decode = decode
        self.elbow_down = elbow_down
        self.pseudo_count = pseudo_count
        self.refine = refine
        self.forward_widths = forward_widths

    def fit(self, df):
        """Learn from a babbling DataFrame (theta1..3, x, y, alpha); returns self."""
        if self.structure != "decoupled" and np.ndim(self.pose_width_factor):
            raise ValueError("a sequence of pose_width_factor candidates needs structure='decoupled'")
        _fit_forward(self, ArmFK, df)
        if self.structure == "markov":
            self.model_ = MarkovChainIK(self.n_states, decode=self.decode).fit(df)
        elif self.structure == "decoupled":
            self.model_ = StarModel(PlanarArm.pose, PlanarArm.joints, self.n_states, decode=self.decode,
                                    width_factor=self.pose_width_factor,
                                    output_width_factor=(output_width(self.n_states, 3.0) if self.width_factor is None
                                                         else self.width_factor)).fit(df)
        else:
            self._fit_full(df)
        return self

    def _fit_full(self, df):
        K = self.n_states
        joints = make_codes(df, PlanarArm.joints, K, 0.0, 0.6 if self.width_factor is None else self.width_factor)
        pose = make_codes(df, PlanarArm.pose, K, 0.0, self.pose_width_factor)
        self.codes_ = {c.name: c for c in joints + pose}
        prior, *counts = fgkin.count_tables([joints] + [joints + [p] for p in pose], df)
        prior += self.pseudo_count
        if self.elbow_down:
            prior[:, joints[1].centres < 0, :] = 0.0
        self.prior_ = (prior / prior.sum()).ravel()
        tabs = []
        for c in counts:
            c += self.pseudo_count
            c /= c.sum(axis=3, keepdims=True)          # P(p | theta), stored p-major: (K, K^3)
            tabs.append(np.ascontiguousarray(c.reshape(-1, K).T))
        self.tables_ = np.stack(tabs)
        self.model_ = None

    def _check(self):
        if not hasattr(self, "model_"):
            raise NotFittedError("ArmIK: call fit before predict")

    def beliefs(self, x, *, return_log_z: bool = False):
        """Marginal beliefs over each joint's neurons, {joint: (N, K)} (structure 'full').

        The exact posterior over the K^3 joint grid given the pose codes
        (:func:`fgkin.grid.grid_marginals`, what BP on the star with the grid
        at its centre computes). With ``return_log_z`` also each query's log
        evidence mass log Z (N,)."""
        self._check()
        a, _ = as_array(x, PlanarArm.pose, "ArmIK.predict")
        ev = [self.codes_[n].encode(check_query(self.codes_[n], a[:, j])) for j, n in enumerate(PlanarArm.pose)]
        K = self.n_states
        marg, log_z = grid_marginals(self.prior_, self.tables_, ev, (K, K, K))
        if not return_log_z and not np.all(np.isfinite(log_z)):
            i = int(np.flatnonzero(~np.isfinite(log_z))[0])
            raise fgkin.EvidenceError(f"query row {i}: pose {tuple(a[i])} has zero probability under the model")
        out = dict(zip(PlanarArm.joints, marg))
        return (out, log_z) if return_log_z else out

    def predict(self, x):
        """Joint angles for poses x (N, 3) or a DataFrame (x, y, alpha); same type back."""
        self._check()
        a, frame = as_array(x, PlanarArm.pose, "ArmIK.predict")
        if self.model_ is not None:
            out = np.asarray(self.model_.predict(a))
            if self.structure == "markov":
                self.n_iter_, self.divergence_ = self.model_.n_iter_, self.model_.divergence_
        else:
            b = self.beliefs(a)
            out = np.column_stack([self.codes_[j].decode(b[j], self.decode) for j in PlanarArm.joints])
        out = _refined(self, out, a, low=self._refine_low())
        return to_output(out, PlanarArm.joints, frame)

    def _refine_low(self):
        """Lower joint bounds of the refinement beyond the learned range: theta2 >= 0 with ``elbow_down``."""
        fk = getattr(self, "forward_", None)
        if not (self.refine and self.elbow_down) or fk is None:
            return None
        t2 = fk.codes_["theta2"]
        if t2.high <= 0.0:
            raise DataError(f"ArmIK: elbow_down=True, but the babbling's theta2 never reaches 0 or above "
                            f"(learned range [{t2.low:.4g}, {t2.high:.4g}] rad)")
        return [-np.inf, 0.0, -np.inf]


class KNNRegressor:
    """k-nearest-neighbour regression on range-scaled inputs (scipy KD-tree),
    k chosen on a validation split: the simple learned baseline."""

    def __init__(self, inputs, outputs, ks=(1, 2, 3, 5, 8, 13, 21), val_fraction=0.2, seed=0):
        self.inputs, self.outputs, self.ks = tuple(inputs), tuple(outputs), tuple(ks)
        self.val_fraction, self.seed = val_fraction, seed

    def fit(self, df):
        X = df[list(self.inputs)].to_numpy(float)
        Y = df[list(self.outputs)].to_numpy(float)
        self.lo_, self.span_ = X.min(0), np.ptp(X, 0) + 1e-12
        rng = np.random.default_rng(self.seed)
        perm = rng.permutation(len(X))
        nv = int(len(X) * self.val_fraction)
        va, tr = perm[:nv], perm[nv:]
        tree = cKDTree((X[tr] - self.lo_) / self.span_)
        err = {}
        for k in self.ks:
            _, i = tree.query((X[va] - self.lo_) / self.span_, k=k)
            pred = Y[tr][i.reshape(len(va), -1)].mean(axis=1)
            err[k] = np.mean(((pred - Y[va]) / (np.ptp(Y, 0) + 1e-12)) ** 2)
        self.k_ = min(err, key=err.get)
        self.tree_ = cKDTree((X - self.lo_) / self.span_)
        self.Y_ = Y
        return self

    def predict(self, x):
        a, _ = as_array(x, self.inputs, "KNNRegressor.predict")
        _, i = self.tree_.query((a - self.lo_) / self.span_, k=self.k_)
        return self.Y_[i.reshape(len(a), -1)].mean(axis=1)
