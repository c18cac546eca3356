"""``avis table``: the reference table description, to start a table of your own."""

from __future__ import annotations

import argparse
from pathlib import Path

from avis.errors import InputError
from avis.physics.files import atomic_write_text

NAME = "table"
HELP = "print the reference table description, or --write it to a file to edit"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--write", type=Path, default=None, metavar="FILE",
                        help="write the reference table (avis-table/1 TOML, with its comments) "
                             "to FILE")
    parser.add_argument("--force", action="store_true", help="overwrite FILE if it exists")


def run(args: argparse.Namespace) -> int:
    from importlib import resources

    text = resources.files("avis.physics").joinpath("data", "reference_table.toml").read_text(
        encoding="utf-8")
    if args.write is None:
        print(text, end="")
        return 0
    if args.write.exists() and not args.force:
        raise InputError(f"{args.write} exists; pass --force to overwrite it")
    args.write.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.write, text)
    print(f"wrote {args.write}: edit it (docs/table-format.md), then check it with "
          f"avis modes --table {args.write} and build it with avis build --table {args.write}")
    return 0
