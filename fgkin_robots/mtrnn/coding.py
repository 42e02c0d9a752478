"""Softmax coding of real values over evenly spaced reference points (Eqs. 3-5 of Tatsch et al.).

Every real dimension ``i`` with range ``[lo_i, hi_i]`` is mapped linearly onto
the coded coordinate ``z`` in ``[-1, 1]``; its ``K`` (11) reference points sit at
``k_j = -1 + 2 j / (K - 1)`` (Eq. 4 in coded coordinates) and a value becomes

    y_j = exp(-(k_j - z)^2 / sigma) / sum_m exp(-(k_m - z)^2 / sigma)        (Eq. 3)

and is decoded back by the expectation ``z = sum_j y_j k_j`` (Eq. 5).

**sigma divides the squared distance, not the squared sigma**, as Eq. 3 is
written: sigma = 0.05 is a variance-like width in coded units (a Gaussian of
standard deviation sqrt(0.05 / 2) = 0.16, about 0.8 of the 0.2 spacing between
reference points). Why: read as ``d^2 / sigma^2`` the code would be almost
one-hot (the neighbour of the nearest point would get weight exp(-16) at the
spacing 0.2), Eq. 5 could then only interpolate between two points and the
round trip encode -> decode would be a staircase with errors of several percent
of the range; with ``d^2 / sigma`` a value excites about three reference points
and decoding reproduces an interior value to about 1e-4 of the range. The
remaining error is at the ends, where the bump is cut off and the expectation
is pulled inwards: :func:`coding_range` therefore widens the data range by a
``margin`` (default 10% each side), which keeps the round-trip error of every
data value below 1% of its range (see ``tests/test_mtrnn.py``).

Everything is also available in log space (:func:`log_encode`), so that the
loss never takes the logarithm of a probability that may have underflowed.
"""

from __future__ import annotations

import numpy as np

from fgkin import DataError

__all__ = ["N_REFERENCE", "SIGMA", "reference_points", "coding_range", "to_coded", "from_coded", "log_encode",
           "encode", "decode", "CodingRangeError"]

N_REFERENCE = 11
SIGMA = 0.05


class CodingRangeError(DataError):
    """A value lies outside the range its softmax code was built for."""


def reference_points(n_reference: int = N_REFERENCE) -> np.ndarray:
    """The reference points ``k_j`` in coded coordinates (Eq. 4).

    Parameters
    ----------
    n_reference : int
        Reference points (softmax units) per dimension.

    Returns
    -------
    ndarray of shape (n_reference,)
        ``linspace(-1, 1, n_reference)``.
    """
    if int(n_reference) != n_reference or n_reference < 2:
        raise DataError(f"n_reference must be an integer >= 2, got {n_reference!r}")
    return np.linspace(-1.0, 1.0, int(n_reference))


def coding_range(x, margin: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension coding range of data.

    The data range widened by ``margin`` times its width on each side (a
    constant dimension gets a width of 1 in its own units).

    Parameters
    ----------
    x : array_like of shape (T, D)
        The data, in its units.
    margin : float
        Widening on each side, as a fraction of the range.

    Returns
    -------
    lo, hi : ndarray of shape (D,)
        The range of each dimension."""
    x = np.asarray(x, dtype=float)
    if not 0.0 <= margin < 10:
        raise DataError(f"margin must be a fraction >= 0, got {margin!r}")
    lo, hi = x.min(axis=0), x.max(axis=0)
    w = np.where(hi > lo, hi - lo, 1.0)
    return lo - margin * w, hi + margin * w


def _check(x, lo, hi, dims, what):
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != lo.shape[0]:
        raise DataError(f"{what}: expected a (T, {lo.shape[0]}) array, got shape {x.shape}")
    bad = ~np.isfinite(x)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        name = dims[c] if dims is not None else f"dimension {c}"
        raise DataError(f"{what}: {name!r} row {r} is {x[r, c]} (NaN or infinite)")
    tol = 1e-9 * (hi - lo)
    out = (x < lo - tol) | (x > hi + tol)
    if out.any():
        r, c = np.argwhere(out)[0]
        name = dims[c] if dims is not None else f"dimension {c}"
        raise CodingRangeError(f"{what}: {name!r} row {r} is {x[r, c]:.6g}, outside its coding range "
                               f"[{lo[c]:.6g}, {hi[c]:.6g}]")
    return x


def to_coded(x, lo, hi, dims=None, what="values") -> np.ndarray:
    """Values in their units to the coded coordinate z in [-1, 1].

    Parameters
    ----------
    x : array_like of shape (T, D)
        Values.
    lo, hi : array_like of shape (D,)
        The coding range (:func:`coding_range`).
    dims : sequence of str, optional
        Dimension names for error messages.
    what : str
        How to call the values in error messages.

    Returns
    -------
    ndarray of shape (T, D)
        ``2 (x - lo) / (hi - lo) - 1``.

    Raises
    ------
    DataError
        Wrong shape or a NaN/infinite value (naming dimension and row).
    CodingRangeError
        A value outside ``[lo, hi]`` (naming dimension, row and range).
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    x = _check(x, lo, hi, dims, what)
    return np.clip(2.0 * (x - lo) / (hi - lo) - 1.0, -1.0, 1.0)


def from_coded(z, lo, hi) -> np.ndarray:
    """Coded coordinates back to the values' units.

    Parameters
    ----------
    z : array_like of shape (T, D)
        Coded values in [-1, 1].
    lo, hi : array_like of shape (D,)
        The coding range.

    Returns
    -------
    ndarray of shape (T, D)
        Values in their units.
    """
    return np.asarray(lo, float) + (np.asarray(z, float) + 1.0) * 0.5 * (np.asarray(hi, float) - np.asarray(lo, float))


def log_encode(z, n_reference: int = N_REFERENCE, sigma: float = SIGMA) -> np.ndarray:
    """Log of the softmax code (Eq. 3) of coded values.

    Computed as a log-softmax, so no probability is ever rounded to 0 before
    its logarithm is taken.

    Parameters
    ----------
    z : array_like of shape (T, D)
        Coded values in [-1, 1].
    n_reference : int
        Reference points (softmax units) per dimension.
    sigma : float
        Width of the softmax (coded units).

    Returns
    -------
    ndarray of shape (T, D * n_reference)
        Dimension-major (the units of dimension 0 first)."""
    k = reference_points(n_reference)
    z = np.asarray(z, dtype=float)
    a = -((k[None, None, :] - z[:, :, None]) ** 2) / sigma
    a -= a.max(axis=2, keepdims=True)
    a -= np.log(np.exp(a).sum(axis=2, keepdims=True))
    return a.reshape(z.shape[0], -1)


def encode(z, n_reference: int = N_REFERENCE, sigma: float = SIGMA) -> np.ndarray:
    """Softmax code (Eq. 3) of coded values.

    Parameters
    ----------
    z : array_like of shape (T, D)
        Coded values in [-1, 1].
    n_reference : int
        Reference points (softmax units) per dimension.
    sigma : float
        Width of the softmax (coded units).

    Returns
    -------
    ndarray of shape (T, D * n_reference)
        Each dimension's units sum to 1.

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots.mtrnn.coding import decode, encode
    >>> z = np.array([[-0.5, 0.2]])
    >>> bool(np.allclose(decode(encode(z)), z, atol=1e-3))
    True
    """
    return np.exp(log_encode(z, n_reference, sigma))


def decode(y, n_reference: int = N_REFERENCE) -> np.ndarray:
    """Expectation over the reference points (Eq. 5).

    Parameters
    ----------
    y : array_like of shape (T, D * n_reference)
        Codes (each dimension's units summing to 1).
    n_reference : int
        Reference points (softmax units) per dimension.

    Returns
    -------
    ndarray of shape (T, D)
        Coded values.
    """
    y = np.asarray(y, dtype=float)
    k = reference_points(n_reference)
    return y.reshape(y.shape[0], -1, n_reference) @ k
