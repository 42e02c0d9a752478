"""Reading and writing Bayesian networks in BIF, the format of the bnlearn BN repository.

The blocks understood::

    network NAME { property ...; }
    variable NAME { type discrete [ K ] { s1, s2, ..., sK }; property ...; }
    probability ( CHILD ) { table p1, ..., pK; }
    probability ( CHILD | P1, ..., Pn ) {
      (s_P1, ..., s_Pn) p1, ..., pK;       one line per parent configuration
      default p1, ..., pK;                 optional: configurations not listed
      table p...;                          alternative: all columns at once
    }

State labels are kept (any characters but ``, ; ( ) { } |`` and line breaks,
e.g. ``<5``, ``Asy/Patch``, ``12+``). In ``table`` form the child varies
slowest: ``K_child`` rows of ``prod K_parents`` values, the last parent fastest
(pgmpy's reading). ``//`` and ``/* */`` comments are skipped. A ``.gz`` file is
read and written compressed. CPD columns are checked and normalised as
:class:`~fgkin.BayesianNetwork` describes (sum 1 within 1e-6, then divided by
their sum).
"""

from __future__ import annotations

import gzip
import io
import re
from pathlib import Path

import numpy as np

from ._typing import PathLike
from .bayesnet import CPD_TOL, BayesianNetwork
from .errors import FileFormatError, ModelError
from .io import write_bytes_atomic
from .variables import Variable

__all__ = ["read_bif", "write_bif"]

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?\Z", re.ASCII)
_NUMBERS = re.compile(r"(?:[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?: |\Z))*", re.ASCII)
_BRACE = re.compile(r"[{}]")
_BAD_LABEL = re.compile(r"[,;(){}|\n\r]")
_COMMENT = re.compile(r"/\*.*?\*/|(?:(?<=\s)|^)//[^\n]*", re.DOTALL | re.MULTILINE)


def _read_text(path):
    raw = Path(path).read_bytes()
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as exc:
            raise FileFormatError(path, None, f"corrupt gzip data ({exc})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise FileFormatError(path, line, f"byte 0x{raw[exc.start]:02x} is not UTF-8") from None


def _blank_comments(text):
    if "//" not in text and "/*" not in text:
        return text
    # keep offsets (and so line numbers): replace each comment by spaces, newlines kept
    return _COMMENT.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), text)


class _Parser:
    def __init__(self, path, text):
        self.path, self.text = path, _blank_comments(text)

    def line(self, pos):
        return self.text.count("\n", 0, pos) + 1

    def fail(self, pos, problem):
        raise FileFormatError(self.path, self.line(pos), problem)

    def block(self, pos):
        """Offsets (start, end) of the body of the brace block opening at or after pos."""
        open_ = self.text.find("{", pos)
        if open_ < 0:
            self.fail(pos, "expected '{'")
        depth = 0
        for m in _BRACE.finditer(self.text, open_):
            depth += 1 if m.group(0) == "{" else -1
            if depth == 0:
                return open_ + 1, m.start()
        self.fail(open_, "this '{' is never closed")

    def numbers(self, s, pos, what):
        toks = s.replace(",", " ").split()
        if not _NUMBERS.fullmatch(" ".join(toks)):
            bad = next(t for t in toks if not _NUMBER.match(t))
            self.fail(pos, f"{what}: {bad!r} is not a number")
        return np.array(toks, dtype=np.float64)


_TOP = re.compile(r"\b(network|variable|probability)\b")
_TYPE = re.compile(r"type\s+discrete\s*\[\s*([^\]]*?)\s*\]\s*\{([^}]*)\}\s*;")
_HEAD = re.compile(r"\(\s*([^|)]*?)\s*(?:\|\s*([^)]*?)\s*)?\)\s*$", re.DOTALL)


def read_bif(path: PathLike, tol: float = CPD_TOL) -> BayesianNetwork:
    """Read a BIF file (optionally gzip-compressed) into a :class:`~fgkin.BayesianNetwork`.

    Parameters
    ----------
    path : str or Path
    tol : float
        Largest accepted deviation of a CPD column's sum from 1 (columns are then normalised).

    Returns
    -------
    BayesianNetwork
        Variables in the file's order, with their state labels; one CPD each,
        in the file's order of probability blocks. ``.name`` holds the network's name.

    Raises
    ------
    FileFormatError
        Naming the file and line: syntax errors, unknown variables or states,
        wrong numbers of values, CPD columns not summing to 1, missing CPDs.

    Examples
    --------
    >>> import os, tempfile, fgkin
    >>> path = os.path.join(tempfile.mkdtemp(), "rain.bif")
    >>> text = '''network rain { }
    ... variable rain { type discrete [ 2 ] { no, yes }; }
    ... variable wet { type discrete [ 2 ] { dry, wet }; }
    ... probability ( rain ) { table 0.8, 0.2; }
    ... probability ( wet | rain ) { (no) 0.9, 0.1; (yes) 0.2, 0.8; }
    ... '''
    >>> _ = open(path, "w").write(text)
    >>> bn = fgkin.read_bif(path)
    >>> bn.name, list(bn.variables), bn.variables["wet"].labels
    ('rain', ['rain', 'wet'], ['dry', 'wet'])
    >>> bn.cpd("wet").values.tolist()           # axes (wet, rain): columns sum to 1
    [[0.9, 0.2], [0.1, 0.8]]
    """
    p = _Parser(path, _read_text(path))
    text = p.text
    variables, probs, name = {}, [], None
    pos = 0
    while True:
        m = _TOP.search(text, pos)
        if m is None:
            rest = text[pos:].strip()
            if rest:
                p.fail(pos + len(text[pos:]) - len(text[pos:].lstrip()), f"unexpected text {rest[:30]!r}")
            break
        gap = text[pos:m.start()].strip()
        if gap:
            p.fail(pos + text[pos:].find(gap[0]), f"unexpected text {gap[:30]!r}")
        lo, hi = p.block(m.end())
        head = text[m.end():lo - 1].strip()
        body = text[lo:hi]
        kind = m.group(1)
        if kind == "network":
            name = head or None
        elif kind == "variable":
            if not head or _BAD_LABEL.search(head) or " " in head:
                p.fail(m.start(), f"bad variable name {head!r}")
            if head in variables:
                p.fail(m.start(), f"variable {head!r} declared twice")
            t = _TYPE.search(body)
            if t is None:
                p.fail(lo, f"variable {head!r}: expected 'type discrete [ K ] {{ s1, ..., sK }};'")
            if not re.fullmatch(r"\d+", t.group(1), re.ASCII):
                p.fail(lo + t.start(), f"variable {head!r}: {t.group(1)!r} is not a number of states")
            k = int(t.group(1))
            labels = [s.strip() for s in t.group(2).split(",")]
            if k < 1 or len(labels) != k or any(not s for s in labels):
                p.fail(lo + t.start(), f"variable {head!r}: declares {k} states but lists {len(labels)}: "
                       f"{t.group(2).strip()[:60]!r}")
            if len(set(labels)) != k:
                p.fail(lo + t.start(), f"variable {head!r}: repeated state label")
            variables[head] = (labels, m.start())
        else:
            hm = _HEAD.match(head)
            if hm is None or not hm.group(1):
                p.fail(m.start(), f"expected 'probability ( child | parents )', got {head[:60]!r}")
            child = hm.group(1)
            parents = [s.strip() for s in hm.group(2).split(",")] if hm.group(2) else []
            probs.append((child, parents, lo, body, m.start()))
        pos = hi + 1
    bn = BayesianNetwork(tol=tol)
    bn.name = name
    for v, (labels, at) in variables.items():
        try:
            bn.add_variable(Variable(v, len(labels), labels))
        except ModelError as exc:
            p.fail(at, str(exc))
    seen = set()
    for child, parents, lo, body, at in probs:
        for v in [child] + parents:
            if v not in variables:
                p.fail(at, f"probability block refers to undeclared variable {v!r}")
        if child in seen:
            p.fail(at, f"second probability block for {child!r}")
        seen.add(child)
        table = _cpd_values(p, child, parents, variables, lo, body)
        try:
            bn.add_cpd(child, parents, table)
        except ModelError as exc:
            p.fail(at, str(exc))
    missing = [v for v in variables if v not in seen]
    if missing:
        p.fail(variables[missing[0]][1], f"no probability block for {missing[:5]}")
    return bn


def _cpd_values(p, child, parents, variables, lo, body):
    states = {v: {s: i for i, s in enumerate(variables[v][0])} for v in [child] + parents}
    kc = len(variables[child][0])
    pk = [len(variables[q][0]) for q in parents]
    n_conf = int(np.prod(pk, dtype=np.int64))
    cols = np.full((kc, n_conf), np.nan)
    default = None
    # statements end with ';'
    start = 0
    for stmt in body.split(";"):
        at = lo + start
        start += len(stmt) + 1
        s = stmt.strip()
        if not s:
            continue
        at += stmt.find(s[0])
        if s.startswith("property"):
            continue
        if s.startswith("table") and (len(s) == 5 or s[5].isspace()):
            vals = p.numbers(s[5:], at, f"CPD of {child!r}")
            if len(vals) != kc * n_conf:
                p.fail(at, f"CPD of {child!r}: table has {len(vals)} values, expected {kc * n_conf}")
            cols[:] = np.array(vals).reshape(kc, n_conf)
            continue
        if s.startswith("default") and (len(s) == 7 or s[7].isspace()):
            vals = p.numbers(s[7:], at, f"CPD of {child!r}")
            if len(vals) != kc:
                p.fail(at, f"CPD of {child!r}: default has {len(vals)} values, expected {kc}")
            default = vals
            continue
        if not s.startswith("("):
            p.fail(at, f"CPD of {child!r}: expected '(parent states) values', 'table' or 'default', "
                   f"got {s[:40]!r}")
        close = s.find(")")
        if close < 0:
            p.fail(at, f"CPD of {child!r}: missing ')'")
        labels = [x.strip() for x in s[1:close].split(",")]
        if len(labels) != len(parents):
            p.fail(at, f"CPD of {child!r}: {len(labels)} parent states for {len(parents)} parents")
        conf = []
        for q, lab in zip(parents, labels):
            if lab not in states[q]:
                p.fail(at, f"CPD of {child!r}: {lab!r} is not a state of {q!r}")
            conf.append(states[q][lab])
        vals = p.numbers(s[close + 1:], at, f"CPD of {child!r}")
        if len(vals) != kc:
            p.fail(at, f"CPD of {child!r}: {len(vals)} values for {kc} states")
        j = int(np.ravel_multi_index(conf, pk)) if pk else 0
        if not np.isnan(cols[0, j]):
            p.fail(at, f"CPD of {child!r}: parent configuration {tuple(labels)} given twice")
        cols[:, j] = vals
    unset = np.isnan(cols[0])
    if unset.any():
        if default is None:
            j = int(np.flatnonzero(unset)[0])
            conf = np.unravel_index(j, pk) if pk else ()
            names = tuple(variables[q][0][c] for q, c in zip(parents, conf))
            p.fail(lo, f"CPD of {child!r}: no values for parent configuration {names} "
                   f"({int(unset.sum())} of {n_conf} missing)")
        cols[:, unset] = np.array(default)[:, None]
    return cols.reshape([kc] + pk)


def _format(x):
    return repr(float(x))


def write_bif(bn: BayesianNetwork, path: PathLike, name: str | None = None) -> None:
    """Write a Bayesian network as BIF (gzip-compressed if ``path`` ends in ``.gz``), atomically.

    Parameters
    ----------
    bn : BayesianNetwork
        A complete network (every variable has a CPD). Values are written
        with 17 significant digits (``repr``), so reading the file back
        gives every table exactly. Variables without labels get ``s0, s1,
        ...``.
    path : str or Path
        The file; written atomically.
    name : str, optional
        Network name (default ``bn.name`` or ``unknown``).

    Raises
    ------
    ModelError
        If ``bn`` is not a complete :class:`~fgkin.BayesianNetwork`, or a name
        or label cannot be written in BIF (it contains ``, ; ( ) { } |``, a line
        break, or leading or trailing spaces; variable names also no spaces).
    FileFormatError
        The file cannot be written (an existing file is left as it was).

    Examples
    --------
    >>> import os, tempfile, fgkin
    >>> bn = fgkin.BayesianNetwork()
    >>> _ = bn.add_variable("rain", 2, ["no", "yes"]), bn.add_variable("wet", 2, ["dry", "wet"])
    >>> _ = bn.add_cpd("rain", [], [0.8, 0.2])
    >>> _ = bn.add_cpd("wet", ["rain"], [[0.9, 0.2], [0.1, 0.8]])
    >>> path = os.path.join(tempfile.mkdtemp(), "rain.bif")
    >>> fgkin.write_bif(bn, path, name="rain")
    >>> print(open(path).read().split("probability")[2].strip())
    ( wet | rain ) {
      (no) 0.9, 0.1;
      (yes) 0.2, 0.8;
    }
    >>> fgkin.read_bif(path).cpd("wet").values.tolist() == bn.cpd("wet").values.tolist()
    True
    """
    if not isinstance(bn, BayesianNetwork):
        raise ModelError(f"write_bif needs a BayesianNetwork, got {type(bn).__name__}")
    bn.check()
    out = io.StringIO()
    out.write(f"network {name or getattr(bn, 'name', None) or 'unknown'} {{\n}}\n")
    for v in bn.variables.values():
        if _BAD_LABEL.search(v.name) or v.name != v.name.strip() or " " in v.name:
            raise ModelError(f"variable name {v.name!r} cannot be written in BIF")
        labels = v.labels or [f"s{i}" for i in range(v.cardinality)]
        for s in labels:
            if not s or _BAD_LABEL.search(s) or s != s.strip():
                raise ModelError(f"variable {v.name!r}: state label {s!r} cannot be written in BIF")
        out.write(f"variable {v.name} {{\n  type discrete [ {v.cardinality} ] {{ {', '.join(labels)} }};\n}}\n")
    for v in bn.variables.values():
        f = bn.cpd(v.name)
        parents = f.variables[1:]
        if not parents:
            out.write(f"probability ( {v.name} ) {{\n  table {', '.join(map(_format, f.values))};\n}}\n")
            continue
        out.write(f"probability ( {v.name} | {', '.join(parents)} ) {{\n")
        plabels = [bn.variables[q].labels or [f"s{i}" for i in range(bn.variables[q].cardinality)] for q in parents]
        cols = f.values.reshape(f.values.shape[0], -1)
        for j in range(cols.shape[1]):
            conf = np.unravel_index(j, f.values.shape[1:])
            out.write(f"  ({', '.join(plabels[k][c] for k, c in enumerate(conf))}) "
                      f"{', '.join(map(_format, cols[:, j]))};\n")
        out.write("}\n")
    data = out.getvalue().encode("utf-8")
    path = Path(path)
    if path.suffix == ".gz":
        data = gzip.compress(data, mtime=0)
    write_bytes_atomic(path, data)
