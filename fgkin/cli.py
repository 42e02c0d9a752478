"""The ``fgkin`` command line: ``fgkin infer`` and ``fgkin learn``.

Every user error (a bad option value, a malformed or unreadable file, an
output path that cannot be written) prints one line ``fgkin: error: ...`` on
stderr and exits with status 2; results given to ``--output`` are written
atomically, so a failure never leaves a half-written or destroyed file.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

from .errors import FgkinError
from .io import (
    DEFAULT_MAX_CELLS,
    _evidence_samples,
    check_output_path,
    read_fg,
    read_uai,
    write_text_atomic,
    write_uai_result,
)

__all__ = ["main", "build_parser", "read_model"]


def read_model(path, max_cells=DEFAULT_MAX_CELLS):
    """Read a ``.fg`` (libDAI) or ``.uai`` model, chosen by the file's ending.

    Parameters
    ----------
    path : str or path-like
        The model file.
    max_cells : int
        Bound on what the file may declare (:data:`fgkin.io.DEFAULT_MAX_CELLS`).

    Returns
    -------
    FactorGraph
        The model.

    Raises
    ------
    FileFormatError
        Another ending, or a malformed file.
    """
    p = Path(path)
    if p.suffix == ".fg":
        return read_fg(p, max_cells=max_cells)
    if p.suffix == ".uai":
        return read_uai(p, max_cells=max_cells)
    raise FgkinError(f"{path}: unknown model format (expected a .fg or .uai file)")


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line (and exits 2)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _number(kind, lo=None, hi=None, lo_open=False, hi_open=False, what="value"):
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} must be {'an integer' if kind is int else 'a number'}, "
                                             f"got {text!r}") from None
        if isinstance(v, float) and not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{what} must be finite, got {text!r}")
        bad = ((lo is not None and (v <= lo if lo_open else v < lo))
               or (hi is not None and (v >= hi if hi_open else v > hi)))
        if bad:
            left = "(" if lo_open else "["
            right = ")" if hi_open else "]"
            rng = f"in {left}{lo}, {hi}{right}" if hi is not None else f"{'>' if lo_open else '>='} {lo}"
            raise argparse.ArgumentTypeError(f"{what} must be {rng}, got {text}")
        return v
    return parse


def _infer_one(graph, evidence, args, task):
    from .inference import infer

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = infer(graph, evidence or None, method=args.method, mode="max" if task == "MAP" else "sum",
                    max_iter=args.max_iter, tol=args.tol, damping=args.damping, max_cells=args.max_cells)
    for w in caught:
        sys.stderr.write(f"fgkin: warning: {str(w.message).splitlines()[0]}\n")
    return res


def _cmd_infer(args):
    if args.output:
        check_output_path(args.output)
    graph = read_model(args.model, args.max_cells)
    samples = _evidence_samples(args.evidence, graph) if args.evidence else [{}]
    task = args.task.upper()
    bodies = [write_uai_result(None, task, _infer_one(graph, ev, args, task), graph) for ev in samples]
    out = bodies[0] if len(bodies) == 1 else "".join(bodies)
    if args.output:
        write_text_atomic(args.output, out)
    sys.stdout.write(out)
    return 0


def _cmd_learn(args):
    from .em import run_em_files

    if args.output:
        check_output_path(args.output)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run_em_files(args.model, args.data, args.spec, args.output, max_iter=args.max_iter,
                     tol=args.tol, method=args.method, out=sys.stdout, max_cells=args.max_cells)
    for w in caught:
        sys.stderr.write(f"fgkin: warning: {str(w.message).splitlines()[0]}\n")
    return 0


def _method_choices():
    """infer's default method first, then the others (the CLI follows infer's default)."""
    import inspect

    from .inference import infer

    default = inspect.signature(infer).parameters["method"].default
    return default, list(dict.fromkeys([default, "auto", "bp", "exact"])) if default == "auto" else ["bp", "exact"]


def build_parser() -> argparse.ArgumentParser:
    """The ``fgkin`` command line (``infer``, ``learn``, ``--version``).

    Returns
    -------
    argparse.ArgumentParser
        The parser; each sub-command sets ``func``.
    """
    from . import __version__
    from .em import LIBDAI_MAX_ITER, LIBDAI_TOL

    default_method, methods = _method_choices()

    p = _Parser(prog="fgkin", description="Inference and learning on discrete factor graphs.")
    p.add_argument("--version", action="version", version=f"fgkin {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    q = sub.add_parser("infer", help="marginals (MAR), log10 partition function (PR) or MAP of a model")
    q.add_argument("model", help="a .fg (libDAI) or .uai (UAI 2014) model file")
    q.add_argument("--evidence", help="a UAI evidence file (several samples: one result per sample)")
    q.add_argument("--task", default="MAR", type=str.upper, choices=["MAR", "PR", "MAP"])
    q.add_argument("--method", default=default_method, choices=methods,
                   help=f"inference method (default {default_method!r}, as fgkin.infer)")
    q.add_argument("--output", help="also write the UAI-format result to this file (atomically)")
    q.add_argument("--max-iter", type=_number(int, 1, what="--max-iter"), default=1000)
    q.add_argument("--tol", type=_number(float, 0, what="--tol"), default=1e-9)
    q.add_argument("--damping", type=_number(float, 0, 1, hi_open=True, what="--damping"), default=0.0)
    q.add_argument("--max-cells", type=_number(int, 1, what="--max-cells"), default=DEFAULT_MAX_CELLS,
                   help="largest model a file may declare and largest clique exact inference may build, in "
                        f"table cells (default {DEFAULT_MAX_CELLS:,})")
    q.set_defaults(func=_cmd_infer)
    lr = sub.add_parser("learn", help="EM parameter learning, as libDAI's testem")
    lr.add_argument("model", help="a .fg model")
    lr.add_argument("data", help="a .tab data file")
    lr.add_argument("spec", help="a .em specification")
    lr.add_argument("--output", help="write the learned graph (.fg) here (atomically)")
    lr.add_argument("--method", default="exact", choices=["bp", "exact"], help="E-step inference")
    lr.add_argument("--max-iter", type=_number(int, 1, what="--max-iter"), default=LIBDAI_MAX_ITER,
                    help=f"at most this many iterations (libDAI's default, {LIBDAI_MAX_ITER})")
    lr.add_argument("--tol", type=_number(float, 0, what="--tol"), default=LIBDAI_TOL,
                    help="stop when the relative change of the likelihood is at most this, from the third "
                         f"iteration on (libDAI's rule and default, {LIBDAI_TOL})")
    lr.add_argument("--max-cells", type=_number(int, 1, what="--max-cells"), default=DEFAULT_MAX_CELLS,
                    help=f"largest model the .fg file may declare, in table cells (default {DEFAULT_MAX_CELLS:,})")
    lr.set_defaults(func=_cmd_learn)
    return p


def main(argv=None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status: 0, or 2 on a user error (one line on stderr).

    Examples
    --------
    >>> from fgkin.cli import main
    >>> main(["--version"])   # doctest: +ELLIPSIS
    fgkin ...
    0
    """
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    try:
        return args.func(args)
    except FgkinError as exc:
        sys.stderr.write(f"fgkin: error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
