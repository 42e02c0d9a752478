"""The benchmark's "replay" protocol (Dimitri's nine gestures): every learner has rows, scored the same way."""

import numpy as np
import pytest

from fgkin import DataError
from fgkin_robots.sequences import base, get_learner, register_learner, registered_learners
from fgkin_robots.sequences.base import trajectory_nrmse

ARM = list(range(8))   # the arm joints are the first 8 of the 10 dimensions


def test_repetitions_are_the_same_gestures_with_their_own_variability():
    from fgkin_robots.dimitri import DIMS, dimitri_gestures, dimitri_repetitions
    from fgkin_robots.sequences.metrics import dtw_distance

    d0, d1, d2 = (dimitri_gestures(s) for s in (0, 1, 2))
    r4 = dimitri_repetitions(4, [0, 1, 2])
    assert r4.dims == DIMS and r4.n_demos == 3
    for k, d in enumerate((d0, d1, d2)):   # repetition k is sequence 4 of seed k (the nine are drawn in order)
        assert np.array_equal(r4[k], d[4])
    assert not np.array_equal(d0[4], d1[4]) and d0.lengths != d1.lengths   # own noise and timing per seed
    for d in (d1, d2):
        for i in range(9):
            # the same gesture: nearest (DTW over the 10 angles, the neck showing the cube's place) to its own
            # sequence of seed 0, by a margin, and the cube at the same place (neck pan at the start)
            dist = np.array([dtw_distance(d0[j], d[i]) for j in range(9)])
            assert np.argmin(dist) == i and np.sort(dist)[1] > 1.5 * dist[i], (i, dist)
            assert abs(d[i][:5, 8].mean() - d0[i][:5, 8].mean()) < 0.02
    with pytest.raises(DataError, match="sequence must be an index"):
        dimitri_repetitions(9, [0])
    with pytest.raises(DataError, match="no seed"):
        dimitri_repetitions(0, [])


def test_score_dims_must_name_dimensions():
    from fgkin_robots.sequences import Demonstrations, SequenceCase

    demos = Demonstrations([np.zeros((4, 2)), np.ones((4, 2))], dims=["x", "y"])
    assert SequenceCase("c", demos, score_dims=["y"]).score_dims == ("y",)
    with pytest.raises(DataError, match=r"score_dims \['z'\]"):
        SequenceCase("c", demos, score_dims=["x", "z"])


def test_dimitri_cells_exist_for_every_registered_learner():
    from fgkin_robots.bench_sequences import _cells, stores_sequences
    from fgkin_robots.sequences import get_dataset, load_dataset
    from fgkin_robots.sequences.anchors import register_anchors

    register_anchors()
    spec = get_dataset("dimitri")
    [case] = load_dataset("dimitri", quick=True)
    assert case.score_dims == tuple(case.demos.dims[:8]) and sorted(case.info["repetitions"]) == [0]
    for name, lspec in registered_learners().items():
        assert lspec.datasets is None or "dimitri" in lspec.datasets, name
        learner = get_learner(name)
        cells = list(_cells(spec, case, learner, True))
        if stores_sequences(learner):   # the MTRNN: fitted once on the nine, each from its own context
            assert name == "mtrnn" and [c[0] for c in cells] == [str(i) for i in range(9)]
            assert {c[-1] for c in cells} == {"context"} and {c[1] for c in cells} == {"all"}
        else:                           # fitted per sequence on its repetitions
            assert {c[0] for c in cells} == {"0"}
            assert [c[-1] for c in cells] == ["none"] + (["start"] if "start" in learner.supports else [])
            assert cells[0][2]() is case.info["repetitions"][0]
        for c in cells:                 # every learner scored against the same reference: demonstration i
            assert c[3] is case.demos[int(c[0])]
    assert not stores_sequences(get_learner("drama"))   # its context is a perturbation, not a sequence
    # the per-sequence folds are the sequences that have repetitions (all nine in a full run)
    from fgkin_robots.sequences import Demonstrations, SequenceCase

    rng = np.random.default_rng(3)
    seqs = Demonstrations([rng.normal(size=(6, 2)) for _ in range(4)], dims=["a", "b"])
    reps = {k: Demonstrations([seqs[k] + 0.01 * rng.normal(size=(6, 2)) for _ in range(3)], dims=["a", "b"])
            for k in (1, 3)}
    fake = SequenceCase("s", seqs, info={"repetitions": reps})
    cells = list(_cells(spec, fake, get_learner("fg"), False))
    assert [(c[0], c[-1]) for c in cells] == [("1", "none"), ("1", "start"), ("3", "none"), ("3", "start")]
    assert [c[2]() for c in cells[::2]] == [reps[1], reps[3]] and cells[2][3] is seqs[3]
    assert np.array_equal(cells[3][4], seqs[3][0])   # the start given is the reference's first sample


#: on top of the test settings: the MTRNN with the neck angles from the environment (the semi-closed loop the
#: benchmark runs) and fewer epochs
OVERRIDES = {"mtrnn": {"env_dims": ("pan", "tilt"), "n_epochs": 10}}


def _register_test_versions():
    """Every registered learner once more under "<name>@test" with its small test settings."""
    names = []
    for name, spec in registered_learners().items():
        params = {**spec.test_params, **OVERRIDES.get(name, {})}
        register_learner(f"{name}@test", lambda spec=spec, params=params, **kw: spec.factory(**{**params, **kw}),
                         datasets=spec.datasets)
        names.append(f"{name}@test")
    return names


def test_every_learner_runs_on_dimitri_scored_by_one_function(tmp_path, monkeypatch):
    import fgkin_robots.bench_sequences as bs
    from fgkin_robots.dimitri import dimitri_gesture_labels, dimitri_gestures, dimitri_repetitions
    from fgkin_robots.sequences.anchors import register_anchors

    register_anchors()
    calls = []
    score = bs._score

    def spy(ref, gen, envelope=None):
        calls.append(ref.shape[1])
        return score(ref, gen, envelope)

    monkeypatch.setattr(bs, "_score", spy)
    names = _register_test_versions()
    try:
        df = bs.run_sequences(True, tmp_path, learners=names, datasets=["dimitri"], progress=False,
                              log=__import__("io").StringIO())
        mtrnn = get_learner("mtrnn@test").fit(dimitri_gestures(0))
    finally:
        for n in names:
            base._REGISTRY.pop(n)
    assert not df.attrs["failures"]
    assert set(df.learner) == set(names)   # every registered learner has rows
    assert len(calls) == len(df) and set(calls) == {8}   # one scorer for every row, on the 8 arm joints
    assert df[["nrmse", "rmse", "dtw", "frechet", "swept_area"]].notna().all().all()
    assert (tmp_path / "sequences_dimitri.png").stat().st_size > 1000
    # a row is the learner's generation against demonstration i of seed 0, on the arm joints only
    demos = dimitri_gestures(0)
    ref = demos[0]
    fg = get_learner("fg", **registered_learners()["fg"].test_params).fit(dimitri_repetitions(0, range(5)))
    for cond, kw in (("none", {}), ("start", {"start": ref[0]})):
        gen = fg.generate(len(ref), **kw)[list(demos.dims)].to_numpy()
        row = df[(df.learner == "fg@test") & (df.conditioning == cond)].iloc[0]
        assert row["nrmse"] == pytest.approx(trajectory_nrmse(ref[:, ARM], gen[:, ARM]), rel=1e-9)
    m_rows = df[df.learner == "mtrnn@test"]
    assert sorted(m_rows["fold"].astype(int)) == list(range(9)) and set(m_rows["conditioning"]) == {"context"}
    for i in (0, 4, 8):
        # the MTRNN: its generation from learned state i (neck angles from demonstration i) against demonstration i
        gen = mtrnn.generate(demos.lengths[i], context=i)[list(demos.dims)].to_numpy()
        row = m_rows[m_rows["fold"].astype(int) == i].iloc[0]
        assert row["nrmse"] == pytest.approx(trajectory_nrmse(demos[i][:, ARM], gen[:, ARM]), rel=1e-9)
    # the table per sequence: the MTRNN's nine, the others' first (quick); a row per learner and conditioning
    assert df.attrs["fold_labels"]["dimitri"] == dimitri_gesture_labels()
    table = bs.per_sequence(df)
    assert list(table.columns) == dimitri_gesture_labels() + ["mean", "max"]
    assert len(table) == len(df.groupby(["learner", "conditioning"]))
    assert table.loc[("mtrnn@test", "context"), "B-up"] == pytest.approx(100 * m_rows[m_rows.fold == "4"].nrmse.iloc[0])
    assert table.loc[("mtrnn@test", "context"), "max"] == pytest.approx(100 * m_rows.nrmse.max())
    assert table.loc[("fg@test", "none")].notna().sum() == 3   # A-centre, mean, max


def test_quick_leaves_out_the_skipped_cells_unless_asked(tmp_path, monkeypatch):
    import fgkin_robots.bench_sequences as bs

    assert ("dimitri", "promp-20") in bs.QUICK_SKIP_CELLS   # ProMP's 4-6 s fit on the 10 dimensions
    monkeypatch.setattr(bs, "QUICK_SKIP_CELLS", (("dimitri", "mean-start"),))
    kw = dict(datasets=["dimitri"], progress=False, log=__import__("io").StringIO(), cells=r"/mean(-start)?$")
    assert set(bs.run_sequences(True, tmp_path / "a", **kw).learner) == {"mean"}
    # named, it runs
    assert set(bs.run_sequences(True, tmp_path / "c", learners=["mean-start"], **kw).learner) == {"mean-start"}
