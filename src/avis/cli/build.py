"""``avis build``: the plant FMU from a table description."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "build"
HELP = "build the plant FMU from a table description"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", type=Path, default=None,
                        help="table description (TOML); default: the reference table")
    parser.add_argument("--out", type=Path, default=None,
                        help="FMU to write (default: dist/IsolationTable.fmu; with "
                             "--fmi-version 3 dist/IsolationTable_fmi3.fmu)")
    add_backend_arguments(parser)


def add_backend_arguments(parser: argparse.ArgumentParser) -> None:
    """--backend, --fmi-version and --no-cross: how an FMU is built (also for
    ``avis build-controller``); :func:`cross` reads the last."""
    parser.add_argument("--backend", choices=("native", "pythonfmu"), default="native",
                        help="native: generated C, loads in any FMI host (default); "
                             "pythonfmu: a Python slave, FMI 2.0 only, needs Python in the host")
    parser.add_argument("--fmi-version", type=int, choices=(2, 3), default=2,
                        help="FMI version of a native FMU (default: %(default)s)")
    parser.add_argument("--no-cross", action="store_true",
                        help="native: build the linux binary only, even with ziglang installed")


def cross(args: argparse.Namespace) -> bool | None:
    """The ``cross`` argument of the FMU builders: False with --no-cross, else None (cross
    compile when ziglang is installed)."""
    return False if args.no_cross else None


def run(args: argparse.Namespace) -> int:
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.build_scripts.model_description import read_model_description_xml
    from avis.build_scripts.native import fmu_platforms

    path = build_plant_fmu(args.table, args.out, backend=args.backend,
                           fmi_version=args.fmi_version, cross=cross(args))
    root = read_model_description_xml(path)
    structural = [v.get("name") for v in root.iter()
                  if v.get("causality") == "calculatedParameter"]
    print(f"wrote {path} (FMI {root.get('fmiVersion')}, {args.backend}; binaries: "
          f"{', '.join(fmu_platforms(path))})")
    if structural:
        print(f"structural parameters (fixed at build time): {', '.join(structural)}")
    return 0
