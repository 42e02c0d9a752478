"""fgkin-bench --suite sequences on a small restricted run: files, columns, protocols."""

import numpy as np
import pandas as pd
import pytest

from fgkin_robots.bench import main
from fgkin_robots.bench_sequences import COLUMNS, run_sequences, summarise
from fgkin_robots.sequences.metrics import nrmse


def test_sequence_suite_writes_table_summary_and_plots(tmp_path):
    df = run_sequences(True, tmp_path, learners=["mean", "mean-start-fade", "fg"],
                       datasets=["rectangle", "pick-place-joints"], progress=False)
    assert list(df.columns) == COLUMNS
    assert np.isfinite(df.swept_area).all() and (df.swept_area >= 0).all()   # trajectory_metrics' every metric
    saved = pd.read_csv(tmp_path / "sequences.csv")
    assert len(saved) == len(df) and set(saved.learner) == {"mean", "mean-start-fade", "fg"}
    assert (tmp_path / "sequences_rectangle.png").stat().st_size > 1000
    assert (tmp_path / "sequences_pick-place-joints.png").stat().st_size > 1000
    rect = df[df.dataset == "rectangle"].set_index("learner")
    # the truth protocol: the mean's error is the noise of 5 demos (0.5 cm / sqrt(5) over the 20 cm range)
    assert abs(rect.loc["mean", "nrmse"] - 0.5 / np.sqrt(5) / 20) < 0.002
    pp = df[df.dataset == "pick-place-joints"]
    assert set(pp.conditioning) == {"none", "start"} and pp.inside_envelope.notna().all()
    assert set(pp[pp.learner == "mean"].conditioning) == {"none"}  # the plain mean cannot take a start
    s = summarise(df)
    assert {"dataset", "learner", "conditioning", "nrmse", "fit_s", "generate_s", "n_shapes"} <= set(s.columns)
    assert not list(tmp_path.glob("*.tmp*"))  # outputs written atomically


def test_cli_suite_option(tmp_path, monkeypatch, capsys):
    import fgkin_robots.bench_sequences as bs

    calls = {}

    def fake(quick, out, seed, scheduler=None, cells=None):
        calls["args"] = (quick, out, seed, cells)
        return 0

    monkeypatch.setattr(bs, "main_suite", fake)
    assert main(["--suite", "sequences", "--quick", "--out", str(tmp_path)]) == 0
    assert calls["args"] == (True, str(tmp_path), 0, None)
    assert main(["--suite", "sequences", "--seed", "3", "--cells", "rect.*/mean$", "--out", str(tmp_path)]) == 0
    assert calls["args"] == (False, str(tmp_path), 3, "rect.*/mean$")   # both reach the sequence suite


def test_seed_and_cells_select_the_data_and_the_cells(tmp_path):
    from fgkin_robots.sequences.pick_place import noisy_rectangle_demos

    kw = dict(learners=["mean", "mean-start"], datasets=["rectangle", "pick-place"], progress=False,
              log=__import__("io").StringIO(), cells="rectangle/.*/mean$")
    a = run_sequences(True, tmp_path / "a", 0, **kw)
    b = run_sequences(True, tmp_path / "b", 1, **kw)
    # only the matching cell ran, and only its data set was plotted
    assert set(zip(a.dataset, a.learner)) == {("rectangle", "mean")} == set(zip(b.dataset, b.learner))
    assert (tmp_path / "a" / "sequences_rectangle.png").exists()
    assert not (tmp_path / "a" / "sequences_pick-place.png").exists()
    # the seed is the rectangle's noise: the row is the mean learner's error on the demonstrations of that seed
    from fgkin_robots.sequences import get_learner

    for df, seed in ((a, 0), (b, 1)):
        d, truth = noisy_rectangle_demos(5, 0.5, seed=seed)
        gen = get_learner("mean").fit(d).generate(truth.shape[0])[["x", "y"]].to_numpy()
        assert df.nrmse.iloc[0] == pytest.approx(nrmse(truth, gen), rel=1e-9)
    assert a.nrmse.iloc[0] != b.nrmse.iloc[0]


def test_a_failing_learner_is_listed_and_the_other_rows_are_written(tmp_path, monkeypatch):
    import fgkin_robots.sequences.base as base

    mean_cls = type(base.get_learner("mean"))

    class Boom(mean_cls):
        def fit(self, demos):
            raise ArithmeticError("injected failure")

    monkeypatch.setitem(base._REGISTRY, "boom", base.LearnerSpec("boom", Boom, {}, None))
    (tmp_path / "sequences_failures.csv").write_text("from an older run\n")
    df = run_sequences(True, tmp_path, learners=["mean", "boom"], datasets=["rectangle", "pick-place-joints"],
                       progress=False, log=__import__("io").StringIO())
    saved = pd.read_csv(tmp_path / "sequences.csv")
    assert len(saved) == len(df) > 0 and set(saved.learner) == {"mean"}
    f = pd.read_csv(tmp_path / "sequences_failures.csv")
    assert sorted(f.cell) == sorted(x.name for x in df.attrs["failures"]) and len(f) == 2
    assert all(c.endswith("/boom") for c in f.cell) and {c.split("/")[0] for c in f.cell} == {
        "rectangle", "pick-place-joints"}
    assert set(f.error) == {"ArithmeticError"} and set(f.message) == {"injected failure"}
    assert not list(tmp_path.glob("*.tmp*"))
    run_sequences(True, tmp_path, learners=["mean"], datasets=["rectangle"], progress=False)
    assert not (tmp_path / "sequences_failures.csv").exists()
