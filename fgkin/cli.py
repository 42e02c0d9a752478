"""The ``fgkin`` command line: ``fgkin infer`` and ``fgkin learn``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import FgkinError
from .inference import infer
from .io import read_fg, read_uai, read_uai_evidence, write_uai_result

__all__ = ["main"]


def read_model(path):
    """Read a ``.fg`` (libDAI) or ``.uai`` model, chosen by the file's ending."""
    p = Path(path)
    if p.suffix == ".fg":
        return read_fg(p)
    if p.suffix == ".uai":
        return read_uai(p)
    raise FgkinError(f"{path}: unknown model format (expected a .fg or .uai file)")


def _cmd_infer(args):
    graph = read_model(args.model)
    evidence = read_uai_evidence(args.evidence, graph) if args.evidence else None
    task = args.task.upper()
    res = infer(graph, evidence, method=args.method, mode="max" if task == "MAP" else "sum",
                max_iter=args.max_iter, tol=args.tol, damping=args.damping)
    out = write_uai_result(None, task, res, graph)
    if args.output:
        Path(args.output).write_text(out)
    sys.stdout.write(out)
    if args.method == "bp" and not res.converged:
        sys.stderr.write(f"warning: BP did not converge in {res.iterations} iterations\n")
    return 0


def _cmd_learn(args):
    from .em import run_em_files

    run_em_files(args.model, args.data, args.spec, args.output, max_iter=args.max_iter,
                 tol=args.tol, method=args.method, out=sys.stdout)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fgkin", description="Inference and learning on discrete factor graphs.")
    sub = p.add_subparsers(dest="command", required=True)
    q = sub.add_parser("infer", help="marginals (MAR), log10 partition function (PR) or MAP of a model")
    q.add_argument("model", help="a .fg (libDAI) or .uai (UAI 2014) model file")
    q.add_argument("--evidence", help="a UAI evidence file")
    q.add_argument("--task", default="MAR", type=str.upper, choices=["MAR", "PR", "MAP"])
    q.add_argument("--method", default="bp", choices=["bp", "exact"])
    q.add_argument("--output", help="also write the UAI-format result to this file")
    q.add_argument("--max-iter", type=int, default=1000)
    q.add_argument("--tol", type=float, default=1e-9)
    q.add_argument("--damping", type=float, default=0.0)
    q.set_defaults(func=_cmd_infer)
    lr = sub.add_parser("learn", help="EM parameter learning, as libDAI's testem")
    lr.add_argument("model", help="a .fg model")
    lr.add_argument("data", help="a .tab data file")
    lr.add_argument("spec", help="a .em specification")
    lr.add_argument("--output", help="write the learned graph (.fg) here")
    lr.add_argument("--method", default="exact", choices=["bp", "exact"], help="E-step inference")
    lr.add_argument("--max-iter", type=int, default=100)
    lr.add_argument("--tol", type=float, default=1e-9,
                    help="stop when the relative change of the likelihood is below this")
    lr.set_defaults(func=_cmd_learn)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except FgkinError as exc:
        sys.stderr.write(f"fgkin: error: {exc}\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
