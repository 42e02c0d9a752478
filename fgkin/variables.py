"""Discrete and population-coded variables."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._numba import use_parallel
from ._typing import ArrayLike
from .encoding import _sparse_window_code_serial, sparse_window_code
from .errors import DataError, ModelError

__all__ = ["Variable", "PopulationCode"]


def _check_name(name) -> str:
    if not isinstance(name, str) or not name:
        raise ModelError(f"variable name must be a non-empty string, got {name!r}")
    return name


def _integer(value, what):
    """``value`` as an int if it is an integral number (not a bool, NaN or infinity), else a ModelError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ModelError(f"{what} must be an integer, got {value!r}")
    if isinstance(value, (float, np.floating)) and not (np.isfinite(value) and float(value).is_integer()):
        raise ModelError(f"{what} must be an integer, got {value!r}")
    return int(value)


def _real(value, what):
    """``value`` as a finite float, else a ModelError."""
    if isinstance(value, (bool, np.bool_)):
        raise ModelError(f"{what} must be a finite number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"{what} must be a finite number, got {value!r}") from None
    if not np.isfinite(v):
        raise ModelError(f"{what} must be a finite number, got {value!r}")
    return v


class Variable:
    """A discrete random variable.

    Parameters
    ----------
    name : str
        Unique name of the variable in its graph.
    cardinality : int
        Number of states, at least 1.
    labels : sequence of str, optional
        One distinct label per state.

    Raises
    ------
    ModelError
        The name is not a non-empty string, the cardinality is not a positive
        integer (NaN, infinity, None, a bool or a fraction), or the labels are
        not one distinct string per state.

    Examples
    --------
    >>> v = Variable("rain", 2, ["no", "yes"])
    >>> v.state_index("yes"), v.labels
    (1, ['no', 'yes'])
    """

    def __init__(self, name: str, cardinality: int, labels: Sequence[str] | None = None):
        self.name = _check_name(name)
        try:
            card = _integer(cardinality, "cardinality")
        except ModelError:
            card = 0
        if card < 1:
            raise ModelError(f"variable {name!r}: cardinality must be a positive integer, got {cardinality!r}")
        self.cardinality = card
        if labels is not None:
            if isinstance(labels, (str, bytes)):
                raise ModelError(f"variable {name!r}: labels must be a sequence of strings, not one string")
            try:
                labels = [str(s) for s in labels]
            except TypeError:
                raise ModelError(f"variable {name!r}: labels must be a sequence of strings") from None
            if len(labels) != self.cardinality:
                raise ModelError(
                    f"variable {name!r}: {len(labels)} labels given for "
                    f"{self.cardinality} states"
                )
            if len(set(labels)) != len(labels):
                dup = next(x for x in labels if labels.count(x) > 1)
                raise ModelError(f"variable {name!r}: label {dup!r} is given to two states")
        self.labels = labels

    def __repr__(self) -> str:
        return f"Variable({self.name!r}, {self.cardinality})"

    def state_index(self, state: int | str) -> int:
        """Index of a state given as an integer or a label.

        Parameters
        ----------
        state : int or str
            A state index in ``0..K-1`` or one of the variable's labels.

        Returns
        -------
        int
            The state index.

        Raises
        ------
        ModelError
            A label the variable does not have (or any string when it has no
            labels), or a value that is not an integer in ``0..K-1``.
        """
        if isinstance(state, str):
            if self.labels is None:
                raise ModelError(f"variable {self.name!r} has no state labels, so state {state!r} means nothing "
                                 f"(give a state index 0..{self.cardinality - 1})")
            try:
                return self.labels.index(state)
            except ValueError:
                raise ModelError(f"variable {self.name!r} has no state labelled {state!r}") from None
        try:
            i = _integer(state, f"variable {self.name!r}: state")
        except ModelError:
            raise ModelError(f"variable {self.name!r}: state {state!r} is not a state index "
                             f"0..{self.cardinality - 1}" + (" or a label" if self.labels else "")) from None
        if not 0 <= i < self.cardinality:
            raise ModelError(
                f"variable {self.name!r}: state {state!r} is not in 0..{self.cardinality - 1}"
            )
        return i


DECODERS = ("peak", "local", "mean", "argmax")
MAX_NEURONS = 2**26
"""Most neurons a population code may have (each neuron's centre and width are stored)."""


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
        Relative activation in [0, 1] below which a neuron is treated as
        silent (0: no neuron is silent).
    clip : bool
        If False (default) encoding a value outside ``[low, high]`` raises
        :class:`DataError`; if True such values are clipped to the range.

    Raises
    ------
    ModelError
        A name, number of neurons, range, tail, width factor, centres or
        widths that are not valid (non-finite, out of range, wrong type).

    Examples
    --------
    >>> code = PopulationCode("x", 0.0, 1.0, 5)      # 5 neurons on [0, 1]
    >>> p = code.encode([0.3])
    >>> p.round(3)
    array([[0.202, 0.407, 0.301, 0.082, 0.008]])
    >>> code.decode(p).round(3)
    array([0.3])
    """

    def __init__(
        self,
        name: str,
        low: float,
        high: float,
        n_neurons: int,
        centres: ArrayLike | None = None,
        widths: ArrayLike | float | None = None,
        *,
        width_factor: float = 1.0,
        tail: float = 1e-4,
        clip: bool = False,
    ):
        super().__init__(name, n_neurons)
        if self.cardinality < 2:
            raise ModelError(f"population code {name!r} needs at least 2 neurons, got {n_neurons}")
        if self.cardinality > MAX_NEURONS:
            raise ModelError(f"population code {name!r}: {n_neurons} neurons is more than {MAX_NEURONS:,}")
        low = _real(low, f"population code {name!r}: low")
        high = _real(high, f"population code {name!r}: high")
        if not low < high:
            raise ModelError(f"population code {name!r}: need finite low < high, got [{low}, {high}]")
        self.low, self.high = low, high
        tail = _real(tail, f"population code {name!r}: tail")
        if not 0 <= tail <= 1:
            raise ModelError(f"population code {name!r}: tail must be in [0, 1] (a fraction of the peak "
                             f"response below which a neuron is silent), got {tail}")
        self.tail = tail
        self.clip = bool(clip)
        self.width_factor = _real(width_factor, f"population code {name!r}: width_factor")
        if self.width_factor <= 0:
            raise ModelError(f"population code {name!r}: width_factor must be positive, got {width_factor}")
        self.set_tuning(centres, widths)

    def set_tuning(self, centres: ArrayLike | None = None, widths: ArrayLike | float | None = None) -> PopulationCode:
        """Set the tuning-curve centres and widths.

        Parameters
        ----------
        centres : array_like of shape (K,), optional
            Strictly increasing centres, in the code's units (default: K
            evenly spaced over ``[low, high]``).
        widths : float or array_like of shape (K,), optional
            Standard deviations of the Gaussian tuning curves, in the code's
            units (default: ``width_factor`` times the mean gap to the
            neighbouring centres).

        Returns
        -------
        PopulationCode
            This code (changed in place).

        Raises
        ------
        ModelError
            Centres not finite, not K of them or not increasing; widths not
            positive.
        """
        K = self.cardinality
        if centres is None:
            centres = np.linspace(self.low, self.high, K)
        try:
            centres = np.asarray(centres, dtype=float)
        except (TypeError, ValueError):
            raise ModelError(f"population code {self.name!r}: centres must be {K} finite values") from None
        if centres.shape != (K,) or not np.all(np.isfinite(centres)):
            raise ModelError(f"population code {self.name!r}: centres must be {K} finite values")
        if np.any(np.diff(centres) <= 0):
            raise ModelError(f"population code {self.name!r}: centres must be strictly increasing")
        if widths is None:
            gaps = np.diff(centres)
            left = np.concatenate([gaps[:1], gaps])
            right = np.concatenate([gaps, gaps[-1:]])
            widths = 0.5 * (left + right) * self.width_factor
        try:
            widths = np.broadcast_to(np.asarray(widths, dtype=float), (K,)).copy()
        except (TypeError, ValueError):
            raise ModelError(f"population code {self.name!r}: widths must be a positive number or {K} of them") \
                from None
        if not np.all(np.isfinite(widths)) or np.any(widths <= 0):
            raise ModelError(f"population code {self.name!r}: widths must be positive")
        self.centres = centres
        self.widths = widths
        return self

    def __repr__(self) -> str:
        return (f"PopulationCode({self.name!r}, {self.low}, {self.high}, "
                f"n_neurons={self.cardinality})")

    def check_values(self, values: ArrayLike, what: str | None = None) -> np.ndarray:
        """Validate values to encode.

        Parameters
        ----------
        values : array_like
            Values in the code's units.
        what : str, optional
            How to name them in an error message (default: the code).

        Returns
        -------
        ndarray of float
            The values (of the input's shape), clipped into ``[low, high]``
            (by at most rounding error unless ``clip``).

        Raises
        ------
        DataError
            A value that is not a number, NaN or infinite, or outside the
            range when the code does not clip (the message gives its row).
        """
        label = what or f"population code {self.name!r}"
        try:
            x = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            raise DataError(f"{label}: values must be numbers") from None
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

    def responses(self, values: ArrayLike) -> np.ndarray:
        """Raw tuning-curve responses.

        Parameters
        ----------
        values : array_like of shape (N,)
            Values in the code's units.

        Returns
        -------
        ndarray of shape (N, K)
            Gaussian responses, 1 at a neuron's centre (not normalised).

        Raises
        ------
        DataError
            Invalid values (see :meth:`check_values`).
        """
        x = self.check_values(values).reshape(-1, 1)
        z = (x - self.centres[None, :]) / self.widths[None, :]
        return np.exp(-0.5 * z * z)

    def encode(self, values: ArrayLike) -> np.ndarray:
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

    def encode_sparse(self, values: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sparse activation patterns.

        Equal to :meth:`encode`, but only the neurons near each value are
        evaluated.

        Parameters
        ----------
        values : array_like of shape (N,)
            Values in the code's units.

        Returns
        -------
        idx : ndarray of int64, shape (N, W)
            Row n holds its ``nnz[n]`` active neurons first.
        val : ndarray of float64, shape (N, W)
            Their normalised activations (each row sums to 1).
        nnz : ndarray of int64, shape (N,)
            Number of active neurons per row.

        Raises
        ------
        DataError
            Invalid values (see :meth:`check_values`).
        """
        x = self.check_values(values).reshape(-1)
        K = self.cardinality
        if self.tail > 0:
            reach = np.sqrt(2.0 * np.log(1.0 / self.tail)) * self.widths.max()
            h = int(min(K, np.ceil(reach / np.diff(self.centres).min()) + 1))
        else:
            h = K  # no tail cut: every neuron is active
        kernel = sparse_window_code if use_parallel(x.size * (2 * h + 1)) else _sparse_window_code_serial
        return kernel(np.ascontiguousarray(x, dtype=np.float64), self.centres, self.widths, self.tail, h)

    def decode(self, probabilities: ArrayLike, method: str = "peak", window: int | None = None) -> np.ndarray:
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

        Raises
        ------
        ModelError
            An unknown ``method`` or a negative ``window``.
        DataError
            Beliefs of the wrong shape, negative, non-finite, or a row summing to zero.
        """
        if not isinstance(method, str) or method not in DECODERS:
            raise ModelError(f"population code {self.name!r}: decode method must be one of {DECODERS}, "
                             f"got {method!r}")
        if window is not None:
            window = _integer(window, "decode window")
            if window < 0:
                raise ModelError(f"decode window must be >= 0, got {window}")
        try:
            p = np.asarray(probabilities, dtype=float)
        except (TypeError, ValueError):
            raise DataError(f"population code {self.name!r}: beliefs must be numbers") from None
        single = p.ndim == 1
        if p.ndim not in (1, 2):
            raise DataError(f"population code {self.name!r}: beliefs must have shape (K,) or (N, K), got {p.shape}")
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
        else:  # "local" or "peak"
            w = 2 if window is None else min(int(window), K)
            peak = np.argmax(p, axis=1)
            idx = peak[:, None] + np.arange(-w, w + 1)[None, :]
            valid = (idx >= 0) & (idx < K)
            idx = np.clip(idx, 0, K - 1)
            pw = np.take_along_axis(p, idx, axis=1) * valid
            out = (pw * self.centres[idx]).sum(axis=1) / pw.sum(axis=1)
            if method == "peak":
                out = self._parabolic_peak(p, peak, out)
        return float(out[0]) if single else out
