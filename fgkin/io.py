"""Reading and writing the libDAI ``.fg`` and UAI 2014 formats.

Variables read from these files are named by their integer labels as strings
(``"0"``, ``"1"``, ...).
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, TYPE_CHECKING, TextIO

import numpy as np

from ._typing import PathLike
from .errors import FileFormatError, ModelError
from .factors import Factor
from .graph import FactorGraph

if TYPE_CHECKING:
    import pandas as pd

    from .inference import InferenceResult

__all__ = ["DEFAULT_MAX_CELLS", "read_fg", "write_fg", "read_uai", "read_uai_evidence", "write_uai_result",
           "read_uai_marginals", "write_text_atomic", "write_bytes_atomic", "atomic_open",
           "check_output_path", "read_text", "parse_int", "parse_float"]


DEFAULT_MAX_CELLS = 2**26
"""Default bound on what a model file may declare: table cells plus variable
states, summed over the file (2**26, 0.5 GiB of float64). Readers check the
declared sizes against it before allocating anything; pass ``max_cells=`` to
read a larger model."""

_INT = re.compile(r"[+-]?[0-9]+", re.ASCII)
_FLOAT = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)


def parse_int(text: str):
    """An integer written in ASCII digits with an optional sign, else None.

    Stricter than :func:`int`, which also accepts ``"1_0"`` and non-ASCII
    digits (Arabic-Indic, full-width, ...).

    Parameters
    ----------
    text : str
        One token.

    Returns
    -------
    int or None
        The integer, or None if ``text`` is not one.

    Examples
    --------
    >>> from fgkin.io import parse_int
    >>> parse_int("-12"), parse_int("1_0"), parse_int("\u0661")
    (-12, None, None)
    """
    if len(text) > 40 or not _INT.fullmatch(text):
        return None
    return int(text)


def parse_float(text: str):
    """A decimal number (``12``, ``-1.5``, ``.5``, ``2e-3``) in ASCII, else None.

    Stricter than :func:`float`, which also accepts ``"1_0.5"``, ``"nan"``,
    ``"infinity"`` and non-ASCII digits.

    Parameters
    ----------
    text : str
        One token.

    Returns
    -------
    float or None
        The number, or None if ``text`` is not one.
    """
    if len(text) > 400 or not _FLOAT.fullmatch(text):
        return None
    return float(text)


class _Tokens:
    """Whitespace tokens with their line numbers, comments (``#``) removed."""

    def __init__(self, path, text, comments=True):
        self.path = path
        self.toks = []
        lines = text.splitlines()
        for ln, line in enumerate(lines, 1):
            if comments and line.lstrip().startswith("#"):
                continue
            self.toks.extend((t, ln) for t in line.split())
        self.i = 0
        self.last_line = max(1, len(lines))

    def _next(self, what):
        if self.i >= len(self.toks):
            raise FileFormatError(self.path, self.last_line, f"file ends early: expected {what}")
        t = self.toks[self.i]
        self.i += 1
        return t

    def int(self, what, lo=None, hi=None):
        t, ln = self._next(what)
        v = parse_int(t)
        if v is None:
            raise FileFormatError(self.path, ln, f"expected {what} (an integer in ASCII digits), got {t[:40]!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
            raise FileFormatError(self.path, ln, f"{what} must be {rng}, got {v}")
        return v

    def float(self, what):
        t, ln = self._next(what)
        v = parse_float(t)
        if v is None:
            raise FileFormatError(self.path, ln,
                                  f"expected {what} (a finite non-negative decimal number), got {t[:40]!r}")
        if not np.isfinite(v) or v < 0:
            raise FileFormatError(self.path, ln, f"{what} must be finite and non-negative, got {t[:40]}")
        return v

    @property
    def line(self):
        return self.toks[self.i][1] if self.i < len(self.toks) else self.last_line

    def done(self):
        if self.i < len(self.toks):
            t, ln = self.toks[self.i]
            raise FileFormatError(self.path, ln, f"unexpected extra content {t[:40]!r}")


class _Budget:
    """Running total of declared cells, refused past ``max_cells`` before any allocation."""

    def __init__(self, path, max_cells):
        if isinstance(max_cells, bool) or not isinstance(max_cells, (int, np.integer)) or max_cells < 1:
            raise ModelError(f"max_cells must be a positive integer, got {max_cells!r}")
        self.path, self.max_cells, self.used = path, int(max_cells), 0

    def take(self, n, line, what):
        if n > self.max_cells - self.used:
            raise FileFormatError(self.path, line, f"{what} declares {n:,} cells, which with the {self.used:,} "
                                                   f"before it exceeds the limit of {self.max_cells:,} cells "
                                                   f"(pass max_cells= to read a larger model)")
        self.used += n


def read_text(path):
    """Read a UTF-8 text file strictly.

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    path : Path
        The file's path.
    text : str
        Its content, without a leading byte-order mark.

    Raises
    ------
    FileFormatError
        Naming the line of the first byte that is not UTF-8, or why the
        file cannot be read.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise FileFormatError(repr(path), None, f"expected a file path, got {type(path).__name__}")
    path = Path(path)
    try:
        data = path.read_bytes()
    except (OSError, ValueError) as exc:  # ValueError: a NUL character in the path
        raise FileFormatError(path, None, f"cannot read: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise FileFormatError(path, line, f"byte 0x{data[exc.start]:02x} is not UTF-8 text "
                                          f"(expected a UTF-8 or ASCII text file)") from None
    return path, text.removeprefix("\ufeff")


def check_output_path(path) -> Path:
    """Check that a file can be written at a path.

    Parameters
    ----------
    path : str or path-like
        The file to write.

    Returns
    -------
    Path
        ``path``, if its folder exists and it is not itself a folder.

    Raises
    ------
    FileFormatError
        Saying why not (not a path, a folder, a missing folder).
    """
    if not isinstance(path, (str, os.PathLike)):
        raise FileFormatError(repr(path), None, f"expected a file path, got {type(path).__name__}")
    path = Path(path)
    if str(path) == "" or path.is_dir():
        raise FileFormatError(path, None, "cannot write: it is a folder")
    folder = path.parent
    if not folder.is_dir():
        why = "is not a folder" if folder.exists() else "does not exist"
        raise FileFormatError(path, None, f"cannot write: folder {str(folder)!r} {why}")
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write text (UTF-8) to a file atomically.

    Parameters
    ----------
    path : str or path-like
        The file to write; its folder must exist.
    text : str
        The whole content, encoded as UTF-8.

    Raises
    ------
    FileFormatError
        The file cannot be written (see :func:`atomic_open`); an existing
        file is left as it was.

    See Also
    --------
    atomic_open, write_bytes_atomic
    """
    write_bytes_atomic(path, text.encode("utf-8"))


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write bytes to a file atomically (through :func:`atomic_open`).

    Parameters
    ----------
    path : str or path-like
        The file to write; its folder must exist.
    data : bytes
        The whole content.

    Raises
    ------
    FileFormatError
        The file cannot be written (missing folder, a folder, no permission,
        full disk, ...); the message names the file and the reason. An
        existing file is left as it was and no temporary file remains.

    Examples
    --------
    >>> import os, tempfile
    >>> from fgkin.io import write_bytes_atomic
    >>> path = os.path.join(tempfile.mkdtemp(), "x.bin")
    >>> write_bytes_atomic(path, b"abc")
    >>> open(path, "rb").read()
    b'abc'
    """
    with atomic_open(path, "wb") as f:
        f.write(data)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb", *, encoding: str | None = None) -> Iterator[IO]:
    """Open a file for writing so that it appears whole or not at all.

    The ``with`` block writes to a temporary file in the target's folder
    (created with the permissions of the file it replaces, else 0o644); when
    the block ends normally the file is flushed to disk (``fsync``) and
    renamed over ``path`` (``os.replace``). If the block or the writing
    fails, the temporary file is removed and an existing ``path`` is left as
    it was.

    Parameters
    ----------
    path : str or path-like
        The file to write; its folder must exist.
    mode : {"wb", "w"}
        Binary or text.
    encoding : str, optional
        Text mode only (default UTF-8).

    Yields
    ------
    file object
        The open temporary file.

    Raises
    ------
    FileFormatError
        The file cannot be written (missing folder, a folder, no permission,
        full disk, ...): an ``OSError`` while opening, writing, syncing or
        renaming, reported with the file's name and the reason. Any other
        exception raised inside the block propagates unchanged (after the
        clean-up).
    ValueError
        ``mode`` is neither ``"wb"`` nor ``"w"``, or ``encoding`` is given
        with ``"wb"``.

    Examples
    --------
    >>> import os, tempfile
    >>> from fgkin.io import atomic_open
    >>> path = os.path.join(tempfile.mkdtemp(), "out.txt")
    >>> with atomic_open(path, "w") as f:
    ...     _ = f.write("all or nothing\\n")
    >>> open(path).read()
    'all or nothing\\n'
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open: mode must be 'wb' or 'w', not {mode!r}")
    if mode == "wb" and encoding is not None:
        raise ValueError("atomic_open: encoding is for text mode ('w')")
    path = check_output_path(path)

    def failed(exc):
        return FileFormatError(path, None, f"cannot write: {getattr(exc, 'strerror', None) or exc}")

    tmp = None
    try:
        try:
            perm = path.stat().st_mode & 0o777 if path.exists() else 0o644
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            os.chmod(tmp, perm)
            f = os.fdopen(fd, mode, **({"encoding": encoding or "utf-8"} if mode == "w" else {}))
        except (OSError, ValueError) as exc:
            raise failed(exc) from None
        try:
            with f:
                yield f
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
            tmp = None
        except OSError as exc:
            raise failed(exc) from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def read_fg(path: PathLike, *, max_cells: int = DEFAULT_MAX_CELLS) -> FactorGraph:
    """Read a libDAI factor-graph file.

    Tables are stored with the first listed variable changing fastest; omitted
    entries are zero.

    Parameters
    ----------
    path : str or Path
    max_cells : int
        Refuse a file whose tables and variables declare more than this many
        cells in all (:data:`DEFAULT_MAX_CELLS`); checked before allocating.

    Returns
    -------
    FactorGraph
        Variables named by their integer labels as strings, in label order.

    Raises
    ------
    FileFormatError
        Naming file and line on malformed input: text that is not UTF-8, a
        token that is not a number in ASCII digits, a variable given two
        different cardinalities, a table over the size limit, ...

    Examples
    --------
    >>> import os, tempfile, fgkin
    >>> path = os.path.join(tempfile.mkdtemp(), "pair.fg")
    >>> _ = open(path, "w").write("1\\n\\n2\\n0 1\\n2 2\\n4\\n0 0.9\\n1 0.1\\n2 0.2\\n3 0.8\\n")
    >>> g = fgkin.read_fg(path)
    >>> list(g.variables), g.factors[0].values.tolist()
    (['0', '1'], [[0.9, 0.2], [0.1, 0.8]])
    """
    path, text = read_text(path)
    budget = _Budget(path, max_cells)
    tk = _Tokens(path, text)
    nf = tk.int("the number of factors", 0)
    g = FactorGraph()
    cards = {}
    for fi in range(nf):
        nv = tk.int(f"the number of variables of factor {fi}", 1)
        ln = tk.line
        labels = [tk.int(f"a variable label of factor {fi}", 0) for _ in range(nv)]
        if len(set(labels)) != nv:
            raise FileFormatError(path, ln, f"factor {fi} lists a variable twice: {labels}")
        dims_line = tk.line
        dims = [tk.int(f"a cardinality of factor {fi}", 1) for _ in range(nv)]
        for lab, d in zip(labels, dims):
            if cards.setdefault(lab, d) != d:
                raise FileFormatError(path, dims_line, f"factor {fi}: variable {lab} has cardinality {d}, "
                                                     f"but {cards[lab]} in an earlier factor")
        size = math.prod(dims)  # exact (Python integers): no overflow
        budget.take(size, dims_line, f"factor {fi} (cardinalities {dims})")
        nnz = tk.int(f"the number of entries of factor {fi}", 0, size)
        flat = np.zeros(size)
        for _ in range(nnz):
            k = tk.int(f"an entry index of factor {fi}", 0, size - 1)
            flat[k] = tk.float(f"an entry value of factor {fi}")
        table = flat.reshape(dims, order="F")
        for lab, d in zip(labels, dims):
            if str(lab) not in g.variables:
                budget.take(d, dims_line, f"variable {lab}")
                g.add_variable(str(lab), d)
        g.add_factor(Factor([str(x) for x in labels], table, name=f"f{fi}"))
    tk.done()
    return _sorted_variables(g)


def _sorted_variables(g):
    """Same graph with its variables ordered by integer label."""
    out = FactorGraph()
    for name in sorted(g.variables, key=int):
        out.add_variable(g.variables[name])
    for f in g.factors:
        out.add_factor(f)
    return out


def write_fg(graph: FactorGraph, path: PathLike, *, name_map: bool = False) -> dict | None:
    """Write a graph in libDAI ``.fg`` format (all entries, 17 significant digits).

    Parameters
    ----------
    graph : FactorGraph
    path : str or path-like
        Written atomically (:func:`write_text_atomic`): a failure leaves an
        existing file intact.
    name_map : bool
        False (default): variable names must be non-negative integers (as
        strings), since the format labels variables by integers. True: any
        names; variable ``i`` of ``graph.variables`` (in order) is written as
        label ``i``, and the map is written as a comment line at the top of
        the file (``# fgkin names: {"0": "name", ...}``, JSON; libDAI skips
        leading ``#`` lines) and returned.

    Returns
    -------
    dict or None
        With ``name_map``: ``{name: label}``. The format keeps only the
        variables' cardinalities and the tables (no state labels or
        population codes, and no variable that is in no factor); use
        :func:`fgkin.save` to keep everything.

    Raises
    ------
    ModelError
        A variable name is not a non-negative integer and ``name_map`` is False.
    FileFormatError
        The file cannot be written (missing folder, a folder, full disk, ...).

    Examples
    --------
    >>> import json, os, tempfile, fgkin
    >>> from pathlib import Path
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("rain", 2); _ = g.add_variable("wet grass", 2)
    >>> _ = g.add_factor(["rain", "wet grass"], [[0.9, 0.1], [0.2, 0.8]])
    >>> path = os.path.join(tempfile.mkdtemp(), "g.fg")
    >>> fgkin.write_fg(g, path, name_map=True)
    {'rain': '0', 'wet grass': '1'}
    >>> h = fgkin.read_fg(path)
    >>> first = Path(path).read_text().splitlines()[0]
    >>> names = json.loads(first.split(":", 1)[1])
    >>> [names[v] for v in h.factors[0].variables]
    ['rain', 'wet grass']
    """
    labels = {n: n for n in graph.variables}
    header = []
    if name_map:
        import json

        labels = {n: str(i) for i, n in enumerate(graph.variables)}
        header = ["# fgkin names: " + json.dumps({lab: n for n, lab in labels.items()})]
    else:
        for n in graph.variables:
            if not (n.isascii() and n.isdigit()):
                raise ModelError(f"variable {n!r}: the .fg format needs non-negative integer names "
                                 "(or pass name_map=True)")
    lines = header + [str(len(graph.factors)), ""]
    for f in graph.factors:
        lines.append(str(len(f.variables)))
        lines.append(" ".join(labels[v] for v in f.variables))
        lines.append(" ".join(str(k) for k in f.values.shape))
        flat = f.values.ravel(order="F")
        lines.append(str(flat.size))
        lines.extend(f"{k} {v:.17g}" for k, v in enumerate(flat))
        lines.append("")
    write_text_atomic(path, "\n".join(lines))
    return labels if name_map else None


def read_uai(path: PathLike, *, max_cells: int = DEFAULT_MAX_CELLS) -> FactorGraph:
    """Read a UAI 2014 model file (``MARKOV`` or ``BAYES``).

    Tables are in C order (last scope variable fastest). A function of arity
    0 (a constant ``c``, as in the competition's PR problems) multiplies the
    partition function by ``c``; it is kept as a factor over variable 0 whose
    every entry is ``c``, which multiplies Z by exactly ``c`` and keeps one
    factor per function of the file.

    Parameters
    ----------
    path : str or Path
    max_cells : int
        Refuse a file whose functions and variables declare more than this
        many cells in all (:data:`DEFAULT_MAX_CELLS`); checked before allocating.

    Returns
    -------
    FactorGraph
        Variables named ``"0"``, ``"1"``, ...; factor ``i`` is function ``i``.

    Raises
    ------
    FileFormatError
        Naming file and line on malformed input.

    Examples
    --------
    >>> import os, tempfile, fgkin
    >>> path = os.path.join(tempfile.mkdtemp(), "pair.uai")
    >>> _ = open(path, "w").write("MARKOV\\n2\\n2 2\\n1\\n2 0 1\\n\\n4\\n0.9 0.1 0.2 0.8\\n")
    >>> g = fgkin.read_uai(path)
    >>> list(g.variables), g.factors[0].values.tolist()
    (['0', '1'], [[0.9, 0.1], [0.2, 0.8]])
    >>> round(float(fgkin.infer(g).marginals["1"][1]), 4)
    0.45
    """
    path, text = read_text(path)
    budget = _Budget(path, max_cells)
    tk = _Tokens(path, text, comments=False)
    t, ln = tk._next("the network type")
    if t.upper() not in ("MARKOV", "BAYES"):
        raise FileFormatError(path, ln, f"first token must be MARKOV or BAYES, got {t[:40]!r}")
    nv = tk.int("the number of variables", 0)
    cards = []
    for i in range(nv):
        ln = tk.line
        cards.append(tk.int(f"the cardinality of variable {i}", 1))
        budget.take(cards[-1], ln, f"variable {i}")
    nf = tk.int("the number of functions", 0)
    scopes = []
    for fi in range(nf):
        ln = tk.line
        k = tk.int(f"the arity of function {fi}", 0)
        sc = [tk.int(f"a variable index in the scope of function {fi}", 0, nv - 1) for _ in range(k)]
        if len(set(sc)) != k:
            raise FileFormatError(path, ln, f"function {fi} lists a variable twice: {sc}")
        if not sc and nv == 0:
            raise FileFormatError(path, ln, f"function {fi} is a constant, but the model has no variable "
                                            f"to carry it")
        budget.take(math.prod(cards[v] for v in sc), ln, f"function {fi} (scope {sc})")
        scopes.append(sc)
    g = FactorGraph()
    for i, c in enumerate(cards):
        g.add_variable(str(i), c)
    for fi, sc in enumerate(scopes):
        ln = tk.line
        size = math.prod(cards[v] for v in sc)
        n = tk.int(f"the number of entries of function {fi}", 0)
        if n != size:
            raise FileFormatError(path, ln, f"function {fi} has {n} entries but its scope "
                                            f"{sc} has {size} configurations")
        vals = np.array([tk.float(f"entry of function {fi}") for _ in range(n)])
        if sc:
            g.add_factor(Factor([str(v) for v in sc], vals.reshape([cards[v] for v in sc]), name=f"f{fi}"))
        else:  # a constant: a factor over variable 0 with every entry equal to it multiplies Z by it
            g.add_factor(Factor(["0"], np.full(cards[0], vals[0]), name=f"f{fi}"))
    tk.done()
    return g


def _evidence_samples(path, graph=None):
    """Samples of a UAI evidence file, each a dict ``{variable name: state}``.

    Two layouts exist: the UAI 2014 one (``n v1 s1 ... vn sn``, one sample)
    and the older multi-sample one (a sample count, then per sample
    ``n v1 s1 ...``). A file that fits the first is read as such; otherwise
    it must fit the second exactly.
    """
    path, text = read_text(path)
    tk = _Tokens(path, text, comments=False)
    toks = tk.toks
    if not toks:
        return [{}]
    first = tk.int("the number of observed variables (or of samples)", 0)
    if len(toks) == 2 * first + 1:
        starts = [0]
    else:
        starts, i = [], 1
        for _ in range(first):
            n = parse_int(toks[i][0]) if i < len(toks) else None
            if n is None or n < 0 or i + 1 + 2 * n > len(toks):
                starts = None
                break
            starts.append(i)
            i += 1 + 2 * n
        if starts is None or i != len(toks):
            raise FileFormatError(path, toks[0][1], f"expected {first} observations (2 numbers each) after the "
                                                    f"count, found {len(toks) - 1} numbers; nor do the numbers "
                                                    f"form {first} samples of the multi-sample layout")
    samples = []
    for s, i0 in enumerate(starts):
        tk.i = i0
        n = tk.int("the number of observed variables", 0)
        ev, where = {}, "" if len(starts) == 1 else f" (sample {s})"
        for _ in range(n):
            ln = tk.line
            v = tk.int("an observed variable index", 0)
            st = tk.int(f"the observed state of variable {v}", 0)
            name = str(v)
            if graph is not None:
                if name not in graph.variables:
                    raise FileFormatError(path, ln, f"variable {v} is not in the model{where}")
                k = graph.variables[name].cardinality
                if st >= k:
                    raise FileFormatError(path, ln, f"variable {v} has {k} states, observed state {st}{where}")
            if ev.get(name, st) != st:
                raise FileFormatError(path, ln, f"contradictory evidence{where}: variable {v} observed in "
                                                f"state {ev[name]} and in state {st}")
            ev[name] = st
        samples.append(ev)
    return samples


def read_uai_evidence(path: PathLike, graph: FactorGraph | None = None) -> dict | pd.DataFrame:
    """Read a UAI evidence file.

    Accepts the UAI 2014 single-sample layout (``n v1 s1 v2 s2 ...``) and the
    older multi-sample layout (a sample count, then ``n v1 s1 ...`` per
    sample). States are checked against ``graph`` when given.

    Parameters
    ----------
    path : str or path-like
        The evidence file.
    graph : FactorGraph, optional
        The model (from :func:`read_uai`), to check variables and states.

    Returns
    -------
    dict or pandas.DataFrame
        One sample: ``{variable name: state}``. Several samples: a DataFrame
        with one row per sample and one column per observed variable, of
        pandas' nullable ``Int64`` dtype, ``<NA>`` where a sample does not
        observe the variable.

    Raises
    ------
    FileFormatError
        Malformed file, a variable or state outside the model, or a
        variable observed twice in different states (contradictory evidence).

    Examples
    --------
    >>> import os, tempfile, fgkin
    >>> folder = tempfile.mkdtemp()
    >>> _ = open(os.path.join(folder, "one.evid"), "w").write("1 0 1\\n")
    >>> fgkin.read_uai_evidence(os.path.join(folder, "one.evid"))
    {'0': 1}
    >>> _ = open(os.path.join(folder, "two.evid"), "w").write("2\\n1 0 1\\n2 0 0 1 1\\n")
    >>> fgkin.read_uai_evidence(os.path.join(folder, "two.evid"))["0"].tolist()
    [1, 0]
    """
    samples = _evidence_samples(path, graph)
    if len(samples) == 1:
        return samples[0]
    import pandas as pd

    cols = list(dict.fromkeys(k for s in samples for k in s))
    return pd.DataFrame({c: pd.array([s.get(c) for s in samples], dtype="Int64") for c in cols},
                        index=pd.RangeIndex(len(samples), name="sample"))


def write_uai_result(path_or_file: PathLike | TextIO | None, task: str, result: InferenceResult,
                     graph: FactorGraph) -> str:
    """Write (and return) a result in the UAI output format.

    Parameters
    ----------
    path_or_file : str, path-like, text stream or None
        A path (written atomically, :func:`write_text_atomic`), an open text
        stream, or None to only return the text.
    task : {"MAR", "PR", "MAP"}
        Marginals, log10 Z, or the MAP state (case-insensitive).
    result : InferenceResult
        From :func:`fgkin.infer` (``mode="max"`` for MAP), unbatched.
    graph : FactorGraph
        The model; variables are written in its order.

    Returns
    -------
    str
        The text written.

    Raises
    ------
    ModelError
        An unknown task.
    FileFormatError
        The path cannot be written.

    Examples
    --------
    >>> import io, fgkin
    >>> g = fgkin.FactorGraph()
    >>> _ = g.add_variable("0", 2); _ = g.add_variable("1", 2)
    >>> _ = g.add_factor(["0", "1"], [[0.9, 0.1], [0.2, 0.8]])
    >>> stream = io.StringIO()
    >>> print(fgkin.write_uai_result(stream, "MAR", fgkin.infer(g), g), end="")
    MAR
    2 2 0.5 0.5 2 0.55 0.45
    >>> stream.getvalue().startswith("MAR")
    True
    """
    task = str(task).upper()
    names = list(graph.variables)
    if task == "MAR":
        parts = [str(len(names))]
        for n in names:
            m = np.asarray(result.marginals[n])
            parts.append(str(m.size) + " " + " ".join(f"{p:.6g}" for p in m))
        body = "MAR\n" + " ".join(parts) + "\n"
    elif task == "PR":
        body = f"PR\n{result.log_z / np.log(10):.6f}\n"
    elif task == "MAP":
        body = "MAP\n" + " ".join([str(len(names))] + [str(result.map_state[n]) for n in names]) + "\n"
    else:
        raise ModelError(f"task must be MAR, PR or MAP, got {task!r}")
    if path_or_file is not None:
        if hasattr(path_or_file, "write"):
            path_or_file.write(body)
        else:
            write_text_atomic(path_or_file, body)
    return body


def read_uai_marginals(path: PathLike) -> list[np.ndarray]:
    """Read a UAI ``MAR`` result file (as :func:`write_uai_result` writes and the UAI 2014 solutions ship).

    Parameters
    ----------
    path : str or path-like
        The file.

    Returns
    -------
    list of ndarray
        One probability vector per variable, in order.

    Raises
    ------
    FileFormatError
        Naming file and line: no ``MAR`` header, a malformed number, a
        missing or extra token.

    Examples
    --------
    >>> import os, tempfile, fgkin
    >>> path = os.path.join(tempfile.mkdtemp(), "pair.MAR")
    >>> _ = open(path, "w").write("MAR\\n2 2 0.5 0.5 2 0.55 0.45\\n")
    >>> [m.tolist() for m in fgkin.read_uai_marginals(path)]
    [[0.5, 0.5], [0.55, 0.45]]
    """
    path, text = read_text(path)
    tk = _Tokens(path, text, comments=False)
    t, ln = tk._next("the MAR header")
    if t != "MAR":
        raise FileFormatError(path, ln, f"expected 'MAR', got {t[:40]!r}")
    n = tk.int("the number of variables", 0)
    out = []
    for i in range(n):
        k = tk.int(f"the cardinality of variable {i}", 1)
        out.append(np.array([tk.float(f"a probability of variable {i}") for _ in range(k)]))
    tk.done()
    return out
