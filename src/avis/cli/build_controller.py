"""``avis build-controller``: a controller FMU from a design, from matrices or from Python."""

from __future__ import annotations

import argparse
from pathlib import Path

from avis.errors import InputError

NAME = "build-controller"
HELP = "build a controller FMU (exit code: 0 on success)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--kind", choices=["passive", "siso", "mimo", "lti"], default=None,
                        help="a design of avis.controllers.design, or lti from --matrices")
    parser.add_argument("--matrices", type=Path, default=None,
                        help="for --kind lti: .npz or MATLAB .mat file with A, B, C, D")
    parser.add_argument("--python", type=Path, default=None, metavar="LAW.py",
                        help="a controller written in Python (one pythonfmu Fmi2Slave class "
                             "with the contract's variables): packaged with pythonfmu")
    parser.add_argument("--table", type=Path, default=None,
                        help="table to design for (default: reference)")
    parser.add_argument("--name", default=None, help="modelName / modelIdentifier of the FMU")
    parser.add_argument("--out", type=Path, default=None,
                        help="FMU to write (default dist/<name>.fmu; FMI 3: dist/<name>_fmi3.fmu)")
    parser.add_argument("--backend", choices=("native", "pythonfmu"), default="native",
                        help="native: generated C, loads in any FMI host (default); "
                             "pythonfmu: FMI 2.0, needs Python in the host")
    parser.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                        help="FMI version of a native FMU (default: %(default)s)")
    parser.add_argument("--no-cross", action="store_true",
                        help="native: build the linux binary only, even with ziglang installed")


def run(args: argparse.Namespace) -> int:
    from avis.build_scripts.native import fmu_platforms
    from avis.controllers.build import build_controller_fmu, build_python_controller_fmu

    if args.python is not None:
        if args.kind or args.matrices:
            raise InputError("--python takes the law from the script; give no --kind or "
                             "--matrices with it")
        path = build_python_controller_fmu(args.python, args.out)
        print(f"wrote {path} (FMI 2.0, pythonfmu; binaries: {', '.join(fmu_platforms(path))})")
        return 0
    if args.kind is None:
        raise InputError("give --kind passive|siso|mimo|lti, or --python LAW.py")
    if args.kind in ("passive", "siso", "mimo"):
        from avis.controllers import design as designs
        from avis.physics import TableModel, load_table

        model = TableModel(load_table(args.table))
        source = getattr(designs, f"{args.kind}_design")(model)
    else:
        if args.matrices is None:
            raise InputError("--kind lti needs --matrices FILE (.npz or .mat with A, B, C, D)")
        source = args.matrices
    path = build_controller_fmu(source, args.out, name=args.name, backend=args.backend,
                                fmi_version=args.fmi_version,
                                cross=False if args.no_cross else None)
    print(f"wrote {path} (FMI {args.fmi_version}.0, {args.backend}; binaries: "
          f"{', '.join(fmu_platforms(path))})")
    return 0
