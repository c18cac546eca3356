"""``avis main``: the quick start's main job (see :mod:`avis.main_job`)."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "main"
HELP = "the main job: build, co-simulate, write plots and results to out/"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="out", help="output folder")
    parser.add_argument("--quick", action="store_true", help="shorter runs (for smoke checks)")


def run(args: argparse.Namespace) -> int:
    from avis.main_job import run_main_job

    return run_main_job(Path(args.out), quick=args.quick)
