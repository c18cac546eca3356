"""``avis build-controller``: a controller FMU from a design, from matrices or from Python,
after checking its loop with the table model."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from avis.errors import InputError

from .build import add_backend_arguments, cross

NAME = "build-controller"
HELP = ("build a controller FMU after checking its loop with the table model "
        "(exit code: 0 built, 1 unstable loop refused, 2 bad input)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--kind", choices=["passive", "siso", "mimo", "lti"], default=None,
                        help="a design of avis.controllers.design, or lti from --matrices")
    parser.add_argument("--matrices", type=Path, default=None,
                        help="for --kind lti: .npz or MATLAB .mat file with A, B, C, D")
    parser.add_argument("--python", type=Path, default=None, metavar="LAW.py",
                        help="a controller written in Python (one pythonfmu Fmi2Slave class "
                             "with the contract's variables): packaged with pythonfmu")
    parser.add_argument("--table", type=Path, default=None,
                        help="table to design for and check the loop with, its [[effect]] "
                             "entries included (default: reference)")
    parser.add_argument("--name", default=None, help="modelName / modelIdentifier of the FMU")
    parser.add_argument("--out", type=Path, default=None,
                        help="FMU to write (default dist/<name>.fmu; FMI 3: dist/<name>_fmi3.fmu)")
    add_backend_arguments(parser)
    parser.add_argument("--step", type=float, default=1e-3,
                        help="communication step of the sampled loop check, s (default: %(default)s)")
    parser.add_argument("--algorithm", choices=["jacobi", "gauss-seidel"], default="jacobi",
                        help="master algorithm of the sampled loop check (default: %(default)s)")
    parser.add_argument("--force", action="store_true",
                        help="build even if the loop is unstable (a warning instead of exit 1)")


def run(args: argparse.Namespace) -> int:
    from avis.build_scripts.native import fmu_platforms
    from avis.controllers.build import build_controller_fmu, build_python_controller_fmu
    from avis.controllers.design import loop_check
    from avis.physics import TableModel, load_table

    if args.python is not None:
        if args.kind or args.matrices:
            raise InputError("--python takes the law from the script; give no --kind or "
                             "--matrices with it")
        path = build_python_controller_fmu(args.python, args.out)
        print(f"wrote {path} (FMI 2.0, pythonfmu; binaries: {', '.join(fmu_platforms(path))})")
        return 0
    if args.kind is None:
        raise InputError("give --kind passive|siso|mimo|lti, or --python LAW.py")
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
    path = build_controller_fmu(source, args.out, name=args.name, backend=args.backend,
                                fmi_version=args.fmi_version,
                                cross=cross(args))
    print(f"wrote {path} (FMI {args.fmi_version}.0, {args.backend}; binaries: "
          f"{', '.join(fmu_platforms(path))})")
    return 0
