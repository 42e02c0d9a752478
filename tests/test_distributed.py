"""Dask scale-out on a 2-worker LocalCluster (processes): the same answers as one process.

Sweeps (the sequence suite and kinematics cells), batched inference of 100,000 rows, EM with the E-step over
partitions, cells that raise or whose worker dies.
"""

import io
import os

import numpy as np
import pandas as pd
import pytest

distributed = pytest.importorskip("distributed")
dd = pytest.importorskip("dask.dataframe")

import fgkin  # noqa: E402
from fgkin.distributed import fit_em_dask, infer_dask  # noqa: E402
from fgkin.em import SharedGroup  # noqa: E402
from fgkin_robots.cluster import CellsFailedError, predict_dask, run_cells  # noqa: E402


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0")
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


# ----------------------------------------------------------------------------- sweeps
def test_sequence_sweep_rows_equal_the_local_run(client, tmp_path):
    from fgkin_robots.bench_sequences import run_sequences

    kw = dict(learners=["mean", "fg"], datasets=["rectangle", "pick-place-joints"],
              progress=False)
    local = run_sequences(True, tmp_path / "local", **kw)
    dist = run_sequences(True, tmp_path / "dask", scheduler=client, **kw)
    cols = [c for c in local.columns if c not in ("fit_s", "generate_s")]   # timings differ, nothing else
    assert len(local) >= 5
    # equal to the last bits: a worker process's BLAS may round a reduction one ulp differently (seen once in CI)
    pd.testing.assert_frame_equal(local[cols], dist[cols], check_exact=False, rtol=1e-12, atol=0)
    saved = pd.read_csv(tmp_path / "dask" / "sequences.csv")
    pd.testing.assert_frame_equal(saved[cols], pd.read_csv(tmp_path / "local" / "sequences.csv")[cols])
    assert (tmp_path / "dask" / "sequences_rectangle.png").stat().st_size > 1000
    assert not list((tmp_path / "dask").glob("*.tmp*"))


# the kinematics suite: a subset covering models passed between cells (knn+fk and knn+ll use the knn and the
# refined K = 50 models, fg-decoupled+ll the BP model, all made on the workers) and a plot, with smaller arm models;
# the whole --quick run is the slow variant
KIN_CELLS = r"^(arm/(knn|fg-decoupled)(\+fk|\+ll)?/K=(0|50)|omnibot/fg/K=15)/noise=0/"


def _same_outputs(a, b, n_pred):
    timing = ["fit_s", "predict_s"]
    ra, rb = pd.read_csv(a / "results.csv"), pd.read_csv(b / "results.csv")
    assert len(ra) > 0 and list(ra.columns) == list(rb.columns)
    pd.testing.assert_frame_equal(ra.drop(columns=timing), rb.drop(columns=timing), check_exact=False, rtol=1e-12,
                                  atol=0)
    pa = sorted(p.name for p in (a / "predictions").glob("*.csv"))
    assert pa == sorted(p.name for p in (b / "predictions").glob("*.csv")) and len(pa) == n_pred
    for name in pa:
        pd.testing.assert_frame_equal(pd.read_csv(a / "predictions" / name), pd.read_csv(b / "predictions" / name),
                                      check_exact=False, rtol=1e-12, atol=0)
    assert sorted(p.name for p in a.glob("*.png")) == sorted(p.name for p in b.glob("*.png"))
    for d in (a, b):
        assert not list(d.rglob(".*.tmp*")) and not (d / "failures.csv").exists()
    return ra


def test_kinematics_cells_on_the_cluster_equal_the_local_run(client, tmp_path, monkeypatch):
    from fgkin_robots import bench
    from fgkin_robots.models import ArmIK

    def small_arm_ik(K, *args, **kw):   # defined here: sent to the workers by value
        return ArmIK(12, *args, **kw)

    class SmallArm(bench.PlanarArm):   # 20,000 babbling samples
        def babble(self, n, **kw):
            return super().babble(min(n, 20_000), **kw)

    monkeypatch.setattr(bench, "ArmIK", small_arm_ik)
    monkeypatch.setattr(bench, "PlanarArm", SmallArm)
    local = bench.run(True, tmp_path / "local", log=io.StringIO(), cells=KIN_CELLS)
    dist = bench.run(True, tmp_path / "dask", log=io.StringIO(), scheduler=client, cells=KIN_CELLS)
    assert local.attrs["failures"] == [] and dist.attrs["failures"] == []
    rows = _same_outputs(tmp_path / "local", tmp_path / "dask", n_pred=7)
    cells = rows[rows.model != "closed-form"].groupby(["robot", "model", "n_states", "noise"]).size()
    assert len(cells) == 7 and ("arm", "knn+fk", 0, 0.0) in cells.index   # made from two other cells' models
    assert ("arm", "knn+ll", 0, 0.0) in cells.index and ("arm", "fg-decoupled+ll", 50, 0.0) in cells.index
    refined = pd.read_csv(tmp_path / "dask" / "predictions" / "arm_knn+fk_K0_noise0.csv")
    knn = pd.read_csv(tmp_path / "dask" / "predictions" / "arm_knn_K0_noise0.csv")
    assert np.abs(refined.theta2_pred - knn.theta2_pred).median() > 1e-4   # the refinement moved the kNN answers
    assert (tmp_path / "dask" / "arm_ik_refined_theta2.png").stat().st_size > 1000
    assert not (tmp_path / "dask" / "rectangle.csv").exists()   # its Markov cell was not selected


@pytest.mark.slow
def test_kinematics_quick_run_on_the_cluster_equals_the_local_run(client, tmp_path):
    from fgkin_robots import bench

    local = bench.run(True, tmp_path / "local", log=io.StringIO())
    dist = bench.run(True, tmp_path / "dask", log=io.StringIO(), scheduler=client)
    _same_outputs(tmp_path / "local", tmp_path / "dask", n_pred=bench.n_cells(True))
    assert dist.attrs["rectangle"] == pytest.approx(local.attrs["rectangle"], rel=1e-12)
    for f in ("rectangle.csv", "rectangle_error.csv"):
        pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "local" / f), pd.read_csv(tmp_path / "dask" / f),
                                      check_exact=False, rtol=1e-12, atol=0)
    assert len(list((tmp_path / "dask").glob("*.png"))) == 5


@pytest.mark.parametrize("where", ["local", "dask"])
def test_a_failing_kinematics_cell_is_named_and_the_others_are_written(client, tmp_path, monkeypatch, capsys, where):
    from fgkin_robots import bench
    from fgkin_robots.models import ArmIK

    class FailingRefinedIK(ArmIK):   # defined here: sent to the workers by value
        def fit(self, X, y=None):
            if self.refine:
                raise FloatingPointError("injected failure")
            return super().fit(X, y)

    monkeypatch.setattr(bench, "ArmIK", FailingRefinedIK)
    (tmp_path / "predictions").mkdir()
    (tmp_path / "predictions" / "arm_fg-decoupled+fk_K50_noise0.csv").write_text("from an older run\n")
    cells = r"^(arm/(knn|knn\+fk|fg-decoupled\+fk)|omnibot/fg/K=15)/.*noise=0/"
    failed = ["arm/fg-decoupled+fk/K=50/noise=0/seed=0", "arm/knn+fk/K=0/noise=0/seed=0"]
    if where == "local":   # through the command line: a summary line per failure, exit code 1
        assert bench.main(["--quick", "--out", str(tmp_path), "--cells", cells]) == 1
        out = capsys.readouterr().out
        assert "2 cells FAILED" in out and f"{failed[0]}: FloatingPointError: injected failure" in out
    else:
        df = bench.run(True, tmp_path, log=io.StringIO(), scheduler=client, cells=cells)
        assert [x.name for x in df.attrs["failures"]] == failed
    f = pd.read_csv(tmp_path / "failures.csv")
    assert list(f.cell) == failed
    assert list(f.error) == ["FloatingPointError", "RuntimeError"]
    assert f.message[0] == "injected failure"
    assert f.message[1] == "not run: it needs arm/fg-decoupled+fk/K=50/noise=0/seed=0, which failed"
    rows = pd.read_csv(tmp_path / "results.csv")   # the cells that ran, and the closed-form rows
    ran = rows[rows.model != "closed-form"]
    assert sorted(set(zip(ran.robot, ran.model))) == [("arm", "knn"), ("omnibot", "fg")] and len(ran) == 6
    assert {p.name for p in (tmp_path / "predictions").glob("*.csv")} == {
        "arm_knn_K0_noise0.csv", "omnibot_fg_K15_noise0.csv", "arm_fg-decoupled+fk_K50_noise0.csv"}
    assert (tmp_path / "predictions" / "arm_fg-decoupled+fk_K50_noise0.csv").read_text() == "from an older run\n"
    assert len(pd.read_csv(tmp_path / "predictions" / "arm_knn_K0_noise0.csv")) == 1000
    assert not list(tmp_path.rglob(".*.tmp*"))
    # the same run without the failure: failures.csv goes
    monkeypatch.setattr(bench, "ArmIK", ArmIK)
    bench.run(True, tmp_path, log=io.StringIO(), cells=r"^omnibot/fg/K=15/noise=0/")
    assert not (tmp_path / "failures.csv").exists()


def _small_model(rng):
    x = fgkin.PopulationCode("x", 0.0, 1.0, 7)
    g = fgkin.FactorGraph([x])
    g.add_variable("a", 3, labels=["lo", "mid", "hi"])
    g.add_variable("b", 2)
    g.add_factor(["x", "a"], rng.uniform(0.1, 1, (7, 3)))
    g.add_factor(["a", "b"], rng.uniform(0.1, 1, (3, 2)))
    return g


def test_batched_inference_of_100k_rows_equals_the_local_call(client):
    rng = np.random.default_rng(14)
    g = _small_model(rng)
    n = 100_000
    df = pd.DataFrame({"x": rng.uniform(0, 1, n), "a": rng.choice(np.array(["lo", "mid", "hi", None], object), n),
                       "b": rng.choice([0.0, 1.0, np.nan], n)})
    df.loc[rng.random(n) < 0.2, "x"] = np.nan
    local = fgkin.infer(g, df)
    dist = infer_dask(g, df, client, block_rows=30_000)
    assert dist.batched and dist.method == local.method and dist.exact == local.exact
    for v in ("x", "a", "b"):
        assert dist.marginals[v].shape == (n, g.variables[v].cardinality)
        np.testing.assert_array_equal(dist.marginals[v], local.marginals[v])
    np.testing.assert_array_equal(dist.log_z, local.log_z)
    # MAP on a Dask DataFrame (uneven partitions), one query variable
    ddf = dd.from_pandas(df.iloc[:40_000], npartitions=3)
    lmap = fgkin.infer(g, df.iloc[:40_000], mode="max", query="a")
    dmap = infer_dask(g, ddf, client, mode="max", query="a")
    np.testing.assert_array_equal(dmap.map_state["a"], lmap.map_state["a"])
    assert dmap.map_labels()["a"][:50] == lmap.map_labels()["a"][:50]
    with pytest.raises(fgkin.DataError, match="rows 0..9"):
        infer_dask(g, pd.DataFrame({"x": [2.0] * 10}), client)


def test_ik_predict_on_a_dask_dataframe_of_targets(client):
    from fgkin_robots.kinematics import PlanarArm
    from fgkin_robots.models import ArmIK

    arm = PlanarArm()
    train = arm.babble(5000, seed=3)
    ik = ArmIK(12, "decoupled").fit(train)
    targets = train.iloc[:3000][list(arm.pose)]   # inside the learned range
    want = ik.predict(targets)
    got = predict_dask(ik, dd.from_pandas(targets, npartitions=4)).compute(scheduler=client.get)
    assert list(got.columns) == list(arm.joints)
    np.testing.assert_array_equal(got.to_numpy(), np.asarray(want))
    np.testing.assert_array_equal(got.index.to_numpy(), targets.index.to_numpy())


# ----------------------------------------------------------------------------- EM
def test_em_over_partitions_equals_single_process_em(client):
    rng = np.random.default_rng(7)
    g = fgkin.FactorGraph()
    for v in "hab":
        g.add_variable(v, 3 if v == "h" else 2)
    g.add_factor(["h"], rng.uniform(0.2, 1, 3))
    g.add_factor(["a", "h"], rng.uniform(0.2, 1, (2, 3)))
    g.add_factor(["b", "h"], rng.uniform(0.2, 1, (2, 3)))
    groups = [SharedGroup([(0, ["h"])], 1), SharedGroup([(1, ["a", "h"])], 1, pseudo_count=0.5),
              SharedGroup([(2, ["b", "h"])], 1)]
    n = 3000
    df = pd.DataFrame({"a": rng.integers(0, 2, n).astype(float), "b": rng.integers(0, 2, n).astype(float)})
    df.loc[rng.random(n) < 0.3, "b"] = np.nan
    w = rng.uniform(0.5, 2, n)
    with pytest.warns(fgkin.ConvergenceWarning, match="max_iter=25"):
        local = fgkin.EM(g, groups, max_iter=25, tol=1e-12, progress=False).fit(df, w)
    buf = io.StringIO()
    with pytest.warns(fgkin.ConvergenceWarning, match="max_iter=25"):   # the same warning
        dist = fit_em_dask(fgkin.EM(g, groups, max_iter=25, tol=1e-12, progress=False), df, client, weights=w,
                           block_rows=700, out=buf)
    assert dist.n_iter_ == local.n_iter_ and dist.converged_ == local.converged_
    np.testing.assert_allclose(dist.log_likelihoods_, local.log_likelihoods_, rtol=1e-10, atol=0)
    assert len(set(np.round(local.log_likelihoods_, 6))) > 3      # EM moved
    for fd, fl in zip(dist.graph_.factors, local.graph_.factors):
        np.testing.assert_allclose(fd.values, fl.values, rtol=1e-10, atol=1e-300)
    assert buf.getvalue().count("likelihood:") == dist.n_iter_
    # a Dask DataFrame with the weights in a column gives the same history
    ddf = dd.from_pandas(df.assign(w=w), npartitions=3)
    with pytest.warns(fgkin.ConvergenceWarning, match="max_iter=25"):
        d2 = fit_em_dask(fgkin.EM(g, groups, max_iter=25, tol=1e-12, progress=False), ddf, client, weights="w")
    np.testing.assert_allclose(d2.log_likelihoods_, local.log_likelihoods_, rtol=1e-10, atol=0)
    with pytest.raises(fgkin.DataError, match=r"data partition \d: column 'a'"):
        fit_em_dask(fgkin.EM(g, groups, progress=False), dd.from_pandas(df.assign(a=5.0), npartitions=2), client)


# ----------------------------------------------------------------------------- failures
def _cell(c):
    if c["K"] == 30:
        raise ValueError("no convergence")
    return c["K"] * 10 + c["seed"]


@pytest.mark.parametrize("where", ["local", "dask"])
def test_a_cell_that_raises_is_named_and_the_others_finish(client, where):
    cells = [dict(model="fg", K=K, seed=s) for K in (15, 30, 50) for s in (0, 1)]
    with pytest.raises(CellsFailedError) as info:
        run_cells(cells, _cell, None if where == "local" else client, retries=0,
                  name=lambda c: f"model={c['model']} K={c['K']} seed={c['seed']}")
    err = info.value
    assert [f.name for f in err.failures] == ["model=fg K=30 seed=0", "model=fg K=30 seed=1"]
    assert "K=30 seed=1: ValueError: no convergence" in str(err) and "2 of 6 cells failed" in str(err)
    assert err.results == [150, 151, None, None, 500, 501]


def _die_once(args):
    marker, c = args
    if c == 2 and not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)   # the worker process dies mid-task
    return c * c


@pytest.mark.slow   # the default run has the same through Sweep (below), with a model passed on
def test_a_task_whose_worker_dies_is_rerun(client, tmp_path):
    marker = str(tmp_path / "died")
    out = run_cells([(marker, c) for c in range(4)], _die_once, client)
    assert out == [0, 1, 4, 9] and os.path.exists(marker)
    client.wait_for_workers(2, timeout=60)


def _square_dying_once(rows, preds, marker, x):
    if not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(1)   # the worker process dies mid-cell
    rows.append({"x": x, "y": x * x})
    preds[f"p{x}"] = x
    return np.arange(x)   # the cell's "model", used by the next cell on the cluster


def _uses(rows, preds, model, k):
    rows.append({"x": k, "y": int(model.sum())})


def test_a_sweep_cell_whose_worker_dies_is_rerun_and_its_model_still_reaches_the_next_cell(client, tmp_path):
    from fgkin_robots.cluster import CellExecutor, Sweep

    with CellExecutor(client) as ex:
        sweep = Sweep(ex)
        rows, preds = [{"x": -1, "y": 0}], {}
        model = sweep.cell(rows, preds, "square/x=5", _square_dying_once, str(tmp_path / "died"), 5)
        sweep.cell(rows, preds, "uses/x=5", _uses, model, 7)
        rows, preds = sweep.collect(rows, preds)
    assert sweep.failures == [] and os.path.exists(tmp_path / "died")
    assert rows == [{"x": -1, "y": 0}, {"x": 5, "y": 25}, {"x": 7, "y": 10}] and preds == {"p5": 5}
    client.wait_for_workers(2, timeout=60)


def test_bad_scheduler_is_a_usage_error(capsys):
    from fgkin_robots.bench import main

    with pytest.raises(SystemExit):
        main(["--scheduler", "local:0", "--quick"])
    assert "local:N' with N an integer >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--cells", "arm/(", "--quick"])
    assert "--cells 'arm/(' is not a regular expression" in capsys.readouterr().err
