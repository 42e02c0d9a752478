"""A container for demonstrations: N trajectories with time stamps and named dimensions."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from fgkin import DataError

from ._interp import interp_columns

__all__ = ["Demonstrations", "as_demonstrations"]


class Demonstrations:
    """N demonstrations of one movement, each a (T_i, D) array with its own time stamps.

    Parameters
    ----------
    trajectories : sequence of array_like, each of shape (T_i, D) (or (T_i,) for D = 1)
        The demonstrated values, one array per demonstration; lengths may differ.
    times : sequence of array_like of shape (T_i,), optional
        Strictly increasing time stamps in seconds for each demonstration.
        Default: ``arange(T_i) / rate``.
    dims : sequence of str, optional
        Names of the D dimensions (default ``x0, x1, ...``). Units are the
        caller's (rad for joints, cm for task space); learners keep them.
    rate : float, default 100.0
        Sampling rate in Hz used when ``times`` is not given.
    min_demos : int, default 2
        Fewest demonstrations accepted (a learner generalises over several).

    Raises
    ------
    DataError
        Fewer than ``min_demos`` demonstrations, a demonstration with fewer
        than 2 samples, mismatched dimensions, NaN or infinite values, or time
        stamps that do not increase; the message names the demo and the row.

    Examples
    --------
    >>> import numpy as np
    >>> d = Demonstrations([np.zeros((5, 2)), np.ones((7, 2))], dims=["q1", "q2"])
    >>> d.n_demos, d.n_dims, d.lengths
    (2, 2, (5, 7))
    >>> d.resample(3).shape
    (2, 3, 2)
    """

    def __init__(self, trajectories: Sequence, times: Sequence | None = None, dims: Sequence[str] | None = None,
                 rate: float = 100.0, min_demos: int = 2):
        self._build(trajectories, times, dims, rate, min_demos)

    def _build(self, trajectories, times, dims, rate, min_demos, _keys=None, _rows=None):
        """The constructor's work; ``_keys`` and ``_rows`` (from :meth:`from_frame`) name each demo by its key
        and map its rows to the frame's rows in the messages."""
        if isinstance(trajectories, np.ndarray) and trajectories.ndim == 3:
            trajectories = list(trajectories)
        trajectories = list(trajectories)
        if len(trajectories) < min_demos:
            raise DataError(f"need at least {min_demos} demonstrations, got {len(trajectories)}")
        if not (np.isfinite(rate) and rate > 0):
            raise DataError(f"rate must be a positive number of Hz, got {rate!r}")
        if times is not None and len(times) != len(trajectories):
            raise DataError(f"{len(times)} time arrays for {len(trajectories)} demonstrations")
        arrays, stamps = [], []
        n_dims = None

        def demo(i):   # how a message names demo i: its index, or its key in a frame (from_frame)
            return f"demo {i}" if _keys is None else f"demo {_keys[i]!r}"

        def row(i, r):  # row r of demo i, and where it is in the frame it came from
            return f"row {r}" if _rows is None else f"row {r} (frame row {int(_rows[i][r])})"

        for i, x in enumerate(trajectories):
            try:
                a = np.asarray(x, dtype=float)
            except (TypeError, ValueError) as e:
                raise DataError(f"{demo(i)}: values are not numbers ({e})") from None
            if a.ndim == 1:
                a = a[:, None]
            if a.ndim != 2:
                raise DataError(f"{demo(i)}: expected a (T, D) array, got shape {a.shape}")
            if n_dims is None:
                n_dims = a.shape[1]
            elif a.shape[1] != n_dims:
                raise DataError(f"{demo(i)}: {a.shape[1]} dimensions, {demo(0)} has {n_dims}")
            if a.shape[0] < 2:
                raise DataError(f"{demo(i)}: {a.shape[0]} sample(s); a demonstration needs at least 2")
            bad = ~np.isfinite(a).all(axis=1)
            if bad.any():
                r = int(np.flatnonzero(bad)[0])
                col = dims[int(np.flatnonzero(~np.isfinite(a[r]))[0])] if dims is not None and len(dims) == n_dims \
                    else f"x{int(np.flatnonzero(~np.isfinite(a[r]))[0])}"
                raise DataError(f"{demo(i)} {row(i, r)}: NaN or infinite value in {col!r}")
            if times is None:
                t = np.arange(a.shape[0]) / float(rate)
            else:
                t = np.asarray(times[i], dtype=float).ravel()
                if t.shape[0] != a.shape[0]:
                    raise DataError(f"{demo(i)}: {t.shape[0]} time stamps for {a.shape[0]} rows")
                if not np.isfinite(t).all():
                    raise DataError(f"{demo(i)} {row(i, int(np.flatnonzero(~np.isfinite(t))[0]))}: time is not finite")
                step = np.diff(t) <= 0
                if step.any():
                    r = int(np.flatnonzero(step)[0]) + 1
                    raise DataError(f"{demo(i)} {row(i, r)}: time {t[r]:.6g} does not increase "
                                    f"(previous {t[r - 1]:.6g})")
            a.setflags(write=False)
            t.setflags(write=False)
            arrays.append(a)
            stamps.append(t)
        if dims is None:
            dims = [f"x{j}" for j in range(n_dims)]
        dims = [str(d) for d in dims]
        if len(dims) != n_dims:
            raise DataError(f"{len(dims)} dimension names for {n_dims} dimensions")
        if len(set(dims)) != len(dims):
            raise DataError(f"duplicate dimension names in {dims}")
        reserved = {"demo", "t", "phase"}.intersection(dims)
        if reserved:
            raise DataError(f"dimension names {sorted(reserved)} are reserved for the frame's index columns")
        self._x = arrays
        self._t = stamps
        self.dims = tuple(dims)

    # ------------------------------------------------------------------ access
    @property
    def n_demos(self) -> int:
        """Number of demonstrations N."""
        return len(self._x)

    @property
    def n_dims(self) -> int:
        """Number of dimensions D."""
        return len(self.dims)

    @property
    def lengths(self) -> tuple[int, ...]:
        """Samples T_i per demonstration."""
        return tuple(a.shape[0] for a in self._x)

    @property
    def trajectories(self) -> list[np.ndarray]:
        """The (T_i, D) value arrays (read-only views)."""
        return list(self._x)

    @property
    def times(self) -> list[np.ndarray]:
        """The (T_i,) time stamps in seconds (read-only views)."""
        return list(self._t)

    def __len__(self) -> int:
        return self.n_demos

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter(self._x)

    def __getitem__(self, i: int) -> np.ndarray:
        return self._x[i]

    def __repr__(self) -> str:
        return f"Demonstrations(n_demos={self.n_demos}, dims={list(self.dims)}, lengths={list(self.lengths)})"

    def phase(self, i: int) -> np.ndarray:
        """Phase of a demonstration's samples (its time rescaled linearly onto [0, 1]).

        Parameters
        ----------
        i : int
            Index of the demonstration.

        Returns
        -------
        ndarray of shape (T_i,)
            From 0 at the first sample to 1 at the last.
        """
        t = self._t[i]
        return (t - t[0]) / (t[-1] - t[0])

    def durations(self) -> np.ndarray:
        """Duration of each demonstration.

        Returns
        -------
        ndarray of shape (N,)
            Last minus first time stamp, in seconds.
        """
        return np.array([t[-1] - t[0] for t in self._t])

    def subset(self, indices: Sequence[int], min_demos: int = 1) -> Demonstrations:
        """The demonstrations at some indices (for example leave-one-out folds).

        Parameters
        ----------
        indices : sequence of int
            Which demonstrations (negative indices count from the end).
        min_demos : int
            Fewest demonstrations the subset may have.

        Returns
        -------
        Demonstrations
            The subset, with the same dimensions.

        Raises
        ------
        DataError
            An index out of range, or fewer than ``min_demos`` indices.
        """
        idx = [int(i) for i in indices]
        for i in idx:
            if not -self.n_demos <= i < self.n_demos:
                raise DataError(f"demo index {i} out of range for {self.n_demos} demonstrations")
        return Demonstrations([self._x[i] for i in idx], [self._t[i] for i in idx], self.dims, min_demos=min_demos)

    # -------------------------------------------------------------- resampling
    def resample(self, n_steps: int) -> np.ndarray:
        """Every demonstration linearly interpolated onto the phase grid
        ``s = linspace(0, 1, n_steps)``.

        Parameters
        ----------
        n_steps : int
            Number of phase samples (>= 2).

        Returns
        -------
        ndarray of shape (N, n_steps, D)
            The resampled demonstrations.

        Raises
        ------
        DataError
            ``n_steps`` is not an integer >= 2.
        """
        n_steps = _check_steps(n_steps)
        s = np.linspace(0.0, 1.0, n_steps)
        out = np.empty((self.n_demos, n_steps, self.n_dims))
        for i, a in enumerate(self._x):
            out[i] = interp_columns(s, self.phase(i), a)
        return out

    def mean(self, n_steps: int) -> np.ndarray:
        """Pointwise mean of the phase-aligned demonstrations.

        Parameters
        ----------
        n_steps : int
            Number of phase samples (>= 2).

        Returns
        -------
        ndarray of shape (n_steps, D)
            The mean of :meth:`resample`'s demonstrations.

        Raises
        ------
        DataError
            ``n_steps`` is not an integer >= 2.
        """
        return self.resample(n_steps).mean(axis=0)

    # ---------------------------------------------------------------- frames
    def to_frame(self):
        """The demonstrations as one long DataFrame.

        Returns
        -------
        pandas.DataFrame
            One row per sample: columns ``demo`` (index), ``t`` (s),
            ``phase`` and one column per dimension; :meth:`from_frame` reads it back.
        """
        import pandas as pd

        parts = []
        for i, (t, a) in enumerate(zip(self._t, self._x)):
            df = pd.DataFrame(a, columns=list(self.dims))
            df.insert(0, "phase", self.phase(i))
            df.insert(0, "t", t)
            df.insert(0, "demo", i)
            parts.append(df)
        return pd.concat(parts, ignore_index=True)

    @classmethod
    def from_frame(cls, frame, dims: Sequence[str] | None = None, demo: str = "demo", t: str = "t",
                   min_demos: int = 2) -> Demonstrations:
        """Build from a long DataFrame: one row per sample, a ``demo`` column naming
        the demonstration, a ``t`` column of time stamps (s) and one column per
        dimension (default: every other numeric column but ``phase``).
        Rows keep their order within each demo; demos are taken in order of first appearance.

        Parameters
        ----------
        frame : pandas.DataFrame
            The samples.
        dims : sequence of str, optional
            Dimension columns (default: every numeric column but ``demo``, ``t``
            and ``phase``; text columns such as a subject's name are left out).
        demo : str
            Name of the column naming the demonstration.
        t : str
            Name of the time-stamp column (s).
        min_demos : int
            Fewest demonstrations accepted.

        Returns
        -------
        Demonstrations
            The demonstrations.

        Raises
        ------
        DataError
            Not a DataFrame, a missing column, non-numeric values, or
            demonstrations the constructor refuses; the message names the
            demonstration by its key in the ``demo`` column, its row within
            it and the frame's row (position).

        Examples
        --------
        >>> import pandas as pd
        >>> frame = pd.DataFrame({"demo": ["alice1"] * 3 + ["bob1"] * 3, "t": [0.0, 0.1, 0.2] * 2,
        ...                       "subject": ["alice"] * 3 + ["bob"] * 3, "q": [0.0, 0.5, 1.0, 0.1, 0.6, 1.1]})
        >>> Demonstrations.from_frame(frame)              # the text column is not a dimension
        Demonstrations(n_demos=2, dims=['q'], lengths=[3, 3])
        >>> frame.loc[4, "t"] = -0.1
        >>> Demonstrations.from_frame(frame)
        Traceback (most recent call last):
        ...
        fgkin.errors.DataError: demo 'bob1' row 1 (frame row 4): time -0.1 does not increase (previous 0)
        """
        import pandas as pd

        if not isinstance(frame, pd.DataFrame):
            raise DataError(f"from_frame needs a pandas DataFrame, got {type(frame).__name__}")
        for c in (demo, t):
            if c not in frame.columns:
                raise DataError(f"demonstration frame has no column {c!r} (columns: {list(frame.columns)})")
        if dims is None:
            dims = [c for c in frame.columns if c not in (demo, t, "phase") and pd.api.types.is_numeric_dtype(frame[c])]
            if not dims:
                raise DataError(f"demonstration frame has no numeric dimension column (columns: {list(frame.columns)})")
        else:
            dims = list(dims)
            missing = [c for c in dims if c not in frame.columns]
            if missing:
                raise DataError(f"demonstration frame has no column(s) {missing}")
        codes, uniques = pd.factorize(frame[demo])          # demos in order of first appearance
        if (codes < 0).any():
            raise DataError(f"frame row {int(np.flatnonzero(codes < 0)[0])}: column {demo!r} is missing (NaN)")
        order = np.argsort(codes, kind="stable")
        groups = np.split(order, np.cumsum(np.bincount(codes, minlength=len(uniques)))[:-1])
        labels = [k.item() if isinstance(k, np.generic) else k for k in uniques]   # plain values for messages
        xs, ts, rows = [], [], []
        for label, pos in zip(labels, groups):              # pos: the demo's frame rows, in order
            sub = frame.iloc[pos]
            for c in [*dims, t]:
                col = sub[c]
                num = pd.to_numeric(col, errors="coerce")
                bad = num.isna().to_numpy() & col.notna().to_numpy()
                if bad.any():
                    r = int(np.flatnonzero(bad)[0])
                    raise DataError(f"demo {label!r} row {r} (frame row {int(pos[r])}): column {c!r} is not numeric "
                                    f"({col.iloc[r]!r})")
                if c == t:
                    ts.append(num.to_numpy(dtype=float))
            xs.append(sub[dims].apply(pd.to_numeric).to_numpy(dtype=float))
            rows.append(pos)
        out = cls.__new__(cls)
        out._build(xs, ts, dims, 100.0, min_demos, _keys=labels, _rows=rows)
        return out


def _check_steps(n_steps) -> int:
    if isinstance(n_steps, bool) or int(n_steps) != n_steps or n_steps < 2:
        raise DataError(f"n_steps must be an integer >= 2, got {n_steps!r}")
    return int(n_steps)


def as_demonstrations(demos, dims: Sequence[str] | None = None, min_demos: int = 2) -> Demonstrations:
    """Demonstrations in any accepted form as :class:`Demonstrations`.

    Parameters
    ----------
    demos : Demonstrations, pandas.DataFrame or sequence of array_like
        Passed through; a long DataFrame (``demo``, ``t`` and dimension
        columns, :meth:`Demonstrations.from_frame`); or a list of (T_i, D)
        arrays sampled at 100 Hz.
    dims : sequence of str, optional
        Dimension names of arrays; for a DataFrame or a
        :class:`Demonstrations`, the dimensions (columns) to keep, in this order.
    min_demos : int
        Fewest demonstrations accepted.

    Returns
    -------
    Demonstrations
        The demonstrations.

    Raises
    ------
    DataError
        Fewer than ``min_demos`` demonstrations, malformed ones, or ``dims``
        naming a dimension they do not have.

    Examples
    --------
    >>> import numpy as np
    >>> from fgkin_robots.sequences.demos import as_demonstrations
    >>> d = as_demonstrations([np.zeros((5, 2)), np.ones((7, 2))])
    >>> d.n_demos, d.dims, list(d.lengths)
    (2, ('x0', 'x1'), [5, 7])
    """
    import pandas as pd

    if isinstance(demos, Demonstrations):
        if demos.n_demos < min_demos:
            raise DataError(f"need at least {min_demos} demonstrations, got {demos.n_demos}")
        if dims is None or tuple(dims) == demos.dims:
            return demos
        dims = [str(d) for d in dims]
        missing = [d for d in dims if d not in demos.dims]
        if missing:
            raise DataError(f"demonstrations have no dimension(s) {missing} (they have {list(demos.dims)})")
        idx = [demos.dims.index(d) for d in dims]
        return Demonstrations([a[:, idx] for a in demos], demos.times, dims, min_demos=min_demos)
    if isinstance(demos, pd.DataFrame):
        return Demonstrations.from_frame(demos, dims=dims, min_demos=min_demos)
    return Demonstrations(demos, dims=dims, min_demos=min_demos)
