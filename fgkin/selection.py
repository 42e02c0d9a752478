"""Choosing a population code: the number of neurons by BIC, tuning curves by a SOM."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from ._typing import ArrayLike
from .errors import DataError, ModelError
from .variables import PopulationCode, _integer, _real

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.axes import Axes

__all__ = ["bic_n_neurons", "plot_bic", "fit_som", "n_params"]


def n_params(n_neurons: int, dim: int = 1) -> float:
    """The paper's parameter count rho(Nn) = (Nn - 1) + Nn (D + D (D + 1) / 2).

    Mixture weights, means and covariances of Nn Gaussians in D dimensions.

    Parameters
    ----------
    n_neurons : int
        Nn, the number of neurons (mixture components).
    dim : int
        D, the dimension.

    Returns
    -------
    float
        rho(Nn).

    Examples
    --------
    >>> from fgkin.selection import n_params
    >>> n_params(10)
    29.0"""
    return (n_neurons - 1) + n_neurons * (dim + 0.5 * dim * (dim + 1))


def _check(values, name):
    try:
        x = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise DataError(f"{name}: values must be numbers") from None
    bad = ~np.isfinite(x)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataError(f"{name}: value at row {i} is {x[i]} (NaN or infinite)")
    if x.size < 2:
        raise DataError(f"{name}: need at least 2 values, got {x.size}")
    return x


def code_log_likelihood(code: PopulationCode, values: ArrayLike) -> float:
    """Log-likelihood of data under a population code read as a Gaussian mixture.

    Component k is neuron k's tuning curve as a normal density (mean = centre,
    sd = width); its weight is the neuron's share of the soft counts of the
    data (the MLE of a one-variable factor), so L measures how well K neurons
    with their learned prior describe the data's distribution.

    Parameters
    ----------
    code : PopulationCode
        The code.
    values : array_like of shape (N,)
        Samples, in the code's units (at least 2, finite).

    Returns
    -------
    float
        L, the natural-log likelihood of the samples.

    Raises
    ------
    DataError
        Fewer than 2 values, or values that are not finite numbers or lie
        outside the code's range.
    """
    x = code.check_values(values)
    a = code.encode(x)
    pi = a.mean(axis=0) + 1e-300
    z = (x[:, None] - code.centres[None]) / code.widths[None]
    logpdf = -0.5 * z * z - np.log(code.widths[None] * np.sqrt(2 * np.pi))
    m = logpdf.max(axis=1, keepdims=True)
    return float(np.sum(m[:, 0] + np.log(np.exp(logpdf - m) @ pi)))


def bic_n_neurons(values: ArrayLike, candidates: Sequence[int], low: float, high: float, *, name: str = "x",
                  **code_kw) -> tuple[int, pd.DataFrame]:
    """Score numbers of neurons with the paper's BIC and pick the minimum.

    B = -L + rho(Nn) / 2 * log(Np), with L from :func:`code_log_likelihood`
    (the data under the code read as a Gaussian mixture), rho from
    :func:`n_params` with D = 1 and Np the number of samples.

    Parameters
    ----------
    values : array_like of shape (N,)
        Samples, in the code's units (at least 2, finite).
    candidates : sequence of int
        Numbers of neurons to score.
    low, high : float
        Range of the codes, in the values' units.
    name : str
        Name of the codes built.
    **code_kw
        Further keywords of :class:`~fgkin.PopulationCode` (``width_factor``, ...).

    Returns
    -------
    best : int
        The number of neurons with the smallest B.
    table : pandas.DataFrame
        Columns ``n_neurons, log_likelihood, n_params, bic``, one row per candidate.

    Examples
    --------
    >>> import numpy as np, fgkin
    >>> x = np.random.default_rng(0).uniform(0.0, 1.0, 200)
    >>> best, table = fgkin.bic_n_neurons(x, [3, 5, 9], 0.0, 1.0)
    >>> list(table.columns)
    ['n_neurons', 'log_likelihood', 'n_params', 'bic']
    >>> best == int(table.loc[table.bic.idxmin(), "n_neurons"])
    True
    """
    import pandas as pd

    x = _check(values, name)
    try:
        cands = [_integer(k, "a candidate number of neurons") for k in candidates]
    except TypeError:
        raise ModelError("candidates must be a sequence of integers") from None
    if not cands:
        raise ModelError("bic_n_neurons needs at least one candidate number of neurons")
    rows = []
    for k in cands:
        code = PopulationCode(name, low, high, int(k), **code_kw)
        L = code_log_likelihood(code, x)
        p = n_params(int(k), 1)
        rows.append((int(k), L, p, -L + 0.5 * p * np.log(x.size)))
    table = pd.DataFrame(rows, columns=["n_neurons", "log_likelihood", "n_params", "bic"])
    return int(table.loc[table.bic.idxmin(), "n_neurons"]), table


def plot_bic(table: pd.DataFrame, ax: Axes | None = None) -> Axes:
    """Plot a BIC table from :func:`bic_n_neurons`, marking the minimum.

    Parameters
    ----------
    table : pandas.DataFrame
        The table :func:`bic_n_neurons` returns.
    ax : matplotlib.axes.Axes, optional
        Where to draw (default: the current axes).

    Returns
    -------
    matplotlib.axes.Axes
        The axes, with labelled axes and a legend.

    Examples
    --------
    >>> import matplotlib.pyplot as plt, numpy as np, fgkin
    >>> x = np.random.default_rng(0).uniform(0.0, 1.0, 200)
    >>> _, table = fgkin.bic_n_neurons(x, [3, 5, 9], 0.0, 1.0)
    >>> fig, ax = plt.subplots()
    >>> ax = fgkin.plot_bic(table, ax)
    >>> ax.get_xlabel(), ax.get_ylabel()
    ('number of neurons', 'BIC')
    >>> plt.close(fig)
    """
    import matplotlib.pyplot as plt

    ax = ax or plt.gca()
    ax.plot(table.n_neurons, table.bic, "o-")
    best = table.loc[table.bic.idxmin()]
    ax.plot([best.n_neurons], [best.bic], "r*", ms=14, label=f"minimum: {int(best.n_neurons)} neurons")
    ax.set_xlabel("number of neurons")
    ax.set_ylabel("BIC")
    ax.legend()
    return ax


def fit_som(code: PopulationCode, values: ArrayLike, *, n_epochs: int = 100, sigma0: float | None = None,
            sigma_end: float = 0.1, seed: int = 0) -> PopulationCode:
    """Fit tuning-curve centres to the data with a one-dimensional batch SOM.

    Each epoch assigns every sample to its nearest centre and moves each
    centre to the neighbourhood-weighted mean of the samples (a Gaussian
    neighbourhood over neuron indices whose radius shrinks from ``sigma0`` to
    ``sigma_end``); the first and last centres stay at the ends of the range
    so that every value in it is covered. Widths are then set from the
    spacing of the neighbours. The fitted code spends its neurons where the
    data are dense, which lowers the quantisation error of a readout (and the
    bin size of learned tables) there.
    Deterministic for a given ``seed`` (which only breaks exact ties of a
    degenerate start).

    Parameters
    ----------
    code : PopulationCode
        The code to start from (its range and number of neurons); left
        unchanged.
    values : array_like of shape (N,)
        Samples, in the code's units (at least 2, finite).
    n_epochs : int
        SOM epochs (>= 0).
    sigma0 : float, optional
        Initial neighbourhood radius, in neuron indices (default K / 4).
    sigma_end : float
        Final neighbourhood radius.
    seed : int
        Seed of the tie-breaking jitter.

    Returns
    -------
    PopulationCode
        A new code with the fitted centres and widths.

    Raises
    ------
    ModelError
        ``code`` is not a population code, or bad settings.
    DataError
        Invalid values.

    Examples
    --------
    Data crowded near 0 pull the centres of a uniform code towards 0:

    >>> import numpy as np, fgkin
    >>> x = np.random.default_rng(0).beta(1.0, 4.0, 500)
    >>> code = fgkin.PopulationCode("x", 0.0, 1.0, 7)
    >>> fitted = fgkin.fit_som(code, x, n_epochs=20)
    >>> code.centres.round(2).tolist()
    [0.0, 0.17, 0.33, 0.5, 0.67, 0.83, 1.0]
    >>> fitted.centres.round(2).tolist()
    [0.0, 0.07, 0.15, 0.25, 0.38, 0.56, 1.0]
    """
    if not isinstance(code, PopulationCode):
        raise ModelError(f"fit_som needs a PopulationCode, got {type(code).__name__}")
    n_epochs = _integer(n_epochs, "fit_som n_epochs")
    if n_epochs < 0:
        raise ModelError(f"fit_som n_epochs must be >= 0, got {n_epochs}")
    sigma_end = _real(sigma_end, "fit_som sigma_end")
    if sigma0 is not None:
        sigma0 = _real(sigma0, "fit_som sigma0")
    if sigma_end <= 0 or (sigma0 is not None and sigma0 <= 0):
        raise ModelError(f"fit_som: sigma0 and sigma_end must be positive, got {sigma0}, {sigma_end}")
    seed = _integer(seed, "fit_som seed")
    x = code.check_values(_check(values, code.name))
    K = code.cardinality
    rng = np.random.default_rng(seed)
    c = np.sort(np.quantile(x, np.linspace(0, 1, K)) + rng.normal(0, 1e-12, K))
    c = np.linspace(code.low, code.high, K) * 0.5 + c * 0.5
    s0 = sigma0 if sigma0 is not None else K / 4
    j = np.arange(K)
    xs = np.sort(x)
    for t in range(n_epochs):
        sig = s0 * (sigma_end / s0) ** (t / max(1, n_epochs - 1))
        win = np.clip(np.searchsorted((c[1:] + c[:-1]) / 2, xs), 0, K - 1)
        cnt = np.bincount(win, minlength=K).astype(float)
        sm = np.bincount(win, weights=xs, minlength=K)
        h = np.exp(-0.5 * ((j[:, None] - j[None, :]) / sig) ** 2)
        num = h @ sm
        den = h @ cnt
        c = np.where(den > 0, num / np.maximum(den, 1e-300), c)
        c = np.maximum.accumulate(np.clip(c, code.low, code.high))
        c[0], c[-1] = code.low, code.high  # the ends stay on the range, so every value is covered
    span = code.high - code.low
    c = c + np.arange(K) * 1e-9 * span
    c = np.maximum.accumulate(c)
    c[-1] = code.high
    out = PopulationCode(code.name, code.low, code.high, K, centres=c, width_factor=code.width_factor,
                         tail=code.tail, clip=code.clip)
    return out
