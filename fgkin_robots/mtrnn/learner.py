"""The MTRNN sequence learner: training by BPTT with momentum or Adam, closed- and semi-closed-loop generation."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence

import numpy as np

from fgkin import DataError, FgkinError, FileFormatError

from ..sequences.base import Generated, SequenceLearner
from ..sequences.demos import Demonstrations
from . import coding
from .network import Layout, closed_loop_nodes, init_params, loss, make_batch, open_loop_nodes
from .shards import ShardedBatch, resolve_n_jobs

__all__ = ["MTRNN", "NonFiniteLossError", "BENCHMARK_PARAMS", "mtrnn_benchmark"]

_FORMAT = "fgkin-mtrnn-1"


class NonFiniteLossError(FgkinError, FloatingPointError):
    """Training produced a NaN or infinite loss (the learning rate is too high for the data)."""


class MTRNN(SequenceLearner):
    """Multiple-timescale recurrent neural network (Tatsch et al., section 3; Yamashita & Tani 2008).

    Fast context units (``tau_fast``) receive the softmax-coded inputs and emit a
    softmax per dimension; slow context units (``tau_slow``) talk only to the
    context; every context unit is a leaky integrator with activation
    ``1.7159 tanh(0.667 u)`` (Eq. 2). Each training sequence gets its own learned
    initial state of the slow units (the fast ones start at 0), so one network
    stores several sequences and the initial state selects which one it replays.
    Trained by back-propagation through time (hand-written, numba) on the KL
    divergence between the coded demonstrations and the outputs (Eq. 8), in open
    loop predicting ``horizon`` steps ahead from every demonstrated input (Fig. 11A).

    Parameters
    ----------
    n_fast, n_slow : int
        Fast and slow context units (paper: 40 and 20).
    tau_fast, tau_slow : float
        Their time constants in steps (paper: 5 and 100).
    n_reference : int
        Softmax units per dimension (paper: 11).
    sigma : float
        Width of the softmax code (paper: 0.05), dividing the squared distance in
        coded units where each dimension's range is [-1, 1]; see
        :mod:`fgkin_robots.mtrnn.coding` for why.
    margin : float
        The coding range is the training data's range widened by ``margin`` of its
        width on each side.
    horizon : int or "closed"
        Steps predicted ahead from every demonstrated input in training (paper
        l = 5; 1 is plain teacher forcing); ``"closed"`` trains the closed loop
        from the initial states.
    env_dims : sequence of str, optional
        Dimensions given by the environment (the neck angles in the paper's
        semi-closed loop): in training branches and in generation they come from
        the data, not from the network's own prediction. Default: none (the
        network feeds back every dimension).
    missing_env_dims : {"raise", "ignore"}
        What ``fit`` does with ``env_dims`` the demonstrations lack: raise a DataError (default) or
        leave them out (the benchmark's setting, so that the one learner runs on data sets with and
        without the neck angles).
    optimizer : {"adam", "momentum"}
        ``"momentum"`` is the paper's gradient descent with momentum (Eqs. 9-10);
        ``"adam"`` converges in far fewer epochs (the paper needed 85,000).
    learning_rate : float, optional
        Step size for weights and biases (default 1e-3 for Adam, the paper's 3e-5
        for momentum, which applies to the summed loss of Eq. 8).
    initial_state_lr : float, optional
        Step size of the slow initial states (default: ``learning_rate``).
    momentum : float
        Momentum mu of Eq. 9 (paper 0.9); Adam's beta1.
    clip_norm : float or None
        The gradient (of the summed loss) is rescaled to at most this L2 norm.
    weight_decay : float
        Shrinks the connection weights (``W``, ``Win``, ``Wout``; not the biases nor the initial states)
        every epoch: with Adam decoupled from the gradient (AdamW: ``w -= learning_rate * weight_decay * w``),
        with momentum as the gradient of ``weight_decay / 2 * |w|^2``. 0 (default): none, as in the paper.
    n_epochs : int
        Epochs (one full-batch update over all sequences each).
    random_state : int
        Seed of the initialisation, U(-1/M, 1/M) with M the number of context units.
    warm_start : bool
        A second ``fit`` continues from the current weights and optimiser state.
    progress : bool
        Show a tqdm progress bar with the loss.
    dtype : {"float64", "float32"}
        Float type of the forward pass and BPTT in training (generation always runs in float64).
        float32 is about 1.5x faster; its gradient agrees with the float64 one to about 1e-6
        relative on the paper's network (``tests/test_mtrnn.py`` asserts below 1e-4 on a small one);
        the weights, the optimiser and the summed loss stay float64.
    n_jobs : int or None
        Threads for training (scikit-learn's convention: None is 1, -1 every core). The sequences are
        split into that many shards of about equal work, each run by the numba kernels in its own
        thread, BLAS held to one thread meanwhile (the whole process's BLAS, while an epoch runs:
        :mod:`fgkin_robots.mtrnn.shards`); the result differs
        from one thread's by the order of floating-point summation only. The paper's 9 sequences on 2
        cores: its float32 training 65 s instead of 108 s (``benchmarks/train_mtrnn.py``; an epoch
        1.3-1.5x faster in ``benchmarks/compare_mtrnn_kernels.py``'s runs, the machine's speed drifting).
        Generation runs in one thread.

    Attributes
    ----------
    theta_ : ndarray
        All parameters, flat (see :class:`~fgkin_robots.mtrnn.network.Layout`).
    tau_ : ndarray of shape (n_fast + n_slow,)
        Time constants (float64; the kernels divide by them).
    lo_, hi_ : ndarray of shape (D,)
        Coding range of each dimension, in its units.
    loss_curve_ : ndarray
        Summed KL loss (Eq. 8, nats) at every epoch, over all epochs trained so far.
    epochs_ : int
        Epochs trained in total (continued by ``warm_start`` or ``init``).
    x0_ : ndarray of shape (S, D)
        First sample of every training sequence (the first input of generation).
    lengths_ : tuple of int
        Training sequence lengths (generation runs this many steps).
    """

    supports = frozenset({"context"})
    has_std = False
    context_selects_sequence = True   # one learned initial state per training sequence

    def __init__(self, n_fast: int = 40, n_slow: int = 20, tau_fast: float = 5.0, tau_slow: float = 100.0,
                 n_reference: int = coding.N_REFERENCE, sigma: float = coding.SIGMA, margin: float = 0.1,
                 horizon: int | str = 5, env_dims: Sequence[str] | None = None, optimizer: str = "adam",
                 learning_rate: float | None = None, initial_state_lr: float | None = None, momentum: float = 0.9,
                 clip_norm: float | None = 100.0, n_epochs: int = 2000, random_state: int = 0,
                 warm_start: bool = False, progress: bool = False, dtype: str = "float64",
                 weight_decay: float = 0.0, missing_env_dims: str = "raise", n_jobs: int | None = None):
        self.n_fast = n_fast
        self.n_slow = n_slow
        self.tau_fast = tau_fast
        self.tau_slow = tau_slow
        self.n_reference = n_reference
        self.sigma = sigma
        self.margin = margin
        self.horizon = horizon
        self.env_dims = env_dims
        self.optimizer = optimizer
        self.learning_rate = learning_rate
        self.initial_state_lr = initial_state_lr
        self.momentum = momentum
        self.clip_norm = clip_norm
        self.n_epochs = n_epochs
        self.random_state = random_state
        self.warm_start = warm_start
        self.progress = progress
        self.dtype = dtype
        self.weight_decay = weight_decay
        self.missing_env_dims = missing_env_dims
        self.n_jobs = n_jobs

    # ------------------------------------------------------------- validation
    def _check_params(self):
        for name in ("n_fast", "n_slow", "n_epochs"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < (0 if name == "n_epochs" else 1):
                raise DataError(f"{name} must be a positive integer, got {v!r}")
        for name in ("tau_fast", "tau_slow"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 1):
                raise DataError(f"{name} must be a time constant >= 1 step, got {v!r}")
        if not (np.isfinite(self.sigma) and self.sigma > 0):
            raise DataError(f"sigma must be positive, got {self.sigma!r}")
        if self.optimizer not in ("adam", "momentum"):
            raise DataError(f"optimizer must be 'adam' or 'momentum', got {self.optimizer!r}")
        if self.horizon != "closed" and (isinstance(self.horizon, bool) or int(self.horizon) != self.horizon
                                         or self.horizon < 1):
            raise DataError(f"horizon must be an integer >= 1 or 'closed', got {self.horizon!r}")
        if not 0 <= self.momentum < 1:
            raise DataError(f"momentum must be in [0, 1), got {self.momentum!r}")
        if self.dtype not in ("float64", "float32"):
            raise DataError(f"dtype must be 'float64' or 'float32', got {self.dtype!r}")
        if self.clip_norm is not None and not self.clip_norm > 0:
            raise DataError(f"clip_norm must be positive or None, got {self.clip_norm!r}")
        if self.missing_env_dims not in ("raise", "ignore"):
            raise DataError(f"missing_env_dims must be 'raise' or 'ignore', got {self.missing_env_dims!r}")
        if not (np.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise DataError(f"weight_decay must be a number >= 0, got {self.weight_decay!r}")
        return resolve_n_jobs(self.n_jobs)

    def _lr(self):
        lr = self.learning_rate if self.learning_rate is not None else (1e-3 if self.optimizer == "adam" else 3e-5)
        lr0 = self.initial_state_lr if self.initial_state_lr is not None else lr
        for name, v in (("learning_rate", lr), ("initial_state_lr", lr0)):
            if not (np.isfinite(v) and v > 0):
                raise DataError(f"{name} must be positive, got {v!r}")
        return lr, lr0

    def _closed_mask(self, dims):
        env = [] if self.env_dims is None else list(self.env_dims)
        unknown = [d for d in env if d not in dims]
        if unknown and self.missing_env_dims != "ignore":
            raise DataError(f"env_dims {unknown} are not dimensions of the demonstrations ({list(dims)})")
        return np.array([d not in env for d in dims], np.uint8)

    # --------------------------------------------------------------- fitting
    def fit(self, demos, y=None, *, init=None) -> MTRNN:
        """Train on the demonstrations (one learned initial state per demonstration).

        Parameters
        ----------
        demos : Demonstrations, list of (T_i, D) arrays or long DataFrame
        y : ignored
        init : str, path, dict or fitted MTRNN, optional
            Resume from saved weights (:meth:`save_weights`) or another fitted
            network of the same shape: weights, initial states, coding range and
            optimiser state are taken from it and ``n_epochs`` more epochs run.

        Returns
        -------
        MTRNN
            This learner, fitted.

        Raises
        ------
        DataError
            Bad demonstrations (different dimensions, NaN, ...), bad parameters, or an
            ``init`` of another shape.
        CodingRangeError
            With ``init``: data outside its coding range.
        NonFiniteLossError
            The loss became NaN or infinite (the learner is left as it was).
        """
        self._init = init
        try:
            return super().fit(demos, y)
        finally:
            del self._init

    def _fit(self, demos: Demonstrations) -> None:
        n_jobs = self._check_params()
        lr, lr0 = self._lr()
        init = self._init
        state = None
        if init is not None:
            state = _load_state(init)
        elif self.warm_start and hasattr(self, "theta_"):
            state = self._state()
        layout = Layout(demos.n_dims, int(self.n_reference), int(self.n_fast), int(self.n_slow), demos.n_demos)
        tau = np.concatenate([np.full(layout.n_fast, float(self.tau_fast)), np.full(layout.n_slow,
                                                                                      float(self.tau_slow))])
        x = np.concatenate(demos.trajectories)
        if state is not None:
            if tuple(state["shape"]) != (layout.n_dims, layout.n_reference, layout.n_fast, layout.n_slow,
                                         layout.n_seq):
                raise DataError(f"init has shape (dims, references, fast, slow, sequences) = "
                                f"{tuple(int(v) for v in state['shape'])}, the data and parameters need "
                                f"{(layout.n_dims, layout.n_reference, layout.n_fast, layout.n_slow, layout.n_seq)}")
            if "tau" in state and not np.array_equal(np.asarray(state["tau"], float), tau):
                raise DataError("init was trained with other time constants (tau_fast, tau_slow) than this network's")
            lo, hi = state["lo"], state["hi"]
            theta = state["theta"].copy()
            opt = {k: state[k].copy() for k in ("m", "v")}
            step = int(state["step"])
            curve = list(state["loss_curve"])
        else:
            lo, hi = coding.coding_range(x, self.margin)
            theta = init_params(layout, np.random.default_rng(self.random_state))
            opt = {"m": np.zeros_like(theta), "v": np.zeros_like(theta)}
            step, curve = 0, []
        z = coding.to_coded(x, lo, hi, demos.dims, "training data")
        logX = coding.log_encode(z, layout.n_reference, self.sigma)
        closed = self._closed_mask(demos.dims)
        lengths = demos.lengths
        nodes = (closed_loop_nodes(lengths) if self.horizon == "closed" else
                 open_loop_nodes(lengths, int(self.horizon)))
        batch = ShardedBatch(layout, logX, nodes, closed, n_jobs, dtype=self.dtype)   # one shard: no threads
        rates = np.where(layout.initial_state_mask(), lr0, lr)
        decay = np.zeros(layout.size)
        if self.weight_decay:
            sl = layout.slices()
            for k in ("W", "Win", "Wout"):
                decay[sl[k]] = float(self.weight_decay)
        with batch:
            theta, opt, step, curve = self._train(layout, tau, batch, theta, opt, step, curve, rates, decay)
        self.layout_ = layout
        self.theta_ = theta
        self.tau_ = tau
        self.lo_, self.hi_ = lo, hi
        self.closed_ = closed
        self.loss_curve_ = np.array(curve)
        self.epochs_ = step
        self.x0_ = np.array([a[0] for a in demos.trajectories])
        self.lengths_ = tuple(lengths)
        self.env_demo_ = [np.array(a[:, ~closed.astype(bool)]) for a in demos.trajectories]
        self._opt = opt

    def _train(self, layout, tau, batch, theta, opt, step, curve, rates, decay):
        from tqdm.auto import tqdm

        grad = np.zeros_like(theta)
        m, v = opt["m"], opt["v"]
        mu = float(self.momentum)
        beta2, eps = 0.999, 1e-8
        bar = tqdm(range(int(self.n_epochs)), disable=not self.progress, desc="MTRNN", unit="epoch")
        per = max(batch.n_scored * layout.n_dims, 1)
        for _ in bar:
            value, grad = batch.loss_and_grad(theta, tau, self.sigma, grad)
            if not (np.isfinite(value) and np.isfinite(grad).all()):
                bar.close()
                raise NonFiniteLossError(
                    f"MTRNN training: the loss became {value} at epoch {step + 1} (last finite loss "
                    f"{curve[-1] if curve else 'none'}); lower learning_rate or clip_norm")
            if self.clip_norm is not None:
                norm = np.linalg.norm(grad)
                if norm > self.clip_norm:
                    grad *= self.clip_norm / norm
            step += 1
            with np.errstate(over="ignore", invalid="ignore"):  # a non-finite step is caught at the next epoch
                if self.optimizer == "momentum":  # Eqs. 9-10
                    if self.weight_decay:
                        grad += decay * theta
                    m *= mu
                    m -= rates * grad
                    theta += m
                else:
                    m *= mu
                    m += (1 - mu) * grad
                    v *= beta2
                    v += (1 - beta2) * grad * grad
                    if self.weight_decay:
                        theta -= rates * decay * theta
                    theta -= rates * (m / (1 - mu ** step)) / (np.sqrt(v / (1 - beta2 ** step)) + eps)
            curve.append(value)
            if self.progress:
                bar.set_postfix(loss=f"{value:.4g}", kl_per_dim=f"{value / per:.3g}", refresh=False)
        bar.close()
        return theta, {"m": m, "v": v}, step, curve

    def _check_fitted(self) -> None:
        super()._check_fitted()
        if not hasattr(self, "theta_"):  # a fit that stopped with an error
            from fgkin import NotFittedError

            raise NotFittedError("this MTRNN has no trained weights (its last fit failed); call fit(demos) again")

    # ------------------------------------------------------------ generation
    def _sequence_index(self, s):
        if isinstance(s, (bool, np.bool_)) or not isinstance(s, (int, np.integer)):
            raise DataError(f"context sequence must be an integer index, got {s!r}")
        if not 0 <= s < len(self.lengths_):
            raise DataError(f"context sequence {s} out of range: the network learned {len(self.lengths_)} sequences")
        return int(s)

    def _environment(self, env, s):
        closed = self.closed_.astype(bool)
        names = [d for d, c in zip(self.dims_, closed) if not c]
        if isinstance(env, str) and env == "demo":
            return self.env_demo_[s]
        import pandas as pd

        if isinstance(env, pd.DataFrame):
            missing = [d for d in names if d not in env.columns]
            if missing:
                raise DataError(f"environment frame has no column(s) {missing}")
            env = env[names].to_numpy(dtype=float)
        a = np.asarray(env, dtype=float)
        if a.ndim == 1 and len(names) == 1:
            a = a[:, None]
        if a.ndim != 2 or a.shape[1] != len(names) or a.shape[0] < 2:
            raise DataError(f"environment inputs must be a (T >= 2, {len(names)}) array of {names}, got {a.shape}")
        return a

    def _parse_context(self, context):
        """(sequence index, environment values or None, closed mask) from a generate context."""
        closed = self.closed_.copy()
        if context is None:
            context = 0
        if not isinstance(context, dict):
            context = {"sequence": context}
        unknown = set(context) - {"sequence", "environment"}
        if unknown:
            raise DataError(f"unknown context keys {sorted(unknown)} (use 'sequence', 'environment')")
        s = self._sequence_index(context.get("sequence", 0))
        env = context.get("environment", "demo" if not closed.all() else None)
        if env is None:
            closed[:] = 1
            return s, None, closed
        if closed.all():
            raise DataError("this network was trained without env_dims; it has no environment-given inputs")
        return s, self._environment(env, s), closed

    def run(self, context=None) -> dict:
        """Generate one sequence step by step at the training rate and return the network's activity.

        Parameters
        ----------
        context : int or dict, optional
            ``sequence`` (int, default 0): whose learned initial state and first
            sample to start from; ``environment``: the environment-given inputs
            (``env_dims``), a (T, n_env) array or DataFrame in their units, ``"demo"``
            (default when the network has ``env_dims``: that sequence's own
            demonstrated values, the semi-closed loop of the experiment) or ``None``
            (feed back every dimension: closed loop, "mental simulation").
            An int is the same as ``{"sequence": int}``.

        Returns
        -------
        dict
            ``values`` (T, D) generated trajectory in the data's units (row 0 is the
            sequence's first sample), ``fast`` (T, n_fast) and ``slow`` (T, n_slow)
            context activations, ``sequence`` (int).

        Raises
        ------
        DataError, CodingRangeError
            Unknown sequence, malformed environment inputs, or environment values
            outside the coding range (naming the dimension and row).
        """
        self._check_fitted()
        s, env, closed = self._parse_context(context)
        T = self.lengths_[s] if env is None else env.shape[0]
        x = np.repeat(self.x0_[s][None], T, axis=0)
        if env is not None:
            x[:, ~closed.astype(bool)] = env
        z = coding.to_coded(x, self.lo_, self.hi_, self.dims_, "environment inputs")
        logX = coding.log_encode(z, self.layout_.n_reference, self.sigma)
        nodes = closed_loop_nodes([T], score=False)
        lay = self.layout_
        theta = self.theta_.copy()
        p = lay.unpack(theta)
        p["u0"][0] = p["u0"][s]  # the single chain of this run is sequence 0 of the node table
        batch = make_batch(lay, logX, nodes, closed, grad=False)
        loss(lay, theta, self.tau_, self.sigma, batch)
        zhat = coding.decode(batch.Y[1:], lay.n_reference)
        values = np.vstack([self.x0_[s][None], coding.from_coded(zhat, self.lo_, self.hi_)])
        return {"values": values, "fast": batch.C[:, :lay.n_fast].copy(), "slow": batch.C[:, lay.n_fast:].copy(),
                "sequence": s}

    def _generate(self, phase, start, goal, via, context) -> Generated:
        out = self.run(context)["values"]
        grid = np.linspace(0.0, 1.0, out.shape[0])
        return Generated(np.column_stack([np.interp(phase, grid, out[:, j]) for j in range(out.shape[1])]))

    def rate_ratio(self, context=None) -> float:
        """How much faster the fast units change than the slow ones (Fig. 12's functional hierarchy).

        Parameters
        ----------
        context : int or dict, optional
            Which sequence to generate, as for :meth:`run`.

        Returns
        -------
        float
            Mean absolute rate of change of the fast units over that of the
            slow units during the generated sequence.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        """
        r = self.run(context)
        return float(np.abs(np.diff(r["fast"], axis=0)).mean() / np.abs(np.diff(r["slow"], axis=0)).mean())

    def score(self, demos, y=None) -> float:
        """Mean NRMSE (fraction) of the generation from each learned initial state against its
        demonstration: with as many demonstrations as learned sequences, demonstration i is
        compared with :meth:`run` ``({"sequence": i, "environment": <its env_dims>})`` on its own
        length (the paper's evaluation); otherwise as :meth:`SequenceLearner.score`.

        Parameters
        ----------
        demos : Demonstrations, list of (T_i, D) arrays or long DataFrame
            Demonstrations with the learner's dimensions.
        y : None
            Ignored (scikit-learn's signature).

        Returns
        -------
        float
            The mean NRMSE, a fraction.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        DataError
            Demonstrations with other dimensions.
        """
        self._check_fitted()
        from ..sequences.base import trajectory_nrmse
        from ..sequences.demos import as_demonstrations

        d = as_demonstrations(demos, min_demos=1)
        if d.dims != self.dims_:
            raise DataError(f"score: demonstrations have dimensions {list(d.dims)}, the learner {list(self.dims_)}")
        if d.n_demos != len(self.lengths_):
            return super().score(d)
        env = ~self.closed_.astype(bool)
        errs = []
        for i, a in enumerate(d):
            context = {"sequence": i, "environment": a[:, env] if env.any() else None}
            gen = self.run(context)["values"]
            if len(gen) != len(a):   # a free-running replay has the learned length: compare on a common phase grid
                s_gen, s_a = np.linspace(0, 1, len(gen)), np.linspace(0, 1, len(a))
                gen = np.column_stack([np.interp(s_a, s_gen, gen[:, j]) for j in range(gen.shape[1])])
            errs.append(trajectory_nrmse(a, gen))
        return float(np.mean(errs))

    # ------------------------------------------------------------ persistence
    def _state(self) -> dict:
        lay = self.layout_
        return {"format": np.array(_FORMAT), "theta": self.theta_, "tau": self.tau_, "lo": self.lo_,
                "hi": self.hi_, "m": self._opt["m"], "v": self._opt["v"], "step": np.array(self.epochs_),
                "loss_curve": self.loss_curve_,
                "shape": np.array([lay.n_dims, lay.n_reference, lay.n_fast, lay.n_slow, lay.n_seq])}

    def save_weights(self, path) -> None:
        """Write weights, initial states, coding range and optimiser state to an ``.npz`` file.

        Written atomically (a temporary file in the same folder, then
        renamed); ``fit(init=path)`` resumes from it. (:meth:`save` stores
        the whole learner.)

        Parameters
        ----------
        path : str or path-like
            The ``.npz`` file.

        Raises
        ------
        NotFittedError
            Before :meth:`fit`.
        """
        self._check_fitted()
        path = os.fspath(path)
        folder = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(suffix=".npz", dir=folder)
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, **self._state())
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise


def _load_state(init) -> dict:
    if isinstance(init, MTRNN):
        init._check_fitted()
        return init._state()
    if isinstance(init, dict):
        state = init
        where = "init"
    else:
        where = os.fspath(init)
        try:
            with np.load(where, allow_pickle=False) as f:
                state = {k: f[k] for k in f.files}
        except (OSError, ValueError) as e:
            raise FileFormatError(where, None, f"not an MTRNN weight file ({e})") from None
    missing = [k for k in ("theta", "lo", "hi", "m", "v", "step", "loss_curve", "shape") if k not in state]
    if missing:
        raise FileFormatError(where, None, f"MTRNN weights lack {missing}")
    return state


#: the settings of the ``mtrnn`` row of ``fgkin-bench --suite sequences`` (on the Dimitri gestures and the
#: figure eight): the paper's network with the neck angles environment-given (where the data have them),
#: trained with Adam in float32, with weight decay 0.5 (of 0.3, 0.5, 0.7 and 1.0 the one that meets both the
#: NRMSE bar and the fast/slow rate-ratio bar on the nine gestures: benchmarks/train_mtrnn.py --weight-decay)
BENCHMARK_PARAMS = {"env_dims": ("pan", "tilt"), "missing_env_dims": "ignore", "optimizer": "adam",
                    "learning_rate": 2e-3, "n_epochs": 12000, "weight_decay": 0.5, "dtype": "float32"}


def mtrnn_benchmark(**params) -> MTRNN:
    """An :class:`MTRNN` with the benchmark's settings.

    Parameters
    ----------
    **params
        Constructor parameters overriding :data:`BENCHMARK_PARAMS`.

    Returns
    -------
    MTRNN
        Unfitted.
    """
    return MTRNN(**{**BENCHMARK_PARAMS, **params})
