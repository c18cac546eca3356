"""``avis export RUN --csv|--mat``: a run's signals for other tools."""

from __future__ import annotations

import argparse
from pathlib import Path

from avis.errors import InputError

NAME = "export"
HELP = "export the signals of a run as CSV (time column first) or a MATLAB .mat file"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, metavar="RUN", help="result .npz or a cosim folder")
    kind = parser.add_mutually_exclusive_group(required=True)
    kind.add_argument("--csv", action="store_true",
                      help="CSV: header time,<names>, 17 significant digits")
    kind.add_argument("--mat", action="store_true",
                      help="MATLAB .mat: time, one column per signal (dots become _), names, "
                           "units, metadata")
    parser.add_argument("--signals", default=None, help="comma-separated signal names (default all)")
    parser.add_argument("--out", type=Path, default=None,
                        help="file to write (default: beside RUN, result.csv / result.mat)")


def run(args: argparse.Namespace) -> int:
    from avis.harness.results import load_run

    result = load_run(args.run)
    if args.signals is not None:
        try:
            result = result.select([n.strip() for n in args.signals.split(",") if n.strip()])
        except KeyError as exc:
            raise InputError(f"{args.run}: {exc.args[0]}") from None
    suffix = ".csv" if args.csv else ".mat"
    base = args.run / "result" if args.run.is_dir() else args.run.with_suffix("")
    out = args.out or base.with_suffix(suffix)
    if out.suffix.lower() != suffix:
        raise InputError(f"--out {out}: the file must end in {suffix}")
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.csv:
        result.to_csv(out)
    else:
        result.to_mat(out)
    print(f"wrote {out} ({len(result.names)} signals, {len(result)} points)")
    return 0
