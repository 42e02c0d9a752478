"""Pre-processing of babbling data: averaging the measurements of each held command.

The paper (section 4.1.2) holds each wheel command for two seconds, keeps the
middle half of the recorded motion (the ends carry the transition between
commands) and low-pass filters it before learning, so that the noise left on
the measured velocities is small. :func:`average_holds` is that step for data
laid out as the babbling generators produce it: consecutive blocks of
``hold`` rows that share one command.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from fgkin.errors import DataError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["average_holds"]


def average_holds(df: pd.DataFrame, hold: int, commands: Sequence[str], *, keep: float = 0.5) -> pd.DataFrame:
    """One row per held command: the command and the mean of the middle
    ``keep`` fraction of its measurements.

    Parameters
    ----------
    df : pandas.DataFrame
        Babbling data, ``hold`` consecutive rows per command (as from
        ``Omnibot.babble(n, hold=hold, ...)``); its length a multiple of ``hold``.
    hold : int
        Rows per command.
    commands : sequence of str
        The command columns, constant within each block (checked); every other
        column is a measurement and is averaged.
    keep : float in (0, 1]
        Fraction of each block kept, centred (the paper keeps the middle 50%).
        The noise standard deviation of the averages falls by
        ``sqrt(keep * hold)`` for independent noise.

    Returns
    -------
    pandas.DataFrame with the columns of ``df`` and ``len(df) // hold`` rows.

    Raises
    ------
    DataError
        Length not a multiple of ``hold``, a command that changes within a
        block (names the column and row), NaN or infinite values (names the
        column and row), unknown command columns.

    Examples
    --------
    Two commands held for four samples each; the middle half of each block is averaged:

    >>> from fgkin_robots import Omnibot, average_holds
    >>> bot = Omnibot()
    >>> df = bot.babble(8, hold=4, noise=0.01, seed=0)
    >>> avg = average_holds(df, 4, bot.wheels)
    >>> len(avg), avg[list(bot.wheels)].to_numpy().tolist()
    (2, [[351.0, 137.0, 11.0], [-230.0, -192.0, -459.0]])
    >>> avg[list(bot.body)].round(1).to_numpy().tolist()        # noisy measurements averaged
    [[-22.8, 58.7, 5.1], [-45.2, 20.8, -9.2]]
    >>> bot.forward(avg[list(bot.wheels)]).round(1).to_numpy().tolist()   # the noiseless motion
    [[-22.9, 58.0, 5.2], [-48.4, 20.0, -9.2]]
    """
    import pandas as pd

    if int(hold) != hold or hold < 1:
        raise DataError(f"hold must be a positive integer, got {hold!r}")
    if not 0.0 < keep <= 1.0:
        raise DataError(f"keep must be in (0, 1], got {keep!r}")
    hold = int(hold)
    missing = [c for c in commands if c not in df.columns]
    if missing:
        raise DataError(f"average_holds: missing command columns {missing}")
    if len(df) % hold:
        raise DataError(f"average_holds: {len(df)} rows are not whole blocks of hold={hold}")
    columns = list(df.columns)
    a = df.to_numpy(dtype=float)
    bad = ~np.isfinite(a)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DataError(f"average_holds: column {columns[c]!r} row {r} is {a[r, c]} (NaN or infinite)")
    blocks = a.reshape(-1, hold, a.shape[1])
    for name in commands:
        j = columns.index(name)
        varies = np.flatnonzero(np.any(blocks[:, :, j] != blocks[:, :1, j], axis=1))
        if varies.size:
            blk = int(varies[0])
            row = blk * hold + int(np.flatnonzero(blocks[blk, :, j] != blocks[blk, 0, j])[0])
            raise DataError(f"average_holds: command {name!r} changes within a block at row {row} "
                            f"(block {blk} starts at row {blk * hold})")
    n_keep = max(1, int(round(keep * hold)))
    lo = (hold - n_keep) // 2
    return pd.DataFrame(blocks[:, lo:lo + n_keep].mean(axis=1), columns=columns)
