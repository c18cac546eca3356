"""``avis plot RUN``: the recorded signals of a run as a PNG."""

from __future__ import annotations

import argparse
from pathlib import Path

from avis.errors import InputError

NAME = "plot"
HELP = "plot the signals of a run (RUN: a result .npz or an avis cosim --out folder) as PNG"
MAX_PANELS = 16


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run", type=Path, metavar="RUN", help="result .npz or a cosim folder")
    parser.add_argument("--signals", default=None,
                        help="comma-separated signal names (default: every signal, at most "
                             f"{MAX_PANELS})")
    parser.add_argument("--start", type=float, default=None, help="first time shown, s")
    parser.add_argument("--stop", type=float, default=None, help="last time shown, s")
    parser.add_argument("--out", type=Path, default=None,
                        help="PNG to write (default: RUN folder/signals.png, or RUN.png)")


def run(args: argparse.Namespace) -> int:
    from avis.harness.results import load_run
    from avis.plots import signals_figure

    result = load_run(args.run)
    names = result.names if args.signals is None else [
        n.strip() for n in args.signals.split(",") if n.strip()]
    try:
        result = result.select(names)
    except KeyError as exc:
        raise InputError(f"{args.run}: {exc.args[0]}") from None
    if len(names) > MAX_PANELS:
        raise InputError(f"{args.run}: {len(names)} signals; choose at most {MAX_PANELS} with "
                         "--signals")
    if not names:
        raise InputError(f"{args.run}: no signal to plot")
    out = args.out or (args.run / "signals.png" if args.run.is_dir()
                       else args.run.with_suffix(".png"))
    path = signals_figure(result, out, start=args.start, stop=args.stop,
                          title=f"{args.run}: {result.metadata.get('system', 'run')}")
    print(f"wrote {path}")
    return 0
