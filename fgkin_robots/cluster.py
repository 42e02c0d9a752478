"""Independent benchmark cells run locally or as Dask tasks, with failures named by cell.

:func:`run_cells` is the whole interface most callers need: a list of cells,
a function of one cell, and ``scheduler=None`` (a plain local loop),
``"local"`` / ``"local:N"`` (a ``LocalCluster`` of N worker processes, one
thread each) or the address of a running Dask scheduler
(``tcp://host:8786``). Results come back in cell order; a cell that raises
is reported by name (its model, K, seed ...) after every other cell has
finished (:class:`CellsFailedError`); a task whose worker dies is re-run by
Dask (the scheduler reschedules it, ``retries`` re-runs a task that raised).
Each task runs with the client's numba thread count (the fits' parallel
reductions round according to it), so the numbers equal the local run's
where the workers have at least that many cores. Workers only compute: the
client collects the results and writes the output files, each atomically
(:func:`write_atomic`), so an interrupted sweep leaves
no half-written file.

:class:`CellExecutor` is the lower-level form (submit now, collect later);
:class:`Sweep` runs cells that append result rows and prediction frames and
return fitted models that later cells use (``fgkin-bench``'s kinematics
suite): on a cluster the training sets are made and the models kept on the
workers, passed between tasks as futures; and :func:`predict_dask` is the
estimator-level form: ``predict`` of a fitted model over the partitions of a
Dask DataFrame.

Dask is the optional extra ``fgkin[dask]``; nothing here imports it unless a
scheduler is given.
"""

from __future__ import annotations

import os
import re
import sys
import traceback
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fgkin.errors import FgkinError, ParameterError

__all__ = ["run_cells", "Sweep", "CellExecutor", "CellsFailedError", "CellFailure", "connect", "check_scheduler",
           "write_atomic", "write_csv_atomic", "write_failures", "predict_dask"]

SCATTER_BYTES = 1 << 20   # arguments larger than this are sent to the cluster once, not once per task


@dataclass
class CellFailure:
    """One cell that did not produce a result.

    Attributes
    ----------
    name : str
        The cell's name.
    error : BaseException
        What it raised.
    traceback : str
        The traceback text.
    """

    name: str
    error: BaseException
    traceback: str = ""

    def __str__(self):
        return f"{self.name}: {type(self.error).__name__}: {self.error}"


class CellsFailedError(FgkinError, RuntimeError):
    """Some cells failed (every other cell ran to completion).

    Attributes
    ----------
    failures : list of CellFailure
        The failed cells, in cell order.
    results : list
        Every cell's result in cell order, None for the failed ones.
    """

    def __init__(self, failures, results):
        self.failures = list(failures)
        self.results = results
        n = len(results)
        lines = "\n".join(f"  {f}" for f in self.failures)
        super().__init__(f"{len(self.failures)} of {n} cells failed (the other {n - len(self.failures)} "
                         f"finished):\n{lines}")


def _dask():
    try:
        import distributed
    except ImportError:   # pragma: no cover - depends on the environment
        raise ParameterError("--scheduler needs Dask: pip install 'fgkin[dask]'") from None
    return distributed


def check_scheduler(scheduler: str) -> str:
    """Check a scheduler argument.

    Parameters
    ----------
    scheduler : str
        ``local``, ``local:N`` (N >= 1) or a scheduler address.

    Returns
    -------
    str
        ``scheduler``, if it is one of those and Dask imports.

    Raises
    ------
    ParameterError
        Anything else, or Dask is not installed.
    """
    _dask()
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise ParameterError(f"scheduler must be 'local', 'local:N' or a scheduler address, got {scheduler!r}")
    if scheduler.startswith("local") and not re.fullmatch(r"local(?::0*[1-9]\d*)?", scheduler):
        raise ParameterError(f"scheduler {scheduler!r}: expected 'local' or 'local:N' with N an integer >= 1")
    return scheduler


def connect(scheduler: str):
    """A Dask client for ``scheduler``; the LocalCluster it started, if any.

    Parameters
    ----------
    scheduler : str
        ``"local"`` (one worker process per core), ``"local:N"`` (N worker
        processes) or a scheduler address such as ``tcp://10.0.0.5:8786``.

    Returns
    -------
    client : distributed.Client
    cluster : distributed.LocalCluster or None
        To be closed by the caller (after the client).

    Raises
    ------
    ParameterError
        A malformed ``local:N``, or Dask is not installed.
    """
    distributed = _dask()
    check_scheduler(scheduler)
    m = re.fullmatch(r"local(?::(\d+))?", scheduler)
    if m:
        n = int(m.group(1)) if m.group(1) else (os.cpu_count() or 1)
        cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=":0")
        return distributed.Client(cluster), cluster
    return distributed.Client(scheduler), None


def _key(name):
    return re.sub(r"[^A-Za-z0-9_.=+-]+", "_", name)[:80]


_SETUP_DONE: set = set()   # per process: the setup keys already run (on a worker, once per worker process)


def _call(setup, setup_key, threads, fn, args, kwargs):
    """What a task runs: the per-process setup once, then the cell function with the client's numba thread
    count (parallel reductions round by their thread count: the same count gives the same numbers)."""
    import numba

    if setup is not None and setup_key not in _SETUP_DONE:
        setup()
        _SETUP_DONE.add(setup_key)
    old = numba.get_num_threads()
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    try:
        return fn(*args, **kwargs)
    finally:
        numba.set_num_threads(old)


def _large(x):
    import pandas as pd

    if isinstance(x, np.ndarray):
        return x.nbytes >= SCATTER_BYTES
    if isinstance(x, (pd.DataFrame, pd.Series)):
        return x.memory_usage(deep=False).sum() >= SCATTER_BYTES if isinstance(x, pd.DataFrame) \
            else x.memory_usage(deep=False) >= SCATTER_BYTES
    return False


class CellHandle:
    """A submitted cell: its name and, once known, its result or failure.

    Made by :meth:`CellExecutor.submit`.

    Parameters
    ----------
    executor : CellExecutor
        The executor that runs it.
    name : str
        The cell's name.
    future : distributed.Future, optional
        Its Dask future (None when it ran in this process).
    value : object, optional
        Its result, when already known.
    failure : CellFailure, optional
        Its failure, when already known.
    """

    def __init__(self, executor, name, future=None, value=None, failure=None):
        self.executor, self.name, self.future, self._value, self.failure = executor, name, future, value, failure
        self._done = future is None

    def _resolve(self):
        if not self._done:
            try:
                self._value = self.future.result()
            except Exception as e:  # noqa: BLE001 - reported by cell name
                tb = "".join(traceback.format_exception(type(e), e, e.__traceback__))
                self.failure = CellFailure(self.name, e, tb)
            self.future = None   # the cluster may free the result
            self._done = True

    def result(self):
        """The cell's result (waiting for it).

        Returns
        -------
        object
            What the cell's function returned.

        Raises
        ------
        CellsFailedError
            Naming the cell, if it failed.
        """
        self._resolve()
        if self.failure is not None:
            raise CellsFailedError([self.failure], [None])
        return self._value


class CellExecutor:
    """Submit cells now, collect their results later; locally or on a Dask cluster.

    Parameters
    ----------
    scheduler : str or None
        None: each cell runs when submitted, in this process. Otherwise as
        for :func:`connect` (or an existing ``distributed.Client``).
    retries : int
        Dask re-runs a task that raised this many times (a task whose worker
        died is rescheduled by the scheduler in any case, up to its
        ``allowed-failures``).
    setup : callable, optional
        Run once in each process before its first cell (numba warm-up,
        registering plugins' learners); on a cluster once per worker process.
    setup_key : str
        Identifies ``setup`` across submissions (default: a fresh one per executor).

    Notes
    -----
    Use as a context manager; a LocalCluster it started is closed on exit.
    """

    def __init__(self, scheduler=None, *, retries: int = 1, setup: Callable | None = None,
                 setup_key: str | None = None):
        if isinstance(retries, bool) or not isinstance(retries, (int, np.integer)) or retries < 0:
            raise ParameterError(f"retries must be an integer >= 0, got {retries!r}")
        self.scheduler, self.retries, self.setup = scheduler, int(retries), setup
        self.setup_key = setup_key or uuid.uuid4().hex
        self.client = self._cluster = None
        self._own_client = False
        self._scattered = {}   # id(arg) -> (arg, future): big arguments sent once

    @property
    def distributed(self) -> bool:
        return self.client is not None

    def __enter__(self):
        if self.scheduler is None:
            return self
        if isinstance(self.scheduler, str):
            self.client, self._cluster = connect(self.scheduler)
            self._own_client = True
        else:
            self.client = self.scheduler
        return self

    def __exit__(self, *exc):
        self._scattered.clear()
        if self._own_client:
            self.client.close()
            if self._cluster is not None:
                self._cluster.close()
        self.client = self._cluster = None
        return False

    def _arg(self, x):
        if not _large(x):
            return x
        if id(x) not in self._scattered:
            self._scattered[id(x)] = (x, self.client.scatter(x, broadcast=False, hash=False))
        return self._scattered[id(x)][1]

    def submit(self, name: str, fn: Callable, *args, **kwargs) -> CellHandle:
        """Run ``fn(*args, **kwargs)`` as a cell.

        Parameters
        ----------
        name : str
            The cell's name (in failure reports).
        fn : callable
            The function (importable or picklable by cloudpickle on a cluster).
        *args
            Its positional arguments (large ones are scattered once).
        **kwargs
            Its keyword arguments.

        Returns
        -------
        CellHandle
            A handle to its result.
        """
        name = str(name)
        if not self.distributed:
            if self.setup is not None and self.setup_key not in _SETUP_DONE:
                self.setup()
                _SETUP_DONE.add(self.setup_key)
            try:
                return CellHandle(self, name, value=fn(*args, **kwargs))
            except Exception as e:  # noqa: BLE001 - reported by cell name
                tb = "".join(traceback.format_exception(type(e), e, e.__traceback__))
                return CellHandle(self, name, failure=CellFailure(name, e, tb))
        args = tuple(self._arg(a) for a in args)
        kwargs = {k: self._arg(v) for k, v in kwargs.items()}
        key = f"{_key(name)}-{uuid.uuid4().hex[:12]}"
        import numba

        fut = self.client.submit(_call, self.setup, self.setup_key, numba.get_num_threads(), fn, args, kwargs,
                                 key=key, pure=False, retries=self.retries)
        return CellHandle(self, name, future=fut)

    def gather(self, handles, *, progress: bool = False, desc: str = "cells", file=sys.stderr) -> list:
        """Results of ``handles`` in their order, waiting for every one.

        Parameters
        ----------
        handles : iterable of CellHandle
            From :meth:`submit`.
        progress : bool
            A tqdm bar over finished cells.
        desc : str
            The bar's label.
        file : text stream
            Where the bar is drawn.

        Returns
        -------
        list
            Each cell's result, in the order of ``handles``.

        Raises
        ------
        CellsFailedError
            Naming every failed cell, once all cells have finished.
        """
        handles = list(handles)
        pending = [h for h in handles if not h._done]
        if pending and progress:
            from distributed import as_completed
            from tqdm import tqdm

            by_key = {h.future.key: h for h in pending}
            with tqdm(total=len(pending), desc=desc, unit="cell", file=file) as bar:
                for fut in as_completed([h.future for h in pending]):
                    h = by_key[fut.key]
                    h._resolve()
                    bar.update(1)
                    bar.set_postfix_str(h.name[:40])
        pending = [h for h in handles if not h._done]
        if pending:   # the results in one round trip, not one per cell (None for a failed cell)
            values = self.client.gather({i: h.future for i, h in enumerate(pending)}, errors="skip")
            for i, h in enumerate(pending):
                if h.future.status == "finished" and i in values:
                    h._value, h.future, h._done = values[i], None, True
        for h in handles:
            h._resolve()   # the failed ones: their error and traceback
        failures = [h.failure for h in handles if h.failure is not None]
        results = [h._value if h.failure is None else None for h in handles]
        if failures:
            raise CellsFailedError(failures, results)
        return results


def run_cells(cells: Iterable, fn: Callable, scheduler=None, *, name: Callable = str, retries: int = 1,
              setup: Callable | None = None, progress: bool = False, desc: str = "cells",
              file=sys.stderr) -> list:
    """``[fn(cell) for cell in cells]``, locally or one Dask task per cell.

    Parameters
    ----------
    cells : iterable
        Independent units of work (picklable when a scheduler is given).
    fn : callable
        Function of one cell; importable or picklable by cloudpickle.
    scheduler : str, distributed.Client or None
        None for a plain loop in this process; ``"local"``, ``"local:N"``
        or a scheduler address (see :func:`connect`); or a connected client.
    name : callable
        Cell -> the name failures are reported by (default ``str``).
    retries : int
        Re-runs of a task that raised (worker deaths are rescheduled by Dask).
    setup : callable, optional
        Run once per process before its first cell (see :class:`CellExecutor`).
    progress : bool
        A tqdm bar over finished cells.
    desc : str
        The bar's label.
    file : text stream
        Where the bar is drawn.

    Returns
    -------
    list
        ``fn(cell)`` for each cell, in cell order.

    Raises
    ------
    CellsFailedError
        After every cell finished, naming each one that raised (its
        ``results`` holds the others' results).
    """
    cells = list(cells)
    with CellExecutor(scheduler, retries=retries, setup=setup) as ex:
        if not ex.distributed and progress:
            from tqdm import tqdm

            handles = []
            for c in tqdm(cells, desc=desc, unit="cell", file=file):
                handles.append(ex.submit(name(c), fn, c))
        else:
            handles = [ex.submit(name(c), fn, c) for c in cells]
        return ex.gather(handles, progress=progress, desc=desc, file=file)


def write_atomic(path, write: Callable) -> Path:
    """Call ``write(tmp_path)`` on a temporary file in the target's folder, then move it into place.

    A crash or interruption leaves the previous file (or none), never a partial one.

    Parameters
    ----------
    path : str or path-like
        The target file.
    write : callable
        ``write(tmp_path)`` writes the whole file at the path it is given.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_failures(path, failures) -> Path | None:
    """The failed cells as a CSV (columns cell, error, message), atomically; with no failures, remove
    the file a previous run may have left.

    Parameters
    ----------
    path : str or path-like
        The CSV file.
    failures : list of CellFailure
        The failed cells (for example :attr:`Sweep.failures` or :attr:`CellsFailedError.failures`).

    Returns
    -------
    Path or None
        ``path`` if written, None when there were no failures (and the file was removed).
    """
    import pandas as pd

    path = Path(path)
    if not failures:
        path.unlink(missing_ok=True)
        return None
    return write_csv_atomic(pd.DataFrame({"cell": [f.name for f in failures],
                                          "error": [type(f.error).__name__ for f in failures],
                                          "message": [str(f.error) for f in failures]}), path)


def write_csv_atomic(df, path, **kw) -> Path:
    """``df.to_csv(path, index=False, **kw)``, atomically.

    Parameters
    ----------
    df : pandas.DataFrame
        The table.
    path : str or path-like
        The CSV file.
    **kw
        Further keywords of :meth:`pandas.DataFrame.to_csv`.

    Returns
    -------
    Path
        ``path``.
    """
    kw.setdefault("index", False)
    return write_atomic(path, lambda p: df.to_csv(p, **kw))


def predict_dask(model, targets, *, columns=None):
    """``model.predict`` over the partitions of a Dask DataFrame (lazy), in row order.

    Parameters
    ----------
    model : fitted estimator
        ``predict`` accepts a DataFrame of its input columns and returns a
        DataFrame (the robot IK models do). It becomes one graph key, sent
        to each worker once rather than once per partition.
    targets : dask.dataframe.DataFrame or pandas.DataFrame
        The model's input columns (a pandas frame is split into partitions
        of about 10,000 rows).
    columns : list of str, optional
        The output columns; by default found by predicting the first row.

    Returns
    -------
    dask.dataframe.DataFrame
        The predictions, with the targets' index; ``.compute()`` to get them.
    """
    import dask
    import dask.dataframe as dd
    import pandas as pd

    if isinstance(targets, pd.DataFrame):
        targets = dd.from_pandas(targets, chunksize=10_000)
    if not isinstance(targets, dd.DataFrame):
        raise ParameterError(f"predict_dask needs a (Dask) DataFrame of targets, got {type(targets).__name__}")
    if columns is None:
        columns = list(pd.DataFrame(model.predict(targets.head(1, npartitions=-1))).columns)
    meta = pd.DataFrame({c: pd.Series(dtype=float) for c in columns})
    return targets.map_partitions(_predict_part, dask.delayed(model), list(columns), meta=meta)


def _predict_part(part, model, columns):
    import pandas as pd

    if len(part) == 0:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in columns}, index=part.index)
    out = pd.DataFrame(np.asarray(model.predict(part)), columns=columns)
    out.index = part.index
    return out


class _Failed:
    """Stands for the model or value of a cell that failed (or was not run) in a local sweep."""

    def __init__(self, name):
        self.name = name


class _Skipped(_Failed):
    """Stands for the model or value of a cell left out of the sweep (``select``)."""


class _Remote:
    """A value kept on the cluster (a fitted model, a training set), passed to later cells as a Dask future."""

    def __init__(self, future, name):
        self.future, self.name = future, name


class _Pending:
    """Rows and predictions of a submitted cell, filled in by :meth:`Sweep.collect`."""

    def __init__(self, handle):
        self.handle = handle


def _cell_task(fn, *args):
    """What a sweep's cell runs (in this process or on a worker): ``fn(rows, preds, *args)`` with rows and
    predictions of its own; returns them and fn's return value (its fitted model, kept apart)."""
    rows, preds = [], {}
    value = fn(rows, preds, *args)
    return (rows, preds), value


def _pick(x, i):
    return x[i]


class Sweep:
    """Cells that append result rows and prediction frames, run in this process or one Dask task each.

    A cell is a function ``fn(rows, preds, *args)`` that appends its rows to
    ``rows``, puts its prediction frames into the dict ``preds`` and returns
    its fitted model (or None). :meth:`cell` runs it now (no scheduler) or
    submits it; either way the caller's ``rows`` gets the cell's rows at the
    same place and ``preds`` its frames once :meth:`collect` has run, so the
    output is the same, in the same order. What a cell returns can be passed
    to later cells (and :meth:`value` calls): on a cluster it stays on the
    workers as a Dask future (a model is not sent to the client). A cell
    that raises is named in :attr:`failures` and every other cell still
    runs; a cell given the model of a failed cell is not run and is named
    too.

    Parameters
    ----------
    executor : CellExecutor
        Entered; local when it has no scheduler.
    log : file
        Where :meth:`log` lines go (at once locally, at :meth:`collect` on a cluster).
    select : callable, optional
        Cell name -> whether to run it (default: all). A cell given the
        model of a left-out cell is left out too.
    """

    def __init__(self, executor: CellExecutor, log=sys.stderr, select: Callable | None = None):
        self.ex, self.log_file, self.select = executor, log, select
        self.failures: list[CellFailure] = []
        self._handles = []   # (handle, dependency names, on_value) in submission order
        self._data = []      # (name, future) of data made on the cluster

    @property
    def distributed(self) -> bool:
        return self.ex.distributed

    def _blocked(self, name, args):
        """A stand-in if the cell ``name`` does not run (left out, or an input failed); else None."""
        if any(isinstance(a, _Skipped) for a in args) or (self.select is not None and not self.select(name)):
            return _Skipped(name)
        missing = [a.name for a in args if isinstance(a, _Failed)]
        return self._not_run(name, missing) if missing else None

    def _remote_args(self, args):
        return tuple(a.future if isinstance(a, _Remote) else a for a in args), \
            [a.name for a in args if isinstance(a, _Remote)]

    def _not_run(self, name, missing):
        err = RuntimeError(f"not run: it needs {', '.join(missing)}, which failed")
        self.failures.append(CellFailure(name, err))
        return _Failed(name)

    def cell(self, rows: list, preds: dict, name: str, fn: Callable, *args):
        """Run (or submit) the cell ``name``: ``fn(rows, preds, *args)``; its return value (or a stand-in).

        Parameters
        ----------
        rows : list
            The sweep's result rows; the cell's rows are appended here (on a cluster, a placeholder that
            :meth:`collect` replaces by them).
        preds : dict
            The sweep's prediction frames; the cell's are added here (on a cluster, at :meth:`collect`).
        name : str
            The cell's name (in :attr:`failures`, the task key, ``select``).
        fn : callable
            ``fn(rows, preds, *args)`` appends its rows, adds its frames and returns its model (or None).
        *args
            Further arguments of ``fn``; what earlier cells or :meth:`value` / :meth:`data` calls returned
            may be among them.

        Returns
        -------
        object
            ``fn``'s return value locally; on a cluster a stand-in for it (kept on the workers), to pass to
            later cells; a stand-in too if the cell failed, was left out or was not run.
        """
        blocked = self._blocked(name, args)
        if blocked is not None:
            return blocked
        if not self.distributed:
            h = self.ex.submit(name, _cell_task, fn, *args)
            if h.failure is not None:
                self.failures.append(h.failure)
                return _Failed(name)
            (r, p), value = h._value
            rows.extend(r)
            preds.update(p)
            return value
        args, deps = self._remote_args(args)
        full = self.ex.submit(name, _cell_task, fn, *args)
        client = self.ex.client
        out = client.submit(_pick, full.future, 0, key=f"{full.future.key}-rows", pure=False)
        value = client.submit(_pick, full.future, 1, key=f"{full.future.key}-value", pure=False)
        h = CellHandle(self.ex, name, future=out)
        self._handles.append((h, deps, None))
        rows.append(_Pending(h))
        return _Remote(value, name)

    def value(self, name: str, fn: Callable, *args, on_value: Callable | None = None):
        """``fn(*args)`` run (or submitted) as the task ``name``; its value, or on a cluster a stand-in for it.

        ``on_value(value)`` is called with the value here: at once locally, at :meth:`collect` on a cluster.

        Parameters
        ----------
        name : str
            The task's name (in :attr:`failures`, the task key, ``select``).
        fn : callable
            The function to run.
        *args
            Its arguments; stand-ins returned by earlier calls are resolved on the workers.
        on_value : callable, optional
            Called with the value in this process.

        Returns
        -------
        object
            The value locally; on a cluster a stand-in for it (see :meth:`result`); a stand-in too if the task
            failed, was left out or was not run.
        """
        blocked = self._blocked(name, args)
        if blocked is not None:
            return blocked
        if not self.distributed:
            h = self.ex.submit(name, fn, *args)
            if h.failure is not None:
                self.failures.append(h.failure)
                return _Failed(name)
            if on_value is not None:
                on_value(h._value)
            return h._value
        args, deps = self._remote_args(args)
        h = self.ex.submit(name, fn, *args)
        self._handles.append((h, deps, on_value))
        return _Remote(h.future, name)

    def data(self, name: str, fn: Callable, *args, **kwargs):
        """``fn(*args, **kwargs)`` (a training set): here, or made on a worker and left there for the cells
        it is passed to (not sent to the client).

        Parameters
        ----------
        name : str
            The data's name (in :attr:`failures` if making it fails on a cluster).
        fn : callable
            Makes the data.
        *args, **kwargs
            Its arguments.

        Returns
        -------
        object
            The data locally; on a cluster a stand-in for it, to pass to :meth:`cell` and :meth:`value`.
        """
        if not self.distributed:
            return fn(*args, **kwargs)
        import numba

        fut = self.ex.client.submit(_call, None, None, numba.get_num_threads(), fn, args, kwargs, pure=False,
                                    key=f"{_key(name)}-{uuid.uuid4().hex[:12]}")
        self._data.append((name, fut))
        return _Remote(fut, name)

    def log(self, name: str, fn: Callable, *args):
        """Write the line ``fn(*args)`` (a str) to the log, computed as the task ``name``.

        Parameters
        ----------
        name : str
            The task's name.
        fn : callable
            Returns the line (a str, with its newline).
        *args
            Its arguments, as for :meth:`value`.
        """
        self.value(name, fn, *args, on_value=lambda line: self.log_file.write(line))

    def result(self, value):
        """The value of a :meth:`value` call here (None if it failed), after :meth:`collect` on a cluster.

        Parameters
        ----------
        value : object
            What :meth:`value` returned.

        Returns
        -------
        object or None
            The value, or None if its task failed, was left out or was not run.
        """
        if isinstance(value, _Failed):
            return None
        if isinstance(value, _Remote):
            for h, _, _ in self._handles:
                if h.name == value.name:
                    return None if h.failure is not None else h._value
            return None
        return value

    def collect(self, rows: list, preds: dict, *, progress: bool = False, desc: str = "cells", file=sys.stderr):
        """Wait for every submitted cell; put their rows and predictions in place (in submission order).

        Parameters
        ----------
        rows : list
            The rows the cells were given (with their placeholders).
        preds : dict
            The prediction frames the cells were given.
        progress : bool
            Show a progress bar while waiting.
        desc : str
            The progress bar's label.
        file : file
            Where the progress bar goes.

        Returns
        -------
        rows, preds
            The rows with every finished cell's rows at its place (failed cells' rows left out), and the
            prediction frames. Failed cells are in :attr:`failures`, in submission order.
        """
        if not self.distributed or not self._handles:
            return rows, preds
        failed = set()
        for name, fut in self._data:   # waited for, not fetched
            error = fut.exception()
            if error is not None:
                failed.add(name)
                self.failures.append(CellFailure(name, error))
        self._data = []
        try:
            self.ex.gather([h for h, _, _ in self._handles], progress=progress, desc=desc, file=file)
        except CellsFailedError:
            pass
        for h, deps, on_value in self._handles:
            if h.failure is not None:
                missing = [d for d in deps if d in failed]
                if missing:   # the dependency's error, raised again here: say which cell it came from
                    h.failure = CellFailure(h.name, RuntimeError(f"not run: it needs {', '.join(missing)}, "
                                                                 "which failed"))
                failed.add(h.name)
                self.failures.append(h.failure)
            elif on_value is not None:
                on_value(h._value)
        flat = []
        for r in rows:
            if isinstance(r, _Pending):
                if r.handle.failure is None:
                    cell_rows, cell_preds = r.handle._value
                    flat.extend(cell_rows)
                    preds.update(cell_preds)
            else:
                flat.append(r)
        return flat, preds
