"""``avis build``: the plant FMU from a table description."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "build"
HELP = "build the plant FMU from a table description"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", type=Path, default=None,
                        help="table description (TOML); default: the reference table")
    parser.add_argument("--out", type=Path, default=Path("dist/IsolationTable.fmu"),
                        help="FMU to write (default: %(default)s)")


def run(args: argparse.Namespace) -> int:
    from avis.build_scripts.build_plant import build_plant_fmu

    path = build_plant_fmu(args.table, args.out)
    print(f"wrote {path}")
    return 0
