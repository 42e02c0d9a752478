"""Discrete and population-coded variables."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .encoding import sparse_window_code
from .errors import DataError, ModelError

__all__ = ["Variable", "PopulationCode"]


def _check_name(name) -> str:
    if not isinstance(name, str) or not name:
        raise ModelError(f"variable name must be a non-empty string, got {name!r}")
    return name


class Variable:
    """A discrete random variable.

    Parameters
    ----------
    name : str
        Unique name of the variable in its graph.
    cardinality : int
        Number of states, at least 1.
    labels : sequence of str, optional
        One label per state.
    """

    def __init__(self, name: str, cardinality: int, labels: Sequence[str] | None = None):
        self.name = _check_name(name)
        if int(cardinality) != cardinality or cardinality < 1:
            raise ModelError(
                f"variable {name!r}: cardinality must be a positive integer, got {cardinality!r}"
            )
        self.cardinality = int(cardinality)
        if labels is not None:
            labels = [str(s) for s in labels]
            if len(labels) != self.cardinality:
                raise ModelError(
                    f"variable {name!r}: {len(labels)} labels given for "
                    f"{self.cardinality} states"
                )
        self.labels = labels

    def __repr__(self) -> str:
        return f"Variable({self.name!r}, {self.cardinality})"

    def state_index(self, state) -> int:
        """Index of a state given as an integer or a label."""
        if self.labels is not None and isinstance(state, str):
            try:
                return self.labels.index(state)
            except ValueError:
                raise ModelError(f"variable {self.name!r} has no state labelled {state!r}") from None
        i = int(state)
        if i != state or not 0 <= i < self.cardinality:
            raise ModelError(
                f"variable {self.name!r}: state {state!r} is not in 0..{self.cardinality - 1}"
            )
        return i


DECODERS = ("peak", "local", "mean", "argmax")


class PopulationCode(Variable):
    """A continuous quantity on ``[low, high]`` coded by K Gaussian tuning curves.

    Neuron ``k`` responds to a value ``x`` with ``exp(-(x - c_k)**2 / (2 s_k**2))``;
    the activation pattern of a value is these responses normalised to sum 1,
    with responses below ``tail`` times the peak set to zero so that codes are
    sparse (about 7 active neurons at the default width).

    Parameters
    ----------
    name : str
        Variable name.
    low, high : float
        Range of the coded quantity (in its own units), ``low < high``.
    n_neurons : int
        Number of neurons K (the variable's cardinality), at least 2.
    centres : array_like of shape (K,), optional
        Preferred values of the neurons, strictly increasing. Uniform over
        ``[low, high]`` by default.
    widths : array_like of shape (K,) or float, optional
        Standard deviations of the tuning curves. By default each width is the
        mean distance to the neighbouring centres (times ``width_factor``).
    width_factor : float
        Scale of the default widths.
    tail : float
        Relative activation below which a neuron is treated as silent.
    clip : bool
        If False (default) encoding a value outside ``[low, high]`` raises
        :class:`DataError`; if True such values are clipped to the range.
    """

    def __init__(
        self,
        name: str,
        low: float,
        high: float,
        n_neurons: int,
        centres=None,
        widths=None,
        *,
        width_factor: float = 1.0,
        tail: float = 1e-4,
        clip: bool = False,
    ):
        super().__init__(name, n_neurons)
        if n_neurons < 2:
            raise ModelError(f"population code {name!r} needs at least 2 neurons, got {n_neurons}")
        low, high = float(low), float(high)
        if not (np.isfinite(low) and np.isfinite(high) and low < high):
            raise ModelError(f"population code {name!r}: need finite low < high, got [{low}, {high}]")
        self.low, self.high = low, high
        self.tail = float(tail)
        self.clip = bool(clip)
        self.width_factor = float(width_factor)
        self.set_tuning(centres, widths)

    def set_tuning(self, centres=None, widths=None) -> PopulationCode:
        """Set the tuning-curve centres and widths (both shape (K,)); defaults as in the constructor."""
        K = self.cardinality
        if centres is None:
            centres = np.linspace(self.low, self.high, K)
        centres = np.asarray(centres, dtype=float)
        if centres.shape != (K,) or not np.all(np.isfinite(centres)):
            raise ModelError(f"population code {self.name!r}: centres must be {K} finite values")
        if np.any(np.diff(centres) <= 0):
            raise ModelError(f"population code {self.name!r}: centres must be strictly increasing")
        if widths is None:
            gaps = np.diff(centres)
            left = np.concatenate([gaps[:1], gaps])
            right = np.concatenate([gaps, gaps[-1:]])
            widths = 0.5 * (left + right) * self.width_factor
        widths = np.broadcast_to(np.asarray(widths, dtype=float), (K,)).copy()
        if not np.all(np.isfinite(widths)) or np.any(widths <= 0):
            raise ModelError(f"population code {self.name!r}: widths must be positive")
        self.centres = centres
        self.widths = widths
        return self

    def __repr__(self) -> str:
        return (f"PopulationCode({self.name!r}, {self.low}, {self.high}, "
                f"n_neurons={self.cardinality})")

    def check_values(self, values, what: str | None = None) -> np.ndarray:
        """Validate values (finite, within range unless ``clip``); return a float array."""
        x = np.asarray(values, dtype=float)
        label = what or f"population code {self.name!r}"
        bad = ~np.isfinite(x)
        if bad.any():
            i = int(np.flatnonzero(bad.ravel())[0])
            raise DataError(f"{label}: value at row {i} is {x.ravel()[i]} (NaN or infinite)")
        span = self.high - self.low
        out = (x < self.low - 1e-12 * span) | (x > self.high + 1e-12 * span)
        if out.any():
            if self.clip:
                return np.clip(x, self.low, self.high)
            i = int(np.flatnonzero(out.ravel())[0])
            raise DataError(
                f"{label}: value {x.ravel()[i]} at row {i} is outside the range "
                f"[{self.low}, {self.high}] (pass clip=True to clip)"
            )
        return np.clip(x, self.low, self.high)

    def responses(self, values) -> np.ndarray:
        """Raw tuning-curve responses, shape (N, K), peak 1 at a centre."""
        x = self.check_values(values).reshape(-1, 1)
        z = (x - self.centres[None, :]) / self.widths[None, :]
        return np.exp(-0.5 * z * z)

    def encode(self, values) -> np.ndarray:
        """Activation patterns of N values.

        Parameters
        ----------
        values : array_like of shape (N,)
            Values in the code's units.

        Returns
        -------
        ndarray of shape (N, K)
            Non-negative rows summing to 1, with negligible tails set to 0.
        """
        r = self.responses(values)
        r[r < self.tail * r.max(axis=1, keepdims=True)] = 0.0
        return r / r.sum(axis=1, keepdims=True)

    def _parabolic_peak(self, p, peak, fallback):
        K = self.cardinality
        k = np.clip(peak, 1, K - 2)
        r = np.arange(p.shape[0])
        x0, x1, x2 = self.centres[k - 1], self.centres[k], self.centres[k + 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            y0, y1, y2 = np.log(p[r, k - 1]), np.log(p[r, k]), np.log(p[r, k + 1])
            den = (x0 - x1) * (x0 - x2) * (x1 - x2)
            a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
            b = (x2**2 * (y0 - y1) + x1**2 * (y2 - y0) + x0**2 * (y1 - y2)) / den
            xv = -b / (2 * a)
        ok = np.isfinite(xv) & (a < 0)
        return np.where(ok, np.clip(np.where(ok, xv, 0.0), x0, x2), fallback)

    def encode_sparse(self, values):
        """Sparse activation patterns: (idx (N, W), val (N, W), nnz (N,)).

        Row n holds its ``nnz[n]`` active neurons first (``idx``) with their
        normalised activations (``val``); equal to :meth:`encode` but only the
        neurons near each value are evaluated.
        """
        x = self.check_values(values).reshape(-1)
        reach = np.sqrt(2.0 * np.log(1.0 / self.tail)) * self.widths.max()
        h = int(np.ceil(reach / np.diff(self.centres).min())) + 1
        return sparse_window_code(np.ascontiguousarray(x, dtype=np.float64), self.centres, self.widths,
                                  self.tail, h)

    def decode(self, probabilities, method: str = "peak", window: int | None = None) -> np.ndarray:
        """Turn beliefs over the neurons back into values.

        Parameters
        ----------
        probabilities : array_like of shape (N, K) or (K,)
            Beliefs (need not be normalised).
        method : {"peak", "local", "mean", "argmax"}
            ``"peak"`` (default): the vertex of the parabola through the log
            beliefs of the most probable neuron and its two neighbours. For a
            Gaussian code this inverts :meth:`encode` exactly (the log of a
            Gaussian is a parabola), it resolves values between centres, and
            being local it is not pulled by a second mode or by the edges of
            the range; where the three log beliefs are not concave (or one is
            zero) it falls back to ``"local"``.
            ``"local"``: belief-weighted mean of the centres within ``window``
            neurons of the most probable one. ``"mean"``: posterior mean of
            the centres (pulled towards the middle by spread or a second mode).
            ``"argmax"``: centre of the most probable neuron.
        window : int, optional
            Half-width of the ``"local"`` window in neurons (default 2, about
            the number of neurons a value activates on each side).

        Returns
        -------
        ndarray of shape (N,) (or a float for a single (K,) input)
        """
        p = np.asarray(probabilities, dtype=float)
        single = p.ndim == 1
        p = np.atleast_2d(p)
        K = self.cardinality
        if p.shape[1] != K:
            raise DataError(f"population code {self.name!r}: beliefs have {p.shape[1]} columns, expected {K}")
        if not np.all(np.isfinite(p)) or np.any(p < 0):
            raise DataError(f"population code {self.name!r}: beliefs must be finite and non-negative")
        s = p.sum(axis=1)
        if np.any(s <= 0):
            row = int(np.flatnonzero(s <= 0)[0])
            raise DataError(f"population code {self.name!r}: a belief row sums to zero (row {row})")
        p = p / s[:, None]
        if method == "mean":
            out = p @ self.centres
        elif method == "argmax":
            out = self.centres[np.argmax(p, axis=1)]
        elif method in ("local", "peak"):
            w = 2 if window is None else int(window)
            peak = np.argmax(p, axis=1)
            idx = peak[:, None] + np.arange(-w, w + 1)[None, :]
            valid = (idx >= 0) & (idx < K)
            idx = np.clip(idx, 0, K - 1)
            pw = np.take_along_axis(p, idx, axis=1) * valid
            out = (pw * self.centres[idx]).sum(axis=1) / pw.sum(axis=1)
            if method == "peak":
                out = self._parabolic_peak(p, peak, out)
        else:
            raise ValueError(f"decode method must be one of {DECODERS}, got {method!r}")
        return float(out[0]) if single else out
