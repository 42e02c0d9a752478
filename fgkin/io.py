"""Reading and writing the libDAI ``.fg`` and UAI 2014 formats.

Variables read from these files are named by their integer labels as strings
(``"0"``, ``"1"``, ...).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import FileFormatError, ModelError
from .factors import Factor
from .graph import FactorGraph

__all__ = ["read_fg", "write_fg", "read_uai", "read_uai_evidence", "write_uai_result", "read_uai_marginals"]


class _Tokens:
    """Whitespace tokens with their line numbers, comments (``#``) removed."""

    def __init__(self, path, text, comments=True):
        self.path = path
        self.toks = []
        for ln, line in enumerate(text.splitlines(), 1):
            if comments and line.lstrip().startswith("#"):
                continue
            self.toks.extend((t, ln) for t in line.split())
        self.i = 0
        self.last_line = max(1, len(text.splitlines()))

    def _next(self, what):
        if self.i >= len(self.toks):
            raise FileFormatError(self.path, self.last_line, f"file ends early: expected {what}")
        t = self.toks[self.i]
        self.i += 1
        return t

    def int(self, what, lo=None, hi=None):
        t, ln = self._next(what)
        try:
            v = int(t)
        except ValueError:
            raise FileFormatError(self.path, ln, f"expected {what} (an integer), got {t!r}") from None
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            rng = f">= {lo}" if hi is None else f"in {lo}..{hi}"
            raise FileFormatError(self.path, ln, f"{what} must be {rng}, got {v}")
        return v

    def float(self, what):
        t, ln = self._next(what)
        try:
            v = float(t)
        except ValueError:
            raise FileFormatError(self.path, ln, f"expected {what} (a number), got {t!r}") from None
        if not np.isfinite(v) or v < 0:
            raise FileFormatError(self.path, ln, f"{what} must be finite and non-negative, got {t}")
        return v

    @property
    def line(self):
        return self.toks[self.i][1] if self.i < len(self.toks) else self.last_line

    def done(self):
        if self.i < len(self.toks):
            t, ln = self.toks[self.i]
            raise FileFormatError(self.path, ln, f"unexpected extra content {t!r}")


def _read_text(path):
    path = Path(path)
    try:
        return path, path.read_text()
    except OSError as exc:
        raise FileFormatError(path, None, f"cannot read: {exc.strerror}") from None


def read_fg(path) -> FactorGraph:
    """Read a libDAI factor-graph file.

    Tables are stored with the first listed variable changing fastest; omitted
    entries are zero. Raises :class:`FileFormatError` naming file and line on
    malformed input, including a variable given two different cardinalities.
    """
    path, text = _read_text(path)
    tk = _Tokens(path, text)
    nf = tk.int("the number of factors", 0)
    g = FactorGraph()
    cards = {}
    for fi in range(nf):
        ln = tk.line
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
        size = int(np.prod(dims))
        nnz = tk.int(f"the number of entries of factor {fi}", 0, size)
        flat = np.zeros(size)
        for _ in range(nnz):
            ln = tk.line
            k = tk.int(f"an entry index of factor {fi}", 0, size - 1)
            flat[k] = tk.float(f"an entry value of factor {fi}")
        table = flat.reshape(dims, order="F")
        for lab, d in zip(labels, dims):
            if str(lab) not in g.variables:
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


def write_fg(graph: FactorGraph, path, *, name_map: bool = False) -> dict | None:
    """Write a graph in libDAI ``.fg`` format (all entries, 17 significant digits).

    Parameters
    ----------
    graph : FactorGraph
    path : str or path-like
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
            if not n.isdigit():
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
    import os
    import tempfile

    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:   # atomic: a temporary file in the same folder, renamed into place
        with os.fdopen(fd, "w") as fh:
            fh.write("\n".join(lines))
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return labels if name_map else None


def read_uai(path) -> FactorGraph:
    """Read a UAI 2014 model file (``MARKOV`` or ``BAYES``).

    Tables are in C order (last scope variable fastest). Raises
    :class:`FileFormatError` naming file and line on malformed input.
    """
    path, text = _read_text(path)
    tk = _Tokens(path, text, comments=False)
    t, ln = tk._next("the network type")
    if t.upper() not in ("MARKOV", "BAYES"):
        raise FileFormatError(path, ln, f"first token must be MARKOV or BAYES, got {t!r}")
    nv = tk.int("the number of variables", 0)
    cards = [tk.int(f"the cardinality of variable {i}", 1) for i in range(nv)]
    nf = tk.int("the number of functions", 0)
    scopes = []
    for fi in range(nf):
        ln = tk.line
        k = tk.int(f"the arity of function {fi}", 1)
        sc = [tk.int(f"a variable index in the scope of function {fi}", 0, nv - 1) for _ in range(k)]
        if len(set(sc)) != k:
            raise FileFormatError(path, ln, f"function {fi} lists a variable twice: {sc}")
        scopes.append(sc)
    g = FactorGraph()
    for i, c in enumerate(cards):
        g.add_variable(str(i), c)
    for fi, sc in enumerate(scopes):
        ln = tk.line
        size = int(np.prod([cards[v] for v in sc]))
        n = tk.int(f"the number of entries of function {fi}", 0)
        if n != size:
            raise FileFormatError(path, ln, f"function {fi} has {n} entries but its scope "
                                            f"{sc} has {size} configurations")
        vals = np.array([tk.float(f"entry of function {fi}") for _ in range(n)])
        g.add_factor(Factor([str(v) for v in sc], vals.reshape([cards[v] for v in sc]), name=f"f{fi}"))
    tk.done()
    return g


def read_uai_evidence(path, graph: FactorGraph | None = None) -> dict:
    """Read a UAI evidence file into ``{variable name: state}``.

    Accepts the single-sample form (``n v1 s1 v2 s2 ...``) and the older
    multi-sample form with a leading sample count of 1. States are checked
    against ``graph`` when given.
    """
    path, text = _read_text(path)
    tk = _Tokens(path, text, comments=False)
    toks = [t for t, _ in tk.toks]
    if not toks:
        return {}
    n = tk.int("the number of observed variables", 0)
    if len(toks) == 2 * n + 2 and n == 1:  # multi-sample form with one sample
        n = tk.int("the number of observed variables", 0)
    ev = {}
    for _ in range(n):
        ln = tk.line
        v = tk.int("an observed variable index", 0)
        s = tk.int(f"the observed state of variable {v}", 0)
        if graph is not None:
            name = str(v)
            if name not in graph.variables:
                raise FileFormatError(path, ln, f"variable {v} is not in the model")
            k = graph.variables[name].cardinality
            if s >= k:
                raise FileFormatError(path, ln, f"variable {v} has {k} states, observed state {s}")
        ev[str(v)] = s
    tk.done()
    return ev


def write_uai_result(path_or_file, task: str, result, graph: FactorGraph) -> str:
    """Write (and return) a result in the UAI output format: ``MAR``, ``PR``
    (log10 Z) or ``MAP``, variables in graph order."""
    task = task.upper()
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
        raise ValueError(f"task must be MAR, PR or MAP, got {task!r}")
    if path_or_file is not None:
        if hasattr(path_or_file, "write"):
            path_or_file.write(body)
        else:
            Path(path_or_file).write_text(body)
    return body


def read_uai_marginals(path) -> list:
    """Read a UAI ``MAR`` result file (as :func:`write_uai_result` writes and the
    UAI 2014 solutions ship): one probability vector per variable, in order."""
    path, text = _read_text(path)
    tk = _Tokens(path, text, comments=False)
    t, ln = tk._next("the MAR header")
    if t != "MAR":
        raise FileFormatError(path, ln, f"expected 'MAR', got {t!r}")
    n = tk.int("the number of variables", 0)
    out = []
    for i in range(n):
        k = tk.int(f"the cardinality of variable {i}", 1)
        out.append(np.array([tk.float(f"a probability of variable {i}") for _ in range(k)]))
    tk.done()
    return out
