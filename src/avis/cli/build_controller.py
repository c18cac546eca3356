"""``avis build-controller``: a controller FMU from a design or from matrices."""

from __future__ import annotations

import argparse
from pathlib import Path

from avis.errors import InputError

NAME = "build-controller"
HELP = "build a controller FMU (exit code: 0 on success)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--kind", choices=["passive", "siso", "mimo", "lti"], required=True,
                        help="a design of avis.controllers.design, or lti from --matrices")
    parser.add_argument("--matrices", type=Path, default=None,
                        help="for --kind lti: .npz or MATLAB .mat file with A, B, C, D")
    parser.add_argument("--table", type=Path, default=None,
                        help="table to design for (default: reference)")
    parser.add_argument("--name", default=None, help="modelName / modelIdentifier of the FMU")
    parser.add_argument("--out", type=Path, default=None,
                        help="FMU to write (default dist/<name>.fmu)")


def run(args: argparse.Namespace) -> int:
    from avis.controllers.build import build_controller_fmu

    if args.kind in ("passive", "siso", "mimo"):
        from avis.controllers import design as designs
        from avis.physics import TableModel, load_table

        model = TableModel(load_table(args.table))
        source = getattr(designs, f"{args.kind}_design")(model)
    else:
        if args.matrices is None:
            raise InputError("--kind lti needs --matrices FILE (.npz or .mat with A, B, C, D)")
        source = args.matrices
    path = build_controller_fmu(source, args.out, name=args.name)
    print(f"wrote {path}")
    return 0
