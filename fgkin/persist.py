"""Saving and loading factor graphs and estimators without pickle.

The file format, version 1.0 (``FORMAT_VERSION``): a file written by :func:`save` is a zip archive holding

- ``manifest.json``: a JSON document ``{"format": "fgkin", "format_version":
  [major, minor], "fgkin_version": ..., "root": NODE}``;
- ``arrays/NNNNNN.npy``: the numeric arrays, in numpy's ``.npy`` format
  (read back with ``allow_pickle=False``).

``NODE`` is the saved object as a tree. JSON strings, booleans, integers,
finite floats, ``null`` and lists stand for themselves; everything else is a
JSON object with a ``"__t__"`` tag:

``float``
    A non-finite float, ``{"v": "nan" | "inf" | "-inf"}``.
``tuple``, ``set``, ``frozenset``
    ``{"items": [NODE, ...]}``.
``dict``
    ``{"map": {str: NODE}}`` or, with keys other than strings,
    ``{"items": [[KEY, NODE], ...]}``.
``ndarray``
    ``{"npy": "arrays/NNNNNN.npy"}``.
``sparse``
    An array stored as the cells that differ from a fill value,
    ``{"shape", "dtype", "idx", "val"}`` (flat C-order indices and their
    values, both ``.npy``) with either ``"fill"`` (one value, its bytes in
    hex) or ``"fill_axis": a, "fill_npy": ...`` (one value per slice: an array
    of the table's shape with axis ``a`` of length 1, broadcast along it);
    used when at most half of the cells differ, and restored bit for bit.
``npscalar``
    A numpy scalar, ``{"npy": ...}`` (a 0-d array).
``Variable``, ``PopulationCode``, ``Factor``, ``FactorGraph``
    Rebuilt through their constructors, so that their checks run.
``object``
    Any other class of ``fgkin`` / ``fgkin_robots`` (an estimator), or a
    scikit-learn estimator (a subclass of ``sklearn.base.BaseEstimator``):
    ``{"class": "module.Class", "params": {...}, "state": {...}}``, where
    ``params`` are the constructor parameters (from ``get_params()``, or the
    ``__init__`` signature) and ``state`` every other instance attribute (the
    fitted ``trailing_underscore_`` ones included).
``ckdtree``
    A :class:`scipy.spatial.cKDTree`, rebuilt from its data.
``generator``
    A :class:`numpy.random.Generator`, its bit generator's name and state.
``frame``, ``series``
    A pandas DataFrame or Series (columns or values as nodes).
``ref``
    ``{"id": n}``: the object of the node with ``"id": n`` seen earlier, so
    that an object shared by several attributes (a population code used by a
    model and by its graphs) is stored once and stays shared.

Loading never executes code from the file: there is no pickle, and a class is
only restored if it is defined in the ``fgkin`` or ``fgkin_robots`` packages,
is a scikit-learn estimator, or is registered with :func:`register_class`; such an object is created with
``cls.__new__`` and its attributes are set, without calling ``__init__``.
A file with a newer major format version is refused; a newer minor version
(additions only) is read. Anything malformed raises
:class:`~fgkin.FileFormatError`. :func:`save` writes a temporary file in the
target's folder and renames it into place, so a failed save leaves no
half-written file.

New attribute types are supported by :func:`register_encoder`. A class can
name attributes that are caches in a class attribute ``_persist_exclude``:
they are not saved, and are ``None`` after loading (a graph's compiled form,
``FactorGraph._compiled``, is such a cache). Values of :func:`functools.cached_property`
attributes are caches too: they are not saved and are computed again on first use after loading.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import io
import json
import math
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._save_mixin import SaveLoadMixin
from ._typing import PathLike
from .errors import FgkinError, FileFormatError
from .factors import Factor
from .graph import FactorGraph
from .io import atomic_open
from .variables import PopulationCode, Variable

__all__ = ["save", "load", "SaveLoadMixin", "register_encoder", "register_class", "FORMAT_VERSION",
           "UnsupportedTypeError"]

FORMAT_VERSION = (1, 0)
MANIFEST = "manifest.json"
SaveLoadMixin.__module__ = __name__   # documented here; defined in a leaf module so fgkin's classes can use it
_PACKAGES = ("fgkin", "fgkin_robots")
_SPARSE_MIN_CELLS = 1024


class UnsupportedTypeError(FgkinError, TypeError):
    """An attribute of an object being saved has a type the format cannot store."""


# ---------------------------------------------------------------- registries
@dataclass(frozen=True)
class _Encoder:
    tag: str
    types: tuple
    encode: Callable      # (ctx, obj, path) -> dict of fields (without the tag)
    decode: Callable      # (ctx, node, path) -> object


_ENCODERS: list[_Encoder] = []
_BY_TAG: dict[str, _Encoder] = {}
_EXTRA_CLASSES: dict[str, type] = {}


def register_encoder(tag: str, types, encode: Callable, decode: Callable) -> None:
    """Teach :func:`save` and :func:`load` a new attribute type.

    Parameters
    ----------
    tag : str
        Name of the node in the manifest (must not be taken).
    types : type or tuple of type
        Types the encoder handles (instances of subclasses too; encoders
        registered later are tried first).
    encode : callable ``(ctx, obj, path) -> dict``
        JSON-ready fields of the node; nested values go through
        ``ctx.encode(value, path)`` (a node) and arrays through
        ``ctx.array(a, path)``.
    decode : callable ``(ctx, node, path) -> object``
        The object back from the node's fields; nested nodes through
        ``ctx.decode(node, path)``.

    Raises
    ------
    ValueError
        If ``tag`` is already registered.
    """
    if tag in _BY_TAG or tag in _BUILTIN_TAGS:
        raise ValueError(f"persist: encoder tag {tag!r} is already registered")
    enc = _Encoder(tag, types if isinstance(types, tuple) else (types,), encode, decode)
    _ENCODERS.insert(0, enc)
    _BY_TAG[tag] = enc


def register_class(klass: type) -> type:
    """Allow a class defined outside ``fgkin`` / ``fgkin_robots`` to be saved and loaded.

    Its instances are stored as ``object`` nodes (their instance attributes
    saved one by one) and restored without calling ``__init__``.

    Parameters
    ----------
    klass : type
        The class.

    Returns
    -------
    type
        ``klass``, so that this can be used as a class decorator.
    """
    _EXTRA_CLASSES[_class_path(klass)] = klass
    return klass


def _class_path(cls) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _allowed_class(cls) -> bool:
    if _EXTRA_CLASSES.get(_class_path(cls)) is cls:
        return True
    top = cls.__module__.split(".")[0]
    if top == "sklearn":    # scikit-learn's own estimators (a learner may hold a fitted mixture or scaler)
        from sklearn.base import BaseEstimator

        return issubclass(cls, BaseEstimator)
    return top in _PACKAGES


def _find_class(path_str: str):
    """The class named ``module.Qualname`` if it is allowed, else None (no module outside the packages is imported)."""
    if path_str in _EXTRA_CLASSES:
        return _EXTRA_CLASSES[path_str]
    if not isinstance(path_str, str) or path_str.split(".")[0] not in _PACKAGES + ("sklearn",):
        return None
    parts = path_str.split(".")
    for i in range(len(parts) - 1, 0, -1):
        mod_name = ".".join(parts[:i])
        try:
            obj = importlib.import_module(mod_name)
        except ImportError:
            continue
        for attr in parts[i:]:
            obj = getattr(obj, attr, None)
        if isinstance(obj, type) and _class_path(obj) == path_str and _allowed_class(obj):
            return obj
        return None
    return None


# ------------------------------------------------------------------- writing
class _Writer:
    def __init__(self, zf: zipfile.ZipFile):
        self.zf = zf
        self.n_arrays = 0
        self.memo: dict[int, int] = {}
        self.keep: list = []           # keeps memoised objects alive, so ids are not reused

    def _npy(self, a: np.ndarray, path: str) -> str:
        if a.dtype.hasobject:
            raise UnsupportedTypeError(f"cannot save {path}: an array of Python objects (dtype {a.dtype}); "
                                       "only numeric, boolean and string arrays are stored")
        name = f"arrays/{self.n_arrays:06d}.npy"
        self.n_arrays += 1
        buf = io.BytesIO()
        np.save(buf, a, allow_pickle=False)
        self.zf.writestr(name, buf.getvalue())
        return name

    def array(self, a: np.ndarray, path: str) -> dict:
        """Node of an ndarray: sparse (the cells that differ from a fill value) when that halves it, else dense.

        Fill candidates: the commonest value (sampled), and for tables of two or more axes the minimum
        along each axis (a normalised count table with a pseudo-count has one background value per
        slice). Cells are compared by their bits, so -0.0, NaN payloads and the like come back exactly.
        """
        if a.dtype.hasobject:
            self._npy(a, path)                 # raises the error naming the attribute
        if not (a.size >= _SPARSE_MIN_CELLS and a.flags.c_contiguous and a.dtype.kind in "biuf"
                and a.dtype.itemsize in (1, 2, 4, 8)):
            return {"__t__": "ndarray", "npy": self._npy(a, path)}
        ubits = f"u{a.dtype.itemsize}"
        bits = a.view(ubits)
        sample = bits.reshape(-1)[:: max(1, a.size // 1024)]
        vals, counts = np.unique(sample, return_counts=True)
        best = (np.count_nonzero(bits != vals[np.argmax(counts)]), None, vals[np.argmax(counts)])
        if a.ndim >= 2:
            for axis in range(a.ndim):
                fill = np.ascontiguousarray(a.min(axis=axis, keepdims=True)).view(ubits)
                n = np.count_nonzero(bits != fill)
                if n < best[0]:
                    best = (n, axis, fill)
        n, axis, fill = best
        if n > a.size // 2:
            return {"__t__": "ndarray", "npy": self._npy(a, path)}
        differ = np.flatnonzero(bits != fill)
        node = {"__t__": "sparse", "shape": list(a.shape), "dtype": a.dtype.str,
                "idx": self._npy(differ.astype(np.uint32 if a.size < 2**32 else np.int64), path),
                "val": self._npy(a.reshape(-1)[differ], path)}
        if axis is None:
            node["fill"] = np.asarray(fill).tobytes().hex()
        else:
            node["fill_axis"] = axis
            node["fill_npy"] = self._npy(fill.view(a.dtype), path)
        return node

    def encode(self, obj, path: str):
        if obj is None or isinstance(obj, (bool, str)):
            return obj
        if type(obj) is int:
            return obj
        if type(obj) is float:
            return obj if math.isfinite(obj) else {"__t__": "float", "v": repr(obj)}
        if type(obj) is list:
            return [self.encode(v, f"{path}[{i}]") for i, v in enumerate(obj)]
        if type(obj) in (tuple, set, frozenset):
            items = sorted(obj, key=repr) if type(obj) is not tuple else obj
            return {"__t__": type(obj).__name__, "items": [self.encode(v, f"{path}[{i}]") for i, v in enumerate(items)]}
        if type(obj) is dict:
            if all(type(k) is str for k in obj):
                return {"__t__": "dict", "map": {k: self.encode(v, f"{path}[{k!r}]") for k, v in obj.items()}}
            return {"__t__": "dict", "items": [[self.encode(k, f"{path} key {k!r}"), self.encode(v, f"{path}[{k!r}]")]
                                               for k, v in obj.items()]}
        if isinstance(obj, np.generic):
            if obj.dtype.hasobject:
                raise UnsupportedTypeError(f"cannot save {path}: numpy object scalar")
            return {"__t__": "npscalar", "npy": self._npy(np.asarray(obj), path)}
        key = id(obj)
        if key in self.memo:
            return {"__t__": "ref", "id": self.memo[key]}
        self.memo[key] = len(self.memo)
        self.keep.append(obj)
        node = self._encode_object(obj, path)
        node["id"] = self.memo[key]
        return node

    def _encode_object(self, obj, path):
        if type(obj) is np.ndarray:
            return self.array(obj, path)
        exact = _EXACT.get(type(obj))
        if exact is not None and set(vars(obj)) <= exact[1]:
            return {"__t__": exact[0], **_BY_TAG[exact[0]].encode(self, obj, path)}
        for enc in _ENCODERS:
            if isinstance(obj, enc.types):
                return {"__t__": enc.tag, **enc.encode(self, obj, path)}
        cls = type(obj)
        if not hasattr(obj, "__dict__") or not _allowed_class(cls):
            raise UnsupportedTypeError(
                f"cannot save {path}: type {_class_path(cls)} is not supported (supported: None, bool, int, float, "
                "str, list, tuple, set, dict, numpy arrays, scalars and generators, pandas frames, fgkin and "
                "fgkin_robots objects, scikit-learn estimators; see fgkin.persist.register_encoder)")
        return _encode_generic(self, obj, path)


def _param_names(obj) -> list[str]:
    if hasattr(obj, "get_params"):
        try:
            return list(obj.get_params(deep=False))
        except Exception:   # a get_params that needs more than the attributes: fall back to the signature
            pass
    try:
        sig = inspect.signature(type(obj).__init__)
    except (TypeError, ValueError):
        return []
    return [p.name for p in sig.parameters.values()
            if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def _excluded(obj) -> set:
    out = set(getattr(type(obj), "_persist_exclude", ()))
    if isinstance(obj, FactorGraph):
        out.add("_compiled")
    return out


def _cached_properties(cls) -> set:
    """Names of the ``functools.cached_property`` attributes of ``cls`` (their values are caches)."""
    return {k for c in cls.__mro__ for k, v in vars(c).items() if isinstance(v, functools.cached_property)}


def _encode_generic(w: _Writer, obj, path):
    exclude = _excluded(obj)
    cached = _cached_properties(type(obj))
    attrs = {k: v for k, v in vars(obj).items() if k not in exclude and k not in cached}
    names = [n for n in _param_names(obj) if n in attrs]
    params = {n: w.encode(attrs[n], f"{path}.{n}") for n in names}
    state = {k: w.encode(v, f"{path}.{k}") for k, v in attrs.items() if k not in params}
    state.update({k: None for k in sorted(exclude) if k in vars(obj)})   # caches come back empty
    return {"__t__": "object", "class": _class_path(type(obj)), "params": params, "state": state}


# ------------------------------------------------------------------- reading
class _Reader:
    def __init__(self, zf: zipfile.ZipFile, path: str):
        self.zf = zf
        self.file = path
        self.memo: dict[int, object] = {}

    def fail(self, where: str, problem: str):
        raise FileFormatError(self.file, None, f"{where}: {problem}")

    def npy(self, name, where) -> np.ndarray:
        if not isinstance(name, str) or name not in self.zf.namelist():
            self.fail(where, f"array {name!r} is not in the archive")
        with self.zf.open(name) as fh:
            data = fh.read()
        a = np.load(io.BytesIO(data), allow_pickle=False)
        if not isinstance(a, np.ndarray):
            self.fail(where, f"{name} is not a .npy array")
        return a

    def array(self, node, where) -> np.ndarray:
        if node["__t__"] == "ndarray":
            return self.npy(node["npy"], where)
        dtype = np.dtype(node["dtype"])
        if dtype.hasobject or dtype.kind not in "biuf":
            self.fail(where, f"sparse array of dtype {dtype}")
        shape = tuple(int(s) for s in node["shape"])
        if any(s < 0 for s in shape):
            self.fail(where, f"negative array shape {shape}")
        if "fill_axis" in node:
            axis = node["fill_axis"]
            fill = self.npy(node["fill_npy"], where)
            if (not isinstance(axis, int) or not 0 <= axis < len(shape) or fill.dtype != dtype
                    or fill.shape != shape[:axis] + (1,) + shape[axis + 1:]):
                self.fail(where, "inconsistent fill of a sparse array")
        else:
            fill = np.frombuffer(bytes.fromhex(node["fill"]), dtype=dtype)
            if fill.size != 1:
                self.fail(where, "inconsistent fill of a sparse array")
            fill = fill.reshape(())
        idx, val = self.npy(node["idx"], where), self.npy(node["val"], where)
        size = math.prod(shape)
        if (idx.ndim != 1 or idx.dtype.kind not in "iu" or val.shape != idx.shape
                or val.dtype != dtype or (idx.size and (idx.min() < 0 or idx.max() >= size))):
            self.fail(where, "inconsistent sparse array")
        out = np.empty(shape, dtype=dtype)
        out[...] = fill
        out.reshape(-1)[idx] = val
        return out

    def decode(self, node, where: str):
        if node is None or isinstance(node, (bool, int, float, str)):
            return node
        if isinstance(node, list):
            return [self.decode(v, f"{where}[{i}]") for i, v in enumerate(node)]
        if not isinstance(node, dict) or "__t__" not in node:
            self.fail(where, f"unexpected entry {str(node)[:60]!r}")
        tag = node["__t__"]
        if tag == "ref":
            ref = node["id"]
            if not isinstance(ref, int) or ref not in self.memo:
                self.fail(where, f"reference to unknown object {ref!r}")
            return self.memo[ref]
        if tag == "float":
            if node["v"] not in ("nan", "inf", "-inf"):
                self.fail(where, f"bad float {node['v']!r}")
            return float(node["v"])
        if tag in ("tuple", "set", "frozenset"):
            items = [self.decode(v, f"{where}[{i}]") for i, v in enumerate(node["items"])]
            return {"tuple": tuple, "set": set, "frozenset": frozenset}[tag](items)
        if tag == "dict":
            if "map" in node:
                return {str(k): self.decode(v, f"{where}[{k!r}]") for k, v in node["map"].items()}
            return {self.decode(k, f"{where} key"): self.decode(v, f"{where}[{k!r}]") for k, v in node["items"]}
        if tag == "npscalar":
            a = self.npy(node["npy"], where)
            if a.ndim != 0:
                self.fail(where, "numpy scalar is not 0-dimensional")
            return a[()]
        if tag in ("ndarray", "sparse"):
            out = self.array(node, where)
        elif tag == "object":
            return self._decode_generic(node, where)
        elif tag in _BY_TAG:
            out = _BY_TAG[tag].decode(self, node, where)
        else:
            self.fail(where, f"unknown entry type {tag!r} (written by a newer fgkin?)")
        self._remember(node, out, where)
        return out

    def _remember(self, node, obj, where):
        if "id" in node:
            if not isinstance(node["id"], int) or node["id"] in self.memo:
                self.fail(where, f"bad object id {node['id']!r}")
            self.memo[node["id"]] = obj

    def _decode_generic(self, node, where):
        cls = _find_class(node["class"])
        if cls is None:
            self.fail(where, f"class {node['class']!r} is not one that fgkin restores "
                             "(only fgkin / fgkin_robots classes and register_class ones)")
        obj = cls.__new__(cls)
        self._remember(node, obj, where)
        for part in ("params", "state"):
            fields = node[part]
            if not isinstance(fields, dict):
                self.fail(where, f"{part} is not a mapping")
            for k, v in fields.items():
                obj.__dict__[str(k)] = self.decode(v, f"{where}.{k}")
        # an estimator saved before one of its constructor parameters existed gets that parameter's default
        # (the behaviour it had then), so get_params, clone and fit work on it
        names = getattr(cls, "_get_param_names", None)
        if callable(names):
            sig = inspect.signature(cls.__init__).parameters
            for name in names():
                if name not in obj.__dict__ and name in sig and sig[name].default is not inspect.Parameter.empty:
                    obj.__dict__[name] = sig[name].default
        return obj


# -------------------------------------------------------- fgkin's own types
def _enc_variable(w, v, path):
    return {"name": v.name, "cardinality": v.cardinality, "labels": w.encode(v.labels, f"{path}.labels")}


def _dec_variable(r, n, where):
    return Variable(n["name"], n["cardinality"], r.decode(n["labels"], f"{where}.labels"))


def _enc_code(w, c, path):
    return {"name": c.name, "low": c.low, "high": c.high, "n_neurons": c.cardinality,
            "centres": w.array(c.centres, f"{path}.centres"), "widths": w.array(c.widths, f"{path}.widths"),
            "width_factor": w.encode(c.width_factor, path), "tail": w.encode(c.tail, path), "clip": c.clip,
            "labels": w.encode(c.labels, f"{path}.labels")}


def _dec_code(r, n, where):
    c = PopulationCode(n["name"], r.decode(n["low"], where), r.decode(n["high"], where), n["n_neurons"],
                       r.array(n["centres"], where), r.array(n["widths"], where),
                       width_factor=r.decode(n["width_factor"], where), tail=r.decode(n["tail"], where),
                       clip=n["clip"])
    c.labels = r.decode(n["labels"], where)
    return c


def _enc_factor(w, f, path):
    return {"variables": list(f.variables), "values": w.array(f.values, f"{path}.values"), "name": f.name}


def _dec_factor(r, n, where):
    return Factor([str(v) for v in n["variables"]], r.array(n["values"], f"{where}.values"), n["name"])


def _enc_graph(w, g, path):
    return {"variables": [w.encode(v, f"{path}.variables[{k!r}]") for k, v in g.variables.items()],
            "factors": [w.encode(f, f"{path}.factors[{i}]") for i, f in enumerate(g.factors)]}


def _dec_graph(r, n, where):
    g = FactorGraph()
    for i, v in enumerate(n["variables"]):
        var = r.decode(v, f"{where}.variables[{i}]")
        if not isinstance(var, Variable):
            r.fail(where, f"variable {i} is a {type(var).__name__}")
        g.add_variable(var)
    for i, f in enumerate(n["factors"]):
        fac = r.decode(f, f"{where}.factors[{i}]")
        if not isinstance(fac, Factor):
            r.fail(where, f"factor {i} is a {type(fac).__name__}")
        g.add_factor(fac)
    return g


def _enc_kdtree(w, t, path):
    return {"data": w.array(np.asarray(t.data), f"{path}.data"), "leafsize": int(t.leafsize),
            "kind": type(t).__name__}


def _dec_kdtree(r, n, where):
    from scipy.spatial import KDTree, cKDTree

    cls = {"cKDTree": cKDTree, "KDTree": KDTree}.get(n["kind"])
    if cls is None:
        r.fail(where, f"unknown KD-tree type {n['kind']!r}")
    return cls(r.array(n["data"], where), leafsize=int(n["leafsize"]))


_BIT_GENERATORS = ("PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64")


def _enc_generator(w, g, path):
    return {"state": w.encode(g.bit_generator.state, f"{path}.state")}


def _dec_generator(r, n, where):
    state = r.decode(n["state"], where)
    kind = state.get("bit_generator") if isinstance(state, dict) else None
    if kind not in _BIT_GENERATORS:
        r.fail(where, f"unknown bit generator {kind!r}")
    bg = getattr(np.random, kind)()
    bg.state = state
    return np.random.Generator(bg)


def _enc_frame(w, df, path):
    return {"columns": w.encode(list(df.columns), f"{path}.columns"),
            "index": w.encode(_column(df.index), f"{path}.index"),
            "data": [w.encode(_column(df.iloc[:, i]), f"{path}[{c!r}]") for i, c in enumerate(df.columns)]}


def _column(s):
    a = s.to_numpy()
    return list(a) if a.dtype.hasobject else a


def _dec_frame(r, n, where):
    import pandas as pd

    cols = r.decode(n["columns"], where)
    df = pd.DataFrame(dict(enumerate(r.decode(d, where) for d in n["data"])), index=r.decode(n["index"], where))
    df.columns = pd.Index(cols)
    return df


def _enc_series(w, s, path):
    return {"name": w.encode(s.name, path), "index": w.encode(_column(s.index), f"{path}.index"),
            "values": w.encode(_column(s), f"{path}.values")}


def _dec_series(r, n, where):
    import pandas as pd

    return pd.Series(r.decode(n["values"], where), index=r.decode(n["index"], where), name=r.decode(n["name"], where))


_BUILTIN_TAGS = {"float", "tuple", "set", "frozenset", "dict", "ndarray", "sparse", "npscalar", "object", "ref"}


# fgkin's own types are matched on their exact class and only while they hold nothing but their usual
# attributes; a subclass or an instance with more attributes is an ``object`` node, so nothing it adds is lost.
_EXACT = {Variable: ("Variable", {"name", "cardinality", "labels"}),
          PopulationCode: ("PopulationCode", {"name", "cardinality", "labels", "low", "high", "tail", "clip",
                                              "width_factor", "centres", "widths"}),
          Factor: ("Factor", {"name", "variables", "values"}),
          FactorGraph: ("FactorGraph", {"variables", "factors", "_compiled"})}


def _register_builtins():
    for tag, enc, dec in (("Variable", _enc_variable, _dec_variable), ("PopulationCode", _enc_code, _dec_code),
                          ("Factor", _enc_factor, _dec_factor), ("FactorGraph", _enc_graph, _dec_graph)):
        _BY_TAG[tag] = _Encoder(tag, (), enc, dec)
    from scipy.spatial import cKDTree

    register_encoder("ckdtree", cKDTree, _enc_kdtree, _dec_kdtree)
    register_encoder("generator", np.random.Generator, _enc_generator, _dec_generator)
    import pandas as pd

    register_encoder("frame", pd.DataFrame, _enc_frame, _dec_frame)
    register_encoder("series", pd.Series, _enc_series, _dec_series)


_register_builtins()

# ----------------------------------------------------------------- the API
def save(obj: object, path: PathLike) -> Path:
    """Save a factor graph, an estimator or any supported value to a file.

    Parameters
    ----------
    obj : FactorGraph, estimator or value
        A :class:`~fgkin.FactorGraph`, a fitted (or unfitted) estimator of
        ``fgkin`` / ``fgkin_robots``, or a value built of the supported types
        (see the module documentation).
    path : str or path-like
        Where to write (conventionally ``*.fgz``). Written atomically: a
        temporary file in the same folder renamed into place.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    UnsupportedTypeError
        An attribute has a type the format cannot store; the message names it
        (for example ``ArmIK.model_.tree_``). Nothing is written.
    FileFormatError
        The file cannot be written (missing folder, no permission, full
        disk, ...): the message names it; an existing file is left as it was.

    Examples
    --------
    >>> import os, tempfile, numpy as np, fgkin
    >>> g = fgkin.FactorGraph([fgkin.Variable("rain", 2, ["no", "yes"]), fgkin.PopulationCode("t", 0, 30, 7)])
    >>> _ = g.add_factor(["rain", "t"], np.arange(14.0).reshape(2, 7) + 1, name="weather")
    >>> path = os.path.join(tempfile.mkdtemp(), "weather.fgz")
    >>> _ = fgkin.save(g, path)
    >>> h = fgkin.load(path)
    >>> h.variables["rain"].labels, h.variables["t"].centres[:3]
    (['no', 'yes'], array([ 0.,  5., 10.]))
    >>> bool(np.array_equal(h.factors[0].values, g.factors[0].values)), h.factors[0].name
    (True, 'weather')
    """
    from . import __version__

    path = Path(path)
    with atomic_open(path, "wb") as fh:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
            w = _Writer(zf)
            root = w.encode(obj, type(obj).__name__)
            manifest = {"format": "fgkin", "format_version": list(FORMAT_VERSION), "fgkin_version": __version__,
                        "root": root}
            zf.writestr(MANIFEST, json.dumps(manifest, indent=1, allow_nan=False))
    return path


def load(path: PathLike, expected: type | tuple | None = None) -> object:
    """Load what :func:`save` wrote.

    Parameters
    ----------
    path : str or path-like
        A file written by :func:`save`.
    expected : type or tuple of type, optional
        Refuse a file that holds anything else.

    Returns
    -------
    object
        The saved object, equal to the original (tables bit for bit; an
        estimator predicts exactly as before).

    Raises
    ------
    FileFormatError
        The file is not an fgkin file, is truncated or tampered with, has a
        newer major format version, names a class fgkin does not restore, or
        holds something other than ``expected``.
    FileNotFoundError
        No such file.

    Examples
    --------
    >>> import os, tempfile, fgkin
    >>> path = os.path.join(tempfile.mkdtemp(), "x.fgz")
    >>> _ = fgkin.save({"codes": (fgkin.PopulationCode("x", 0, 1, 5),), "k": 3}, path)
    >>> fgkin.load(path)
    {'codes': (PopulationCode('x', 0.0, 1.0, n_neurons=5),), 'k': 3}
    """
    name = str(path)
    with open(path, "rb") as fh:
        raw = fh.read()
    try:
        zf = zipfile.ZipFile(io.BytesIO(raw))
    except Exception as e:   # BadZipFile, but a mangled directory can raise NotImplementedError, struct.error, ...
        raise FileFormatError(name, None, f"not an fgkin model file (not a readable zip archive: {e})") from None
    try:
        with zf:
            try:
                manifest = json.loads(zf.read(MANIFEST).decode("utf-8"))
            except KeyError:
                raise FileFormatError(name, None, f"not an fgkin model file (no {MANIFEST})") from None
            if not isinstance(manifest, dict) or manifest.get("format") != "fgkin":
                raise FileFormatError(name, None, "not an fgkin model file (manifest has no format 'fgkin')")
            version = manifest.get("format_version")
            if (not isinstance(version, list) or len(version) != 2
                    or not all(isinstance(v, int) and not isinstance(v, bool) for v in version)):
                raise FileFormatError(name, None, f"bad format_version {version!r}")
            if version[0] > FORMAT_VERSION[0]:
                from . import __version__

                raise FileFormatError(name, None, f"written in format version {version[0]}.{version[1]} "
                                                  f"(by fgkin {manifest.get('fgkin_version')}); this fgkin "
                                                  f"({__version__}) reads format {FORMAT_VERSION[0]}.x: upgrade fgkin")
            obj = _Reader(zf, name).decode(manifest["root"], "root")
    except FileFormatError:
        raise
    except Exception as e:   # truncated, tampered or inconsistent: whatever broke, it is the file's fault
        raise FileFormatError(name, None, f"corrupt or tampered model file ({type(e).__name__}: {e})") from e
    if expected is not None and not isinstance(obj, expected):
        want = expected if isinstance(expected, tuple) else (expected,)
        raise FileFormatError(name, None, f"holds a {type(obj).__name__}, expected "
                                          f"{' or '.join(t.__name__ for t in want)}")
    return obj
