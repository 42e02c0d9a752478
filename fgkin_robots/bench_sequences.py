"""``fgkin-bench --suite sequences``: every registered sequence learner on every registered data set.

Writes ``sequences.csv`` (one row per dataset, shape, learner, fold and
conditioning: nrmse, rmse, dtw, frechet, swept_area, inside_envelope, fit_s, generate_s),
``sequences_summary.csv`` (median over shapes of each shape's mean over folds),
``pick_place_execution.csv`` (the ``fg`` pick-and-place path executed through
learned arm IKs, open and closed loop; not with ``--quick``)
and one plot per data set (demonstrations, each learner's generated mean and
the ``fg`` learner's +-1 std band). On the ``"replay"`` data set (Dimitri's nine
gestures) every learner has rows, scored by the same function on the arm joints
against the same demonstrations (those the MTRNN learns): the MTRNN regenerates
each from its learned initial state, the others are fitted per gesture on its
repetitions (:mod:`fgkin_robots.sequences.datasets`); the table per gesture is
printed (:func:`per_sequence`). The anchors gmr / ProMP / DMP join when the
``[pbd-bench]`` extra is installed. Timings are wall-clock seconds with BLAS
and numba on one thread; ``fit_s`` and ``generate_s`` are per fold, after a
warm-up call that compiles the numba kernels.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import re  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .cluster import CellsFailedError, run_cells, write_csv_atomic, write_failures  # noqa: E402
from .sequences import (  # noqa: E402
    DatasetUnavailableError,
    get_learner,
    load_dataset,
    registered_datasets,
    registered_learners,
)
from .sequences.anchors import register_anchors  # noqa: E402
from .sequences.metrics import trajectory_metrics  # noqa: E402

__all__ = ["run_sequences", "summarise", "per_sequence", "stores_sequences", "main_suite", "COLUMNS"]

COLUMNS = ["dataset", "shape", "learner", "fold", "conditioning", "nrmse", "rmse", "dtw", "frechet", "swept_area",
           "inside_envelope", "fit_s", "generate_s"]
QUICK_FOLDS = 1          # leave-one-out folds per shape with --quick
QUICK_SKIP = ("gmr-10", "fg-smooth", "fg-velocity", "mtrnn")   # the slowest fits (EM; 160-knot chains; BPTT)
#: Data sets --quick leaves out: the joint-space twin of pick and place (the task-space one stays; ProMP's fit on it
#: was half of the quick run's time)
QUICK_SKIP_DATASETS = ("pick-place-joints",)
#: (data set, learner) cells --quick leaves out: ProMP's fit on Dimitri's 10 dimensions (4-6 s, most of the quick run)
QUICK_SKIP_CELLS = (("dimitri", "promp-20"),)
PLOT_LEARNERS = ("fg", "mean", "mean-start-fade", "gmr-10", "promp-20", "dmp-25")


def stores_sequences(learner) -> bool:
    """Whether a learner stores several different sequences and regenerates the i-th from ``context=i``.

    The MTRNN does (one learned initial state per training sequence); DRAMA's ``context`` is a
    perturbation of its one movement, and the other learners store one movement per fit. A learner class
    says so with its ``context_selects_sequence`` attribute (:class:`~fgkin_robots.sequences.SequenceLearner`).

    Parameters
    ----------
    learner : SequenceLearner
        The learner (fitted or not).

    Returns
    -------
    bool
        True for a learner the ``"replay"`` protocol fits once on every sequence.
    """
    return bool(getattr(type(learner), "context_selects_sequence", False))


def _cells(spec, case, learner, quick):
    """(fold, training key, training demos (a callable), reference, start, goal, conditioning) of one learner
    on one case, per the data set's protocol."""
    d = case.demos
    conds = [c for c in spec.conditionings if c == "none" or c in learner.supports]
    if spec.protocol == "replay":
        if stores_sequences(learner):
            # several different sequences in one learner: fit on all, regenerate each one from its context (index)
            for i in range(d.n_demos):
                yield str(i), "all", lambda: d, d[i], d[i][0], d[i][-1], "context"
            return
        # one movement per fit: fit per sequence on its repetitions, regenerate it (from its own start where
        # supported: the first sample the MTRNN also starts from), scored against the same demonstration i
        reps = case.info.get("repetitions", {})
        for i in sorted(reps):
            for c in conds:
                yield str(i), ("sequence", i), lambda i=i: reps[i], d[i], d[i][0], d[i][-1], c
        return
    if spec.protocol == "leave-one-out":
        folds = range(min(QUICK_FOLDS, d.n_demos) if quick else d.n_demos)
        for i in folds:
            train = [k for k in range(d.n_demos) if k != i]
            for c in conds:
                yield str(i), tuple(train), lambda train=train: d.subset(train, min_demos=2), d[i], d[i][0], \
                    d[i][-1], c
    else:
        n = case.truth.shape[0] if case.truth is not None else int(round(np.mean(d.lengths)))
        ref = case.truth if spec.protocol == "truth" else d.mean(n)
        first = d.resample(n)[0]
        for c in conds:
            yield "all", "all", lambda: d, ref, first[0], first[-1], c


def _score(ref, gen, envelope=None):
    """Every metric column of one generation against its reference (the one scorer of every protocol and
    learner; ``ref``, ``gen`` and the envelope restricted to the case's ``score_dims`` by the caller)."""
    out = {**trajectory_metrics(ref, gen), "inside_envelope": np.nan}
    if envelope is not None:
        lo, hi = envelope
        out["inside_envelope"] = float(np.mean((gen >= lo - 1e-9) & (gen <= hi + 1e-9)))
    return out


def run_sequences(quick: bool = False, out: str | Path = "bench_out", seed: int = 0, *, learners=None,
                  datasets=None, log=sys.stderr, progress: bool = True, scheduler=None,
                  cells: str | None = None) -> pd.DataFrame:
    """Run the sequence suite; write ``sequences.csv``, ``sequences_summary.csv`` and plots into ``out``.

    Parameters
    ----------
    quick : bool
        3 LASA shapes, 1 fold each, the first of Dimitri's gestures (for learners fitted per gesture),
        without the learners in ``QUICK_SKIP``, the data sets in ``QUICK_SKIP_DATASETS`` and the cells in
        ``QUICK_SKIP_CELLS`` (unless named in ``learners``), fewer learners plotted, no IK execution of pick
        and place (otherwise written to ``pick_place_execution.csv``, :func:`execute_pick_place`).
    out : path
        Output folder (created).
    seed : int
        Seed of the generated data sets (the rectangle's noise, the pick-and-place demonstrations, Dimitri's
        gestures and their repetitions: loaders that take a ``seed``); LASA and the other recorded or fixed
        data sets do not change with it.
    learners, datasets : sequence of str, optional
        Restrict to these registered names.
    cells : str, optional
        Run only the (data set, shape, learner) cells whose name ``dataset/shape/learner`` matches this regular
        expression (``re.search``), for example ``"lasa/.*/gmr-10$"``.
    log : text stream
        Where skipped data sets and progress are reported.
    progress : bool
        Show a progress bar over the cells.
    scheduler : str, optional
        Run each (data set, shape, learner) cell as a Dask task: ``local[:N]`` or a
        scheduler address (:func:`fgkin_robots.cluster.run_cells`); the rows are the same.

    Returns
    -------
    pandas.DataFrame
        The rows of ``sequences.csv``; ``attrs["skipped"]`` lists data sets that could not be loaded,
        ``attrs["fold_labels"]`` the sequence names of each ``"replay"`` data set (fold i is sequence i).
    """
    import numba

    threads = numba.get_num_threads()
    numba.set_num_threads(1)   # single-threaded timings, as the anchors' (BLAS pinned to one thread)
    try:
        return _run(quick, out, seed, learners, datasets, log, progress, scheduler, cells)
    finally:
        numba.set_num_threads(threads)


def _run(quick, out, seed, learners, datasets, log, progress, scheduler=None, cells=None):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    anchors = register_anchors()
    if not anchors:
        print("anchors gmr / ProMP / DMP not installed (pip install 'fgkin[pbd-bench]'): not run", file=log)
    lspecs = {k: v for k, v in registered_learners().items()
              if (learners is None and not (quick and k in QUICK_SKIP)) or (learners is not None and k in learners)}
    dspecs = {k: v for k, v in registered_datasets().items()
              if (datasets is None and not (quick and k in QUICK_SKIP_DATASETS)) or (datasets is not None
                                                                                   and k in datasets)}
    loaded, skipped = {}, []
    for name in dspecs:
        try:
            loaded[name] = load_dataset(name, quick=quick, seed=seed)
        except DatasetUnavailableError as e:
            skipped.append(name)
            print(f"data set {name!r} skipped: {e}", file=log)
    plan = []
    for dname, cases in loaded.items():
        spec = dspecs[dname]
        for lname, lspec in lspecs.items():
            if lspec.datasets is not None and dname not in lspec.datasets:
                continue
            if quick and learners is None and (dname, lname) in QUICK_SKIP_CELLS:
                continue
            for case in cases:
                plan.append((dname, spec, case, lname))
    if cells is not None:
        select = re.compile(cells).search
        plan = [c for c in plan if select(f"{c[0]}/{c[2].shape}/{c[3]}")]
        if not plan:
            print(f"no cell matches --cells {cells!r}", file=log)
    # warm-up: compile numba kernels and import packages outside the timings (each learner with its small
    # test settings, which compile the same kernels, on the first loaded data set it runs on)
    first = next(iter(loaded.values()))[0] if loaded else None
    for lname, lspec in lspecs.items():
        if not any(c[3] == lname for c in plan):
            continue
        own = [c[0] for d, c in loaded.items() if lspec.datasets is None or d in lspec.datasets]
        if own:
            try:
                _warm_up(lspec, own[0].demos)
            except Exception as e:  # noqa: BLE001 - a learner that cannot run on the first data set is reported below
                print(f"warm-up of {lname!r} failed: {e}", file=log)
    first_name = next(iter(loaded), None)
    warm = [n for n, sp in lspecs.items() if (sp.datasets is None or first_name in sp.datasets)
            and any(c[3] == n for c in plan)]
    setup = None if scheduler is None else partial(_worker_setup, warm, first)
    try:
        per_cell, failures = run_cells(plan, partial(_cell_rows, quick=quick), scheduler, setup=setup,
                                       progress=progress, desc="sequences", file=log,
                                       name=lambda c: f"{c[0]}/{c[2].shape}/{c[3]}"), []
    except CellsFailedError as e:   # the other cells' rows are still written; the failed ones listed
        per_cell, failures = [r or [] for r in e.results], e.failures
        print(f"{e}\n(list in {out / 'sequences_failures.csv'})", file=log)
    rows = [r for cell_rows in per_cell for r in cell_rows]
    df = pd.DataFrame(rows, columns=COLUMNS)
    df.attrs["skipped"] = skipped
    df.attrs["fold_labels"] = {n: list(c[0].info["labels"]) for n, c in loaded.items()
                               if dspecs[n].protocol == "replay" and len(c) and "labels" in c[0].info}
    df.attrs["failures"] = failures
    write_failures(out / "sequences_failures.csv", failures)
    write_csv_atomic(df, out / "sequences.csv")
    write_csv_atomic(summarise(df), out / "sequences_summary.csv")
    for dname, cases in loaded.items():
        ran = set(df.learner[df.dataset == dname])
        if not ran:
            continue                         # no rows (--cells, or every learner restricted elsewhere): no plot
        shown = [n for n in (("fg", "mean") if quick else PLOT_LEARNERS) if n in ran]
        try:
            if dspecs[dname].protocol == "replay":
                plot_replay(out / f"sequences_{dname}.png", dname, dspecs[dname], cases[0],
                            [n for n in shown if not stores_sequences(get_learner(n))])
            else:
                plot_dataset(out / f"sequences_{dname}.png", dname, dspecs[dname], cases, shown)
        except Exception as e:  # noqa: BLE001 - a plot failure must not lose the table
            print(f"plot of {dname!r} failed: {e}", file=log)
    if any(c[0] == "pick-place" and c[3] == "fg" for c in plan) and not quick:
        ex = execute_pick_place(loaded["pick-place"][0], log=log)
        write_csv_atomic(ex, out / "pick_place_execution.csv")
        df.attrs["execution"] = ex.to_dict("records")   # records: pandas compares attrs, a DataFrame there breaks it
    return df


def _worker_setup(lnames, first):
    """Once per worker process: the anchors' learners registered, the kernels compiled (or loaded from cache)."""
    register_anchors()
    specs = registered_learners()
    for lname in lnames:
        if first is not None and lname in specs:
            try:
                _warm_up(specs[lname], first.demos)
            except Exception:  # noqa: BLE001, S110 - the same failure is reported by the client's warm-up
                pass


def _warm_up(spec, demos):
    """Fit and generate once with the learner's small ``test_params`` (the kernels compiled, the packages
    imported: a benchmark-sized warm-up would repeat the cell, a full MTRNN training for ``mtrnn``)."""
    spec.factory(**spec.test_params).fit(demos).generate(20)


def _cell_rows(cell, quick):
    """The rows of one (data set, shape, learner) cell: every fold and conditioning."""
    dname, spec, case, lname = cell
    rows = []
    learner0 = get_learner(lname)
    R = None
    fits = {}
    dims = list(case.demos.dims)
    cols = [dims.index(k) for k in (case.score_dims or dims)]
    for fold, key, train, ref, start, goal, cond in _cells(spec, case, learner0, quick):
        if key not in fits:
            sub = train()
            t = time.perf_counter()
            fits[key] = (get_learner(lname).fit(sub), time.perf_counter() - t)
        model, fit_s = fits[key]
        kw = ({"start": start} if cond == "start" else {"goal": goal} if cond == "goal"
              else {"context": int(fold)} if cond == "context" else {})
        t = time.perf_counter()
        g = model.generate(ref.shape[0], **kw)
        gen_s = time.perf_counter() - t
        gen = g[dims].to_numpy()
        env = None
        if spec.protocol == "envelope":
            if R is None:
                R = case.demos.resample(ref.shape[0])
            env = (R.min(axis=0)[:, cols], R.max(axis=0)[:, cols])
        rows.append(dict(dataset=dname, shape=case.shape, learner=lname, fold=fold, conditioning=cond,
                         **_score(ref[:, cols], gen[:, cols], env), fit_s=fit_s, generate_s=gen_s))
    return rows


def summarise(df: pd.DataFrame) -> pd.DataFrame:
    """Summarise the suite's rows.

    Parameters
    ----------
    df : pandas.DataFrame
        What :func:`run_sequences` returns.

    Returns
    -------
    pandas.DataFrame
        Per data set, learner and conditioning: the median over shapes of
        each shape's mean over folds, and the median fit and generate times
        per fold (s).
    """
    per_shape = df.groupby(["dataset", "learner", "conditioning", "shape"], sort=False).agg(
        nrmse=("nrmse", "mean"), dtw=("dtw", "mean"), inside_envelope=("inside_envelope", "mean"),
        fit_s=("fit_s", "median"), generate_s=("generate_s", "median"))
    s = per_shape.groupby(["dataset", "learner", "conditioning"], sort=False).median()
    s["n_shapes"] = per_shape.groupby(["dataset", "learner", "conditioning"], sort=False).size()
    return s.reset_index()


def per_sequence(df: pd.DataFrame, dataset: str = "dimitri", labels=None) -> pd.DataFrame:
    """One data set's NRMSE per fold (for ``"replay"``: per sequence) and learner, side by side.

    Parameters
    ----------
    df : pandas.DataFrame
        What :func:`run_sequences` returns (or ``sequences.csv`` read back).
    dataset : str
        The data set.
    labels : sequence of str, optional
        A name per fold index (default: ``df.attrs["fold_labels"][dataset]`` when present, else the folds).

    Returns
    -------
    pandas.DataFrame
        Index (learner, conditioning); one column per fold (its label), then ``mean`` and ``max`` over
        the folds; values in percent of each scored dimension's range (mean over the scored dimensions).
    """
    rows = df[df["dataset"] == dataset]
    if labels is None:
        labels = (df.attrs.get("fold_labels") or {}).get(dataset)
    folds = rows["fold"].astype(str)
    if labels is not None:
        folds = folds.map(lambda f: labels[int(f)] if f.isdigit() and int(f) < len(labels) else f)
    t = rows.assign(fold=folds).pivot_table(index=["learner", "conditioning"], columns="fold", values="nrmse",
                                            aggfunc="mean", sort=False) * 100.0
    order = [lab for lab in (labels or []) if lab in t.columns] + [c for c in t.columns if c not in (labels or [])]
    t = t[order]
    t["mean"] = t[order].mean(axis=1)
    t["max"] = t[order].max(axis=1)
    t.columns.name = None
    return t


#: The learned IKs the pick-and-place path is executed through: whole-workspace babbling, and babbling near the task
WORKSPACE_IK = {"n_states": 50, "n_samples": 40000, "seed": 1}
TASK_IK = {"n_states": 64, "n_samples": 150000, "margin": 0.15}
FEEDBACK_STEPS = 3   # closed-loop corrections from the measured hand
FEEDBACK_GAIN = 0.7


def execute_pick_place(case, log=sys.stderr, *, task_seeds=range(7), n_steps: int = 200) -> pd.DataFrame:
    """Execute the ``fg`` pick-and-place path through learned arm IKs, open and closed loop.

    The path generated by ``fg`` from every demonstration goes through two
    learned IKs (``ArmIK(structure="decoupled")``): one from motor babbling
    over the whole workspace (``WORKSPACE_IK``: K = 50, 40,000 samples), one
    from babbling within ``TASK_IK["margin"]`` rad of the demonstrations'
    joints as that first IK estimates them (K = 64, 150,000 samples,
    :func:`~fgkin_robots.sequences.execution.babble_near`, one row per seed in
    ``task_seeds``). Each is executed open loop and closed
    loop (the hand measured, the target corrected ``FEEDBACK_STEPS`` times
    with gain ``FEEDBACK_GAIN``). Reached positions come from the analytic FK.

    Parameters
    ----------
    case : SequenceCase
        The pick-and-place case (dimensions x, y in cm, alpha in rad).
    log : text stream
        Unused (the signature of the suite's extras).
    task_seeds : sequence of int
        Babbling seeds of the task IK (one IK each).
    n_steps : int
        Steps of the common phase grid the path and the demonstrations are compared on.

    Returns
    -------
    pandas.DataFrame
        One row per IK and execution: ``ik``, ``babble_seed``, ``execution``
        (``"open loop"`` or ``"closed loop (hand measured)"``),
        ``feedback_steps``, the columns of
        :func:`~fgkin_robots.sequences.execution.spread_scores` and ``fit_s``
        (the IK's fit, s).
    """
    from .kinematics import PlanarArm
    from .models import ArmIK
    from .sequences.execution import babble_near, execute_path, spread_scores

    arm = PlanarArm()
    path = get_learner("fg").fit(case.demos).generate(n_steps)[["x", "y", "alpha"]].to_numpy()
    R = case.demos.resample(n_steps)
    rows = []

    def run(name, seed, ik, fit_s):
        for steps in (0, FEEDBACK_STEPS):
            _, reached = execute_path(arm, ik, path, feedback_steps=steps, gain=FEEDBACK_GAIN)
            rows.append({"ik": name, "babble_seed": seed,
                         "execution": "open loop" if steps == 0 else "closed loop (hand measured)",
                         "feedback_steps": steps, **spread_scores(reached[:, :2], path[:, :2], R[:, :, :2]),
                         "fit_s": fit_s})

    t = time.perf_counter()
    ws = ArmIK(n_states=WORKSPACE_IK["n_states"], structure="decoupled").fit(
        arm.babble(WORKSPACE_IK["n_samples"], seed=WORKSPACE_IK["seed"]))
    run(f"workspace, K={WORKSPACE_IK['n_states']}, {WORKSPACE_IK['n_samples']} samples", WORKSPACE_IK["seed"], ws,
        time.perf_counter() - t)
    demo_joints = np.asarray(ws.predict(np.vstack(list(case.demos))))   # where the task is, as the robot knows it
    del ws
    for s in task_seeds:   # one task IK at a time (each holds three K^4 tables)
        t = time.perf_counter()
        bab = babble_near(arm, demo_joints, TASK_IK["n_samples"], margin=TASK_IK["margin"], seed=s)
        ik = ArmIK(n_states=TASK_IK["n_states"], structure="decoupled").fit(bab)
        run(f"task, K={TASK_IK['n_states']}, {TASK_IK['n_samples']} samples within {TASK_IK['margin']} rad", s, ik,
            time.perf_counter() - t)
        del ik
    return pd.DataFrame(rows)


def _band_polygon(xy, sd):
    """A +-1 std tube around a 2-D path: offsets along the normal by the std projected on it."""
    d = np.gradient(xy, axis=0)
    nrm = np.column_stack([-d[:, 1], d[:, 0]])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    w = np.sqrt((sd[:, 0] * nrm[:, 0]) ** 2 + (sd[:, 1] * nrm[:, 1]) ** 2)
    a, b = xy + nrm * w[:, None], xy - nrm * w[:, None]
    return np.vstack([a, b[::-1]])


def plot_dataset(path, name, spec, cases, learners):
    """Plot the demonstrations, each learner's generated mean (fit on every demonstration) and fg's +-1 std band.

    Parameters
    ----------
    path : str or path-like
        The PNG file.
    name : str
        The data set's name (title).
    spec : DatasetSpec
        The data set's entry (``plot`` chooses x-y panels or one panel per dimension).
    cases : sequence of SequenceCase
        The cases plotted.
    learners : sequence of str
        Registered learners to fit and draw.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = dict(zip(PLOT_LEARNERS, ("C3", "C0", "C2", "C1", "C4", "C5")))
    learners = sorted(learners, key=lambda n: n == "fg")          # fg drawn last, on top of the others
    if spec.plot == "xy":
        n = len(cases)
        cols = min(n, 6)
        rows = -(-n // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(2.8 * cols, 2.8 * rows), squeeze=False)
        for ax, case in zip(axes.ravel(), cases):
            d = case.demos
            for a in d:
                ax.plot(a[:, 0], a[:, 1], color="0.6", lw=0.7)
            if case.truth is not None:
                ax.plot(case.truth[:, 0], case.truth[:, 1], "k--", lw=0.8, label="truth")
            for lname in learners:
                g = get_learner(lname).fit(d).generate()
                xy = g[list(d.dims)].to_numpy()
                if lname == "fg" and f"{d.dims[0]}_std" in g:
                    sd = g[[f"{k}_std" for k in d.dims]].to_numpy()
                    ax.fill(*_band_polygon(xy, sd).T, color=colours[lname], alpha=0.25, lw=0)
                ax.plot(xy[:, 0], xy[:, 1], color=colours.get(lname, "k"), lw=1.1, label=lname)
            ax.set_title(case.shape, fontsize=8)
            ax.set_xlabel(f"{d.dims[0]} ({case.units})", fontsize=7)
            ax.set_ylabel(f"{d.dims[1]} ({case.units})", fontsize=7)
            ax.tick_params(labelsize=6)
            ax.set_aspect("equal", adjustable="datalim")
        for ax in axes.ravel()[len(cases):]:
            ax.axis("off")
        if axes.ravel()[0].get_legend_handles_labels()[0]:
            axes.ravel()[0].legend(fontsize=6)
    else:
        case = cases[0]
        d = case.demos
        units = [u.strip() for u in case.units.split(",")]
        fig, axes = plt.subplots(1, d.n_dims, figsize=(4 * d.n_dims, 3.2), squeeze=False)
        generated = {lname: get_learner(lname).fit(d).generate() for lname in learners}
        for j, ax in enumerate(axes[0]):
            for i, a in enumerate(d):
                ax.plot(d.phase(i), a[:, j], color="0.6", lw=0.7)
            for lname, g in generated.items():
                col = d.dims[j]
                if lname == "fg" and f"{col}_std" in g:
                    ax.fill_between(g.phase, g[col] - g[f"{col}_std"], g[col] + g[f"{col}_std"],
                                    color=colours[lname], alpha=0.25, lw=0)
                ax.plot(g.phase, g[col], color=colours.get(lname, "k"), lw=1.1, label=lname)
            unit = units[j] if len(units) == d.n_dims else units[0]   # one unit per dimension, or one for all
            ax.set_xlabel("phase s (0..1)")
            ax.set_ylabel(f"{d.dims[j]} ({unit})")
        if axes[0, 0].get_legend_handles_labels()[0]:
            axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{name}: {spec.description}", fontsize=9)
    fig.tight_layout()
    tmp = Path(str(path) + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


def plot_replay(path, name, spec, case, learners, sequences=None):
    """Plot a ``"replay"`` data set: per sequence, its scored dimensions against time, the repetitions the
    per-sequence learners are fitted on, the reference and each learner's generation.

    Parameters
    ----------
    path : str or path-like
        The PNG file.
    name : str
        The data set's name (title).
    spec : DatasetSpec
        The data set's entry.
    case : SequenceCase
        Its case (``info["repetitions"]``, ``info["labels"]``, ``score_dims``).
    learners : sequence of str
        Registered learners that store one movement, fitted on each sequence's repetitions and drawn
        (unconditioned).
    sequences : sequence of int, optional
        The sequences drawn (default: those with repetitions whose label ends in ``centre``, else the first).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = case.demos
    reps = case.info.get("repetitions", {})
    labels = case.info.get("labels") or [str(i) for i in range(d.n_demos)]
    if sequences is None:
        sequences = [i for i in sorted(reps) if labels[i].endswith("centre")] or sorted(reps)[:1] or [0]
    dims = list(case.score_dims or d.dims)
    cols = [list(d.dims).index(k) for k in dims]
    colours = dict(zip(PLOT_LEARNERS, ("C3", "C0", "C2", "C1", "C4", "C5")))
    fig, axes = plt.subplots(len(sequences), len(dims), figsize=(2.1 * len(dims), 2.0 * len(sequences) + 0.6),
                             squeeze=False, sharex="row")
    for r, i in enumerate(sequences):
        gens = {n: get_learner(n).fit(reps[i]).generate(d.lengths[i])[dims].to_numpy() for n in learners
                if i in reps}
        t = d.times[i] - d.times[i][0]
        for c, (j, dim) in enumerate(zip(cols, dims)):
            ax = axes[r, c]
            for k, a in enumerate(reps.get(i, [])):
                ax.plot(np.linspace(0, t[-1], len(a)), a[:, j], color="0.75", lw=0.6,
                        label="repetitions (phase-scaled)" if k == 0 else None)
            ax.plot(t, d[i][:, j], color="k", lw=1.0, label="reference (scored against)")
            for n, g in gens.items():
                ax.plot(t, g[:, c], color=colours.get(n, "C7"), lw=1.0, ls="--", label=n)
            ax.set_title(f"{labels[i]}: {dim}", fontsize=7)
            ax.tick_params(labelsize=6)
            if r == len(sequences) - 1:
                ax.set_xlabel("time (s)", fontsize=7)
            if c == 0:
                ax.set_ylabel(f"angle ({case.units or 'data units'})", fontsize=7)
    axes[0, 0].legend(fontsize=5)
    fig.suptitle(f"{name}: {spec.description}\n(the MTRNN's generations: benchmarks/train_mtrnn.py)", fontsize=8)
    fig.tight_layout()
    tmp = Path(str(path) + ".tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)


def main_suite(quick: bool = False, out: str | Path = "bench_out", seed: int = 0, scheduler=None,
               cells: str | None = None) -> int:
    """Run the suite and print its summary table (the ``--suite sequences`` part of ``fgkin-bench``).

    Parameters
    ----------
    quick : bool
        The quick sweep (see :func:`run_sequences`).
    out : str or path-like
        Output folder.
    seed : int
        Passed to :func:`run_sequences`.
    scheduler : str, optional
        Dask scheduler for the cells (see :func:`run_sequences`).
    cells : str, optional
        Regular expression over the cells' names ``dataset/shape/learner`` (see :func:`run_sequences`).

    Returns
    -------
    int
        The exit status (0).
    """
    t0 = time.perf_counter()
    df = run_sequences(quick, out, seed, scheduler=scheduler, cells=cells)
    s = summarise(df)
    with pd.option_context("display.width", 200, "display.max_rows", 300, "display.float_format", "{:.4f}".format):
        print("Sequence learners: NRMSE (fraction of each dimension's range, mean over dimensions), median over "
              "shapes of the mean over folds; DTW in data units; fit / generate: median s per fold")
        print(s.to_string(index=False, na_rep="-"))
    for dname in (df.attrs.get("fold_labels") or {}):
        if (df["dataset"] == dname).any():
            scored = "arm joints" if dname == "dimitri" else "scored dimensions"
            with pd.option_context("display.width", 250, "display.float_format", "{:.2f}".format):
                print(f"\n{dname}: NRMSE per sequence (% of each {scored[:-1]}'s range, mean over the {scored}); "
                      f"context: the MTRNN from its learned initial state (semi-closed loop); none / start: fitted "
                      f"on that sequence's repetitions, unconditioned / from its first sample")
                print(per_sequence(df, dname).to_string(na_rep="-"))
    ex = pd.DataFrame(df.attrs.get("execution") or [])
    if len(ex):
        cols = ["ik", "babble_seed", "execution", "within_spread", "max_dev_cm", "max_excess_cm", "ik_rmse_cm",
                "fit_s"]
        with pd.option_context("display.width", 200, "display.float_format", "{:.3f}".format):
            print(f"\npick-place (task space): the fg path executed through learned ArmIKs (decoupled), reached "
                  f"positions from the analytic FK; within_spread: fraction of steps no farther from the demos' "
                  f"mean path than the farthest demo (spread {ex['min_spread_cm'].iloc[0]:.2f}-"
                  f"{ex['max_spread_cm'].iloc[0]:.2f} cm; the generated path itself is inside it by "
                  f"{ex['path_margin_cm'].iloc[0]:.3f} cm at its closest); max_excess_cm <= 0: inside on every step")
            print(ex[cols].to_string(index=False))
    if df.attrs.get("skipped"):
        print(f"skipped data sets: {', '.join(df.attrs['skipped'])}")
    print(f"\nwrote {out}/sequences.csv, {out}/sequences_summary.csv, plots; total {time.perf_counter() - t0:.1f} s")
    failures = df.attrs.get("failures")
    if failures:
        print(f"{len(failures)} cells FAILED (listed in {out}/sequences_failures.csv):")
        for f in failures:
            print(f"  {f}")
        return 1
    return 0
