"""``avis compare``: a campaign against a model, where it fails, HTML report."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "compare"
HELP = "compare a campaign with a model: where does it fail?"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("campaign", type=Path, help="campaign folder or campaign.toml")
    parser.add_argument("--table", type=Path, default=None,
                        help="table description of the model (default: the campaign's table)")
    parser.add_argument("--band", type=float, nargs=2, metavar=("F_LO", "F_HI"), default=None)
    parser.add_argument("--out", type=Path, default=Path("out/compare"),
                        help="folder for figures and report")
    parser.add_argument("--json", action="store_true")


def run(args: argparse.Namespace) -> int:
    from avis.diagnosis.compare_report import run_compare

    return run_compare(args.campaign, args.table, args.out, args.json,
                       tuple(args.band) if args.band else None)
