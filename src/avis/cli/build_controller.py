"""``avis build-controller``: a controller FMU from a design or from matrices."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from avis.errors import InputError

NAME = "build-controller"
HELP = ("build a controller FMU after checking its loop with the table model "
        "(exit code: 0 built, 1 unstable loop refused, 2 bad input)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--kind", choices=["passive", "siso", "mimo", "lti"], required=True,
                        help="a design of avis.controllers.design, or lti from --matrices")
    parser.add_argument("--matrices", type=Path, default=None,
                        help="for --kind lti: .npz or MATLAB .mat file with A, B, C, D")
    parser.add_argument("--table", type=Path, default=None,
                        help="table to design for and check the loop with, its [[effect]] "
                             "entries included (default: reference)")
    parser.add_argument("--name", default=None, help="modelName / modelIdentifier of the FMU")
    parser.add_argument("--out", type=Path, default=None,
                        help="FMU to write (default dist/<name>.fmu)")
    parser.add_argument("--step", type=float, default=1e-3,
                        help="communication step of the sampled loop check, s (default: %(default)s)")
    parser.add_argument("--algorithm", choices=["jacobi", "gauss-seidel"], default="jacobi",
                        help="master algorithm of the sampled loop check (default: %(default)s)")
    parser.add_argument("--force", action="store_true",
                        help="build even if the loop is unstable (a warning instead of exit 1)")


def run(args: argparse.Namespace) -> int:
    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import loop_check
    from avis.physics import TableModel, load_table

    if args.kind != "lti" and args.matrices is not None:
        raise InputError(f"--matrices {args.matrices} is only read with --kind lti; --kind "
                         f"{args.kind} builds its own design (drop --matrices or use --kind lti)")
    model = TableModel(load_table(args.table))
    if args.kind in ("passive", "siso", "mimo"):
        from avis.controllers import design as designs

        source = getattr(designs, f"{args.kind}_design")(model)
    else:
        if args.matrices is None:
            raise InputError("--kind lti needs --matrices FILE (.npz or .mat with A, B, C, D)")
        source = args.matrices
    report = loop_check(model, source, args.step, args.algorithm)
    print(report)
    if not report.stable:
        if not args.force:
            print(f"avis build-controller: refused: {report.verdict()} (--force builds it anyway)",
                  file=sys.stderr)
            return 1
        print(f"avis build-controller: warning: {report.verdict()}; building it because of "
              "--force", file=sys.stderr)
    path = build_controller_fmu(source, args.out, name=args.name)
    print(f"wrote {path}")
    return 0
