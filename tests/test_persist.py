"""Saving and loading graphs and estimators (fgkin.save / fgkin.load): exact round trips, safe refusal of bad files."""

import io
import json
import os
import zipfile

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

import fgkin
from fgkin import FileFormatError
from fgkin.persist import FORMAT_VERSION, SaveLoadMixin, UnsupportedTypeError, register_class
from fgkin_robots import ArmIK, KNNRegressor, Omnibot, OmnibotIK, PlanarArm
from fgkin_robots.sequences import MeanTrajectory


# ------------------------------------------------------------- comparison
def assert_identical(a, b, where="root", seen=None):
    """Recursive equality: same types, arrays equal bit for bit (dtype, shape, bytes), floats bit for bit."""
    seen = {} if seen is None else seen
    assert type(a) is type(b), f"{where}: {type(a)} vs {type(b)}"
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, f"{where}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"
        assert np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes(), f"{where}: values differ"
    elif isinstance(a, (float, np.generic)):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), f"{where}: {a!r} vs {b!r}"
    elif a is None or isinstance(a, (bool, int, str)):
        assert a == b, f"{where}: {a!r} vs {b!r}"
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), f"{where}: lengths {len(a)} vs {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_identical(x, y, f"{where}[{i}]", seen)
    elif isinstance(a, (set, frozenset)):
        assert a == b, where
    elif isinstance(a, dict):
        assert list(a) == list(b), f"{where}: keys {list(a)} vs {list(b)}"
        for k in a:
            assert_identical(a[k], b[k], f"{where}[{k!r}]", seen)
    elif isinstance(a, cKDTree):
        assert_identical(np.asarray(a.data), np.asarray(b.data), f"{where}.data", seen)
        assert a.leafsize == b.leafsize
    elif isinstance(a, (pd.DataFrame, pd.Series)):
        pd.testing.assert_frame_equal(a, b) if isinstance(a, pd.DataFrame) else pd.testing.assert_series_equal(a, b)
    else:
        if id(a) in seen:
            assert seen[id(a)] is b, f"{where}: sharing differs"
            return
        seen[id(a)] = b
        da = {k: v for k, v in sorted(vars(a).items()) if k != "_compiled"}   # attributes, in any order
        db = {k: v for k, v in sorted(vars(b).items()) if k != "_compiled"}
        assert_identical(da, db, where, seen)


def round_trip(obj, tmp_path, name="m.fgz"):
    path = fgkin.save(obj, tmp_path / name)
    assert path == tmp_path / name and path.exists()
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]   # no temporary file left behind
    out = fgkin.load(path)
    assert_identical(obj, out)
    return out


@pytest.fixture(scope="module")
def arm_data():
    arm = PlanarArm()
    return arm.babble(6000, seed=0), arm.babble(60, seed=1)[list(PlanarArm.pose)]


# --------------------------------------------------------------- the graph
def test_graph_round_trip_keeps_everything(tmp_path):
    rng = np.random.default_rng(0)
    weather = fgkin.Variable("weather", 3, ["sun", "rain", "snow"])
    temp = fgkin.PopulationCode("temp", -10.0, 35.0, 9, width_factor=0.7, tail=1e-3, clip=True)
    som = fgkin.fit_som(fgkin.PopulationCode("wind", 0.0, 8.0, 6), np.clip(rng.lognormal(0, 0.6, 500), 0, 8))
    flag = fgkin.Variable("flag", 2)
    g = fgkin.FactorGraph([weather, temp, som, flag])
    g.add_factor(["weather", "temp"], rng.random((3, 9)), name="climate")
    g.add_factor(["temp", "wind", "flag"], rng.random((9, 6, 2)))          # named f1 by the graph
    g.add_factor(["flag"], [0.25, 0.75], name="prior")
    fgkin.infer(g)                                                          # a compiled cache is not saved
    h = round_trip(g, tmp_path)
    assert list(h.variables) == ["weather", "temp", "wind", "flag"]
    assert type(h.variables["temp"]) is fgkin.PopulationCode and type(h.variables["flag"]) is fgkin.Variable
    assert h.variables["weather"].labels == ["sun", "rain", "snow"]
    assert h.variables["temp"].clip and h.variables["temp"].tail == 1e-3
    assert [f.name for f in h.factors] == ["climate", "f1", "prior"]
    assert h.variables["wind"].decode(h.variables["wind"].encode([2.5])) == som.decode(som.encode([2.5]))
    a, b = fgkin.infer(g, {"weather": 1}), fgkin.infer(h, {"weather": 1})
    for v in g.variables:
        assert np.array_equal(a.marginals[v], b.marginals[v])


def test_sparse_tables_are_stored_sparsely_and_exactly(tmp_path):
    rng = np.random.default_rng(1)
    t = np.full((40, 40, 40), 1e-9)
    hit = rng.choice(t.size, 500, replace=False)
    t.flat[hit] = rng.random(500)
    t.flat[hit[:3]] = -0.0 + 0.0
    g = fgkin.FactorGraph([fgkin.Variable(n, 40) for n in "abc"])
    g.add_factor(["a", "b", "c"], t)
    odd = np.zeros(5000)
    odd[:10] = [-0.0, np.nan, np.inf, -np.inf, 5e-324, 1, 2, 3, 4, 5]      # -0.0 and NaN kept bit for bit
    obj = {"graph": g, "odd": odd, "ints": np.arange(3000) // 1000, "dense": rng.random(2000)}
    path = fgkin.save(obj, tmp_path / "s.fgz")
    with zipfile.ZipFile(path) as zf:
        node = json.loads(zf.read("manifest.json"))["root"]["map"]
        assert node["graph"]["factors"][0]["values"]["__t__"] == "sparse"
        assert node["odd"]["__t__"] == "sparse" and node["dense"]["__t__"] == "ndarray"
        vals = node["graph"]["factors"][0]["values"]
        stored = zf.getinfo(vals["idx"]).file_size + zf.getinfo(vals["val"]).file_size
    assert stored < 500 * 12 + 300                    # 500 cells of 64,000 (uint32 index + float64), not 512 kB
    out = fgkin.load(path)
    assert_identical(obj, out)
    assert np.signbit(out["odd"][0]) and np.isnan(out["odd"][1])


def test_graph_with_extra_attributes_is_saved_attribute_by_attribute(tmp_path):
    g = fgkin.FactorGraph([fgkin.Variable("a", 2), fgkin.Variable("b", 3)])
    g.add_factor(["a", "b"], np.arange(1.0, 7.0).reshape(2, 3))
    g.notes = {"source": "test"}
    g.variables["a"].unit = "m"                                # an extra attribute on a variable too
    fgkin.infer(g)
    path = fgkin.save(g, tmp_path / "g.fgz")
    h = fgkin.load(path)
    assert h.notes == {"source": "test"} and h.variables["a"].unit == "m" and h._compiled is None
    assert np.array_equal(fgkin.infer(h).marginals["b"], fgkin.infer(g).marginals["b"])


def test_values_of_every_supported_type(tmp_path):
    code = fgkin.PopulationCode("x", 0, 1, 4)
    obj = {"none": None, "t": (1, 2.5, "s", True), "l": [np.float32(1.5), np.int64(7), np.bool_(True)],
           "nan": float("nan"), "inf": -float("inf"), 3.5: "float key", ("a", 1): {"nested": [code, code]},
           "set": {1, 2}, "fs": frozenset({"a"}), "big": 2**80,
           "frame": pd.DataFrame({"a": [1.0, 2.0], "b": ["u", "v"]}, index=[3, 4]),
           "series": pd.Series([1, 2, 3], name="s"), "strs": np.array(["ab", "c"]),
           "f_order": np.asfortranarray(np.arange(6.0).reshape(2, 3))}
    out = round_trip(obj, tmp_path)
    assert out[("a", 1)]["nested"][0] is out[("a", 1)]["nested"][1]         # shared objects stay shared
    assert out["f_order"].flags.f_contiguous


# ---------------------------------------------------------- the estimators
@pytest.mark.parametrize("structure,refine", [("decoupled", 0), ("decoupled", 2), ("full", 0), ("full", 1),
                                              ("markov", 0), ("markov", 1)])
def test_arm_ik_round_trip_predicts_identically(tmp_path, arm_data, structure, refine):
    train, q = arm_data
    m = ArmIK(n_states=6 if structure == "markov" else 10, structure=structure, refine=refine).fit(train)
    before = m.predict(q)                       # predict after fitting, so that caches exist when saving
    m2 = round_trip(m, tmp_path)
    assert type(m2) is ArmIK
    if hasattr(m, "get_params"):
        assert m2.get_params() == m.get_params()
    after = m2.predict(q)
    assert np.array_equal(before.to_numpy(), after.to_numpy())
    if structure == "decoupled":                # the pose codes are shared by the model and its graphs
        assert m2.model_.codes_["x"] is m2.model_.graphs_["theta1"].variables["x"]
    if structure == "markov":                   # Algorithm 1 takes the same iterations after loading
        assert np.array_equal(m.predict(q, return_info=True)[1]["n_iter"], m2.predict(q, return_info=True)[1]["n_iter"])


def test_unfitted_estimator_round_trip(tmp_path):
    m = round_trip(ArmIK(n_states=7, structure="decoupled", pose_width_factor=(0.4, 0.6)), tmp_path)
    assert m.pose_width_factor == (0.4, 0.6) and not hasattr(m, "model_")


def test_omnibot_and_knn_round_trip(tmp_path):
    bot = Omnibot()
    train, q = bot.babble(4000, seed=0), bot.babble(40, seed=1)[list(Omnibot.body)]
    ik = OmnibotIK(n_states=9, width_factor=(0.5, 1.0), refine=1).fit(train)
    assert np.array_equal(ik.predict(q).to_numpy(), round_trip(ik, tmp_path, "ik.fgz").predict(q).to_numpy())
    knn = KNNRegressor(Omnibot.body, Omnibot.wheels).fit(train)
    assert np.array_equal(knn.predict(q), round_trip(knn, tmp_path, "knn.fgz").predict(q))


def test_em_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    a, b = fgkin.Variable("a", 3), fgkin.Variable("b", 2)
    model = fgkin.FactorGraph([a, b])
    model.add_factor(["a"], np.ones(3))
    model.add_factor(["a", "b"], rng.random((3, 2)) + 0.5)
    sa = rng.choice(3, 400)
    data = pd.DataFrame({"a": sa.astype(float), "b": (rng.random(400) < 0.3 + 0.2 * sa).astype(float)})
    data.loc[rng.random(400) < 0.3, "a"] = np.nan
    groups = [fgkin.SharedGroup([(0, ["a"])], n_target=1), fgkin.SharedGroup([(1, ["b", "a"])], n_target=1)]
    em = fgkin.EM(model, groups, max_iter=20, progress=False).fit(data)
    em2 = round_trip(em, tmp_path)
    assert em2.log_likelihoods_ == em.log_likelihoods_ and em2.groups[1].factors == [(1, ["b", "a"])]
    assert np.array_equal(fgkin.infer(em2.graph_).marginals["b"], fgkin.infer(em.graph_).marginals["b"])


def test_sequence_learner_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    demos = [np.cumsum(rng.normal(size=(n, 2)), axis=0) for n in (30, 40, 35)]
    m = MeanTrajectory(n_grid=50).fit(demos)
    m2 = round_trip(m, tmp_path)
    assert m2.get_params() == m.get_params()
    pd.testing.assert_frame_equal(m.generate(start=[1.0, 2.0]), m2.generate(start=[1.0, 2.0]), check_exact=True)


def test_manifest_records_params_and_fitted_attributes(tmp_path, arm_data):
    m = ArmIK(n_states=8, structure="decoupled").fit(arm_data[0])
    with zipfile.ZipFile(fgkin.save(m, tmp_path / "m.fgz")) as zf:
        man = json.loads(zf.read("manifest.json"))
    assert man["format_version"] == list(FORMAT_VERSION) and man["fgkin_version"] == fgkin.__version__
    root = man["root"]
    assert root["class"] == "fgkin_robots.models.ArmIK"
    assert root["params"]["n_states"] == 8 and root["params"]["structure"] == "decoupled"
    assert "model_" in root["state"]


def test_mixin_and_expected_class(tmp_path):
    @register_class
    class Thing(SaveLoadMixin):
        pass

    t = Thing()
    t.coef_ = np.arange(3.0)
    path = t.save(tmp_path / "t.fgz")
    assert np.array_equal(Thing.load(path).coef_, t.coef_)
    fgkin.save(fgkin.FactorGraph(), tmp_path / "g.fgz")
    with pytest.raises(FileFormatError, match="holds a FactorGraph, expected Thing"):
        Thing.load(tmp_path / "g.fgz")


# ------------------------------------------------------------- refusals
def test_unsupported_attribute_is_named_and_nothing_is_written(tmp_path, arm_data):
    m = ArmIK(n_states=8, structure="decoupled").fit(arm_data[0])
    target = tmp_path / "m.fgz"
    target.write_bytes(b"old contents")
    m.model_.callback_ = lambda: None
    with pytest.raises(UnsupportedTypeError, match=r"ArmIK\.model_\.callback_.*function"):
        fgkin.save(m, target)
    assert target.read_bytes() == b"old contents"                    # the old file is untouched
    assert [p.name for p in tmp_path.iterdir()] == ["m.fgz"]         # and no temporary file is left
    with pytest.raises(UnsupportedTypeError, match=r"\['obj'\].*object"):
        fgkin.save({"obj": np.array([None, 1], dtype=object)}, target)


def _rewrite(path, edit):
    """Rewrite the manifest of a saved file through ``edit(manifest) -> manifest``."""
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    members["manifest.json"] = json.dumps(edit(json.loads(members["manifest.json"]))).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for n, data in members.items():
            zf.writestr(n, data)


def test_newer_major_version_is_refused_newer_minor_read(tmp_path):
    path = fgkin.save({"a": np.arange(3)}, tmp_path / "v.fgz")
    _rewrite(path, lambda m: {**m, "format_version": [FORMAT_VERSION[0], FORMAT_VERSION[1] + 1]})
    assert np.array_equal(fgkin.load(path)["a"], np.arange(3))
    _rewrite(path, lambda m: {**m, "format_version": [FORMAT_VERSION[0] + 1, 0], "fgkin_version": "9.0"})
    with pytest.raises(FileFormatError, match=r"format version 2\.0 \(by fgkin 9\.0\).*upgrade fgkin"):
        fgkin.load(path)


def test_classes_outside_the_allow_list_are_refused(tmp_path, arm_data):
    path = fgkin.save(ArmIK(n_states=5, structure="decoupled"), tmp_path / "c.fgz")
    for cls in ["os.system", "subprocess.Popen", "builtins.object", "fgkin.io.write_fg", "fgkin.nothing.Here",
                "fgkin_robots.models.np", "sklearn.utils._bunch.Bunch"]:
        _rewrite(path, lambda m, c=cls: {**m, "root": {**m["root"], "class": c}})
        with pytest.raises(FileFormatError, match="not one that fgkin restores"):
            fgkin.load(path)


def test_not_a_model_file(tmp_path):
    (tmp_path / "a.fgz").write_text("hello")
    with pytest.raises(FileFormatError, match="not a readable zip"):
        fgkin.load(tmp_path / "a.fgz")
    with zipfile.ZipFile(tmp_path / "b.fgz", "w") as zf:
        zf.writestr("other.txt", "x")
    with pytest.raises(FileFormatError, match="no manifest"):
        fgkin.load(tmp_path / "b.fgz")


def _mutants(raw, rng, n):
    for i in range(n):
        kind = i % 3
        b = bytearray(raw)
        if kind == 0:                                   # truncated
            yield bytes(b[: int(rng.integers(0, len(b)))])
            continue
        for _ in range(int(rng.integers(1, 6))):        # bytes flipped or replaced
            j = int(rng.integers(0, len(b)))
            b[j] = (b[j] ^ (1 << int(rng.integers(0, 8)))) if kind == 1 else int(rng.integers(0, 256))
        yield bytes(b)


def test_fuzzed_files_raise_file_format_error_only(tmp_path):
    rng = np.random.default_rng(4)
    g = fgkin.FactorGraph([fgkin.PopulationCode("x", 0, 1, 5), fgkin.Variable("y", 3, ["a", "b", "c"])])
    g.add_factor(["x", "y"], np.full((5, 3), 0.5) + np.eye(5, 3))
    raw = fgkin.save({"g": g, "big": np.zeros(3000), "s": "text"}, tmp_path / "src.fgz").read_bytes()
    target = tmp_path / "mut.fgz"
    outcomes = {"refused": 0, "loaded": 0}
    for data in _mutants(raw, rng, 600):
        target.write_bytes(data)
        try:
            fgkin.load(target)
            outcomes["loaded"] += 1                     # a flip in bytes no reader looks at
        except FileFormatError:
            outcomes["refused"] += 1
    assert outcomes["refused"] > 500, outcomes


def test_fuzzed_manifests_raise_file_format_error_only(tmp_path, arm_data):
    """Structurally valid zips whose manifest is edited: a leaf replaced by a value of another kind."""
    rng = np.random.default_rng(5)
    m = ArmIK(n_states=5, structure="decoupled").fit(arm_data[0])
    src = fgkin.save(m, tmp_path / "src.fgz")
    with zipfile.ZipFile(src) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    manifest = json.loads(members["manifest.json"])

    def leaves(node, trail=()):
        if isinstance(node, dict):
            for k, v in node.items():
                yield from leaves(v, trail + (k,))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                yield from leaves(v, trail + (i,))
        yield trail

    spots = [t for t in leaves(manifest) if t]
    junk = [None, -1, 10**12, "zz", [], {}, {"__t__": "ref", "id": 99999}, {"__t__": "nope"}, 1.5, True]
    refused = 0
    for _ in range(200):
        man = json.loads(members["manifest.json"])
        trail = spots[int(rng.integers(len(spots)))]
        node = man
        for k in trail[:-1]:
            node = node[k]
        node[trail[-1]] = junk[int(rng.integers(len(junk)))]
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            for n, data in members.items():
                zf.writestr(n, json.dumps(man) if n == "manifest.json" else data)
        (tmp_path / "mut.fgz").write_bytes(buf.getvalue())
        try:
            fgkin.load(tmp_path / "mut.fgz")
        except FileFormatError:
            refused += 1
    assert refused > 50


def test_save_is_atomic_on_failure_midway(tmp_path, monkeypatch):
    target = tmp_path / "m.fgz"
    fgkin.save({"v": 1}, target)
    before = target.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(FileFormatError, match="m.fgz.*disk full"):
        fgkin.save({"v": 2}, target)
    assert target.read_bytes() == before and os.listdir(tmp_path) == ["m.fgz"]


def test_save_on_a_full_disk_keeps_the_old_file(tmp_path, monkeypatch):
    """The same full-disk fake as the CLI's: every write stores half its bytes, then fails (ENOSPC)."""
    import builtins
    import io as _io

    from tests.test_io_cli import _failing_open

    target = tmp_path / "m.fgz"
    fgkin.save({"v": np.arange(5000.0)}, target)
    before = target.read_bytes()
    fake = _failing_open(_io.open)
    monkeypatch.setattr(_io, "open", fake)
    monkeypatch.setattr(builtins, "open", fake)
    with pytest.raises(FileFormatError, match="No space left on device") as err:
        fgkin.save({"v": np.arange(6000.0)}, target)
    monkeypatch.undo()
    assert "m.fgz" in str(err.value)
    assert target.read_bytes() == before and os.listdir(tmp_path) == ["m.fgz"]
    assert np.array_equal(fgkin.load(target)["v"], np.arange(5000.0))


# ------------------------------------------------- libDAI export with a name map
def test_write_fg_name_map_round_trip(tmp_path):
    rng = np.random.default_rng(6)
    g = fgkin.FactorGraph([fgkin.Variable("1", 3), fgkin.PopulationCode("wet grass", 0, 1, 4),
                           fgkin.Variable("0", 2), fgkin.Variable("température", 5, list("abcde"))])
    g.add_factor(["wet grass", "1"], rng.random((4, 3)))
    g.add_factor(["0", "température", "wet grass"], rng.random((2, 5, 4)))
    g.add_factor(["température"], rng.random(5))
    with pytest.raises(fgkin.ModelError, match="name_map=True"):
        fgkin.write_fg(g, tmp_path / "g.fg")
    assert not list(tmp_path.iterdir())
    labels = fgkin.write_fg(g, tmp_path / "g.fg", name_map=True)
    assert labels == {"1": "0", "wet grass": "1", "0": "2", "température": "3"}
    first = (tmp_path / "g.fg").read_text(encoding="utf-8").splitlines()[0]
    assert first.startswith("# fgkin names: ")
    names = json.loads(first.split(":", 1)[1])
    assert names == {lab: n for n, lab in labels.items()}
    h = fgkin.read_fg(tmp_path / "g.fg")
    assert {names[v]: h.variables[v].cardinality for v in h.variables} == {
        n: v.cardinality for n, v in g.variables.items()}
    for f, e in zip(g.factors, h.factors):
        assert [names[v] for v in e.variables] == list(f.variables)
        assert np.array_equal(e.values, f.values)          # 17 significant digits: every float back exactly
    a = fgkin.infer(g, method="exact")
    b = fgkin.infer(h, method="exact")
    for lab, n in names.items():
        assert np.allclose(a.marginals[n], b.marginals[lab], rtol=1e-14, atol=0)


def test_sparse_with_a_fill_per_slice(tmp_path):
    """A normalised count table with a pseudo-count: one background value per column, stored as such."""
    rng = np.random.default_rng(7)
    counts = np.zeros((20, 300))
    for j in range(300):
        counts[rng.choice(20, 3, replace=False), j] = rng.random(3)
    counts += 1e-3
    table = counts / counts.sum(axis=0, keepdims=True)         # every column has its own background value
    table[0, 0] = -0.0 * table[0, 0]                           # a signed zero among them
    path = fgkin.save({"t": table}, tmp_path / "t.fgz")
    with zipfile.ZipFile(path) as zf:
        node = json.loads(zf.read("manifest.json"))["root"]["map"]["t"]
        assert node["__t__"] == "sparse" and node["fill_axis"] == 0
        stored = sum(zf.getinfo(node[k]).file_size for k in ("idx", "val", "fill_npy"))
    assert stored < table.nbytes / 3
    out = fgkin.load(path)["t"]
    assert out.tobytes() == table.tobytes()


def test_sklearn_estimators_generators_and_excluded_caches(tmp_path):
    from sklearn.mixture import GaussianMixture
    from sklearn.preprocessing import StandardScaler

    rng = np.random.default_rng(8)
    X = np.concatenate([rng.normal(0, 1, (200, 2)), rng.normal(5, 1, (200, 2))])
    gm = GaussianMixture(2, random_state=0).fit(X)
    sc = StandardScaler().fit(X)

    @register_class
    class Holder:
        _persist_exclude = ("cache_",)

    h = Holder()
    h.gm_, h.scaler_, h.rng_, h.cache_ = gm, sc, np.random.default_rng(9), {"big": object()}
    path = fgkin.save(h, tmp_path / "h.fgz")
    out = fgkin.load(path)
    assert out.cache_ is None                                # a declared cache is not saved, and comes back empty
    assert np.array_equal(out.gm_.predict_proba(X), gm.predict_proba(X))
    assert np.array_equal(out.scaler_.transform(X), sc.transform(X))
    assert np.array_equal(out.rng_.random(5), np.random.default_rng(9).random(5))   # the same stream


def test_cached_property_values_are_not_saved_and_are_computed_again(tmp_path):
    import functools

    @register_class
    class Cached:
        calls = 0

        @functools.cached_property
        def spans(self):            # a value persist cannot encode (slices), cached on the instance
            type(self).calls += 1
            return {"a": slice(0, self.n), "b": slice(self.n, 2 * self.n)}

    c = Cached()
    c.n = 3
    assert c.spans["b"] == slice(3, 6) and "spans" in vars(c)
    out = fgkin.load(fgkin.save(c, tmp_path / "c.fgz"))
    assert "spans" not in vars(out) and out.n == 3
    assert out.spans == {"a": slice(0, 3), "b": slice(3, 6)} and Cached.calls == 2   # computed again, once


@pytest.mark.slow
def test_fuzzed_estimator_files_many_seeds(tmp_path, arm_data):
    m = ArmIK(n_states=6, structure="decoupled", refine=1).fit(arm_data[0])
    raw = fgkin.save(m, tmp_path / "src.fgz").read_bytes()
    target = tmp_path / "mut.fgz"
    for seed in range(5):
        for data in _mutants(raw, np.random.default_rng(100 + seed), 1000):
            target.write_bytes(data)
            try:
                fgkin.load(target)
            except FileFormatError:
                pass


# ------------------------------------------- obj.save(path) / Cls.load(path) on every public class
def _robot_estimator_cases():
    from fgkin_robots import ArmFK, MarkovChainIK, OmnibotFK, StarModel

    arm, bot = PlanarArm(), Omnibot()
    a, b = arm.babble(3000, seed=61), bot.babble(3000, seed=62)
    qa, qb = arm.babble(25, seed=63), bot.babble(25, seed=64)
    return {
        "ArmIK": (ArmIK(6, "decoupled", refine=1), a, qa[list(arm.pose)]),
        "MarkovChainIK": (MarkovChainIK(5, pose_states=7), a, qa[list(arm.pose)]),
        "ArmFK": (ArmFK(6), a, qa[list(arm.joints)]),
        "OmnibotIK": (OmnibotIK(6), b, qb[list(bot.body)]),
        "OmnibotFK": (OmnibotFK(6), b, qb[list(bot.wheels)]),
        "StarModel": (StarModel(n_states=5), (b[list(bot.body)].to_numpy(), b[list(bot.wheels)].to_numpy()),
                      qb[list(bot.body)].to_numpy()),
        "KNNRegressor": (KNNRegressor(Omnibot.body, Omnibot.wheels), b, qb[list(bot.body)]),
    }


def test_every_robot_estimator_is_covered_by_the_method_round_trip():
    import fgkin_robots
    from fgkin_robots._estimator import KinematicsEstimator

    public = {n for n, obj in ((n, getattr(fgkin_robots, n)) for n in fgkin_robots.__all__)
              if isinstance(obj, type) and issubclass(obj, KinematicsEstimator)}
    assert public == set(_robot_estimator_cases())


@pytest.mark.parametrize("name", sorted(_robot_estimator_cases()))
def test_robot_estimator_save_method_and_classmethod_load(name, tmp_path):
    est, data, q = _robot_estimator_cases()[name]
    est.fit(*data) if isinstance(data, tuple) else est.fit(data)
    before = np.asarray(est.predict(q))
    path = est.save(tmp_path / f"{name}.fgz")
    assert path == tmp_path / f"{name}.fgz"
    back = type(est).load(path)
    assert type(back) is type(est) and back.get_params() == est.get_params()
    assert np.array_equal(np.asarray(back.predict(q)), before, equal_nan=True)
    fgkin.FactorGraph().save(tmp_path / "g.fgz")
    with pytest.raises(FileFormatError, match=f"holds a FactorGraph, expected {name}"):
        type(est).load(tmp_path / "g.fgz")


def test_factor_graph_save_method_and_classmethod_load(tmp_path):
    rng = np.random.default_rng(65)
    g = fgkin.FactorGraph([fgkin.Variable("rain", 2, ["no", "yes"]), fgkin.PopulationCode("t", 0.0, 30.0, 6)])
    g.add_factor(["rain", "t"], rng.random((2, 6)) + 0.1, name="weather")
    before = fgkin.infer(g, {"rain": "yes"}).marginals["t"]
    h = fgkin.FactorGraph.load(g.save(tmp_path / "g.fgz"))
    assert type(h) is fgkin.FactorGraph and list(h.variables) == ["rain", "t"]
    assert h.factors[0].values.tobytes() == g.factors[0].values.tobytes() and h.factors[0].name == "weather"
    assert np.array_equal(fgkin.infer(h, {"rain": "yes"}).marginals["t"], before)
    MeanTrajectory().save(tmp_path / "m.fgz")
    with pytest.raises(FileFormatError, match="holds a MeanTrajectory, expected FactorGraph"):
        fgkin.FactorGraph.load(tmp_path / "m.fgz")
    (tmp_path / "tiny.bif").write_text(_TINY_BIF)
    bn = fgkin.BayesianNetwork.load(fgkin.read_bif(tmp_path / "tiny.bif").save(tmp_path / "bn.fgz"))
    assert type(bn) is fgkin.BayesianNetwork
    with pytest.raises(FileFormatError, match="holds a FactorGraph, expected BayesianNetwork"):
        fgkin.BayesianNetwork.load(tmp_path / "g.fgz")


_TINY_BIF = """network tiny { }
variable a { type discrete [ 2 ] { x, y }; }
variable b { type discrete [ 2 ] { u, v }; }
probability ( a ) { table 0.3, 0.7; }
probability ( b | a ) { (x) 0.9, 0.1; (y) 0.2, 0.8; }
"""


def _sequence_specs():
    from fgkin_robots.sequences import registered_learners
    from fgkin_robots.sequences.anchors import register_anchors

    register_anchors()
    return registered_learners()


# The [pbd-bench] anchors wrap other libraries' models (gmr's GMM, movement_primitives' DMP / ProMP), whose
# classes the format does not restore (loading imports no module outside fgkin, fgkin_robots and sklearn):
# saving one is refused with the attribute named, and nothing is written.
ANCHORS = {"gmr-10", "promp-20", "dmp-25"}


@pytest.mark.parametrize("name", list(_sequence_specs()))
def test_sequence_learner_save_method_and_classmethod_load(name, tmp_path):
    spec = _sequence_specs()[name]
    rng = np.random.default_rng(66)
    demos = [np.column_stack([np.sin(2 * s), s**2]) + 0.05 * rng.normal(size=2)
             for s in (np.linspace(0, 1, n) for n in (50, 55, 60))]
    m = spec.factory(**spec.test_params).fit(demos)
    if name in ANCHORS:
        with pytest.raises(UnsupportedTypeError, match=rf"cannot save {type(m).__name__}\.\w+_: type "):
            m.save(tmp_path / "m.fgz")
        assert os.listdir(tmp_path) == []
        return
    before = m.generate(20)
    back = type(m).load(m.save(tmp_path / "m.fgz"))
    assert type(back) is type(m) and back.get_params() == m.get_params()
    pd.testing.assert_frame_equal(back.generate(20), before, check_exact=True)
    fgkin.FactorGraph().save(tmp_path / "g.fgz")
    with pytest.raises(FileFormatError, match=f"expected {type(m).__name__}"):
        type(m).load(tmp_path / "g.fgz")
