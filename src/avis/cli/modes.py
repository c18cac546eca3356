"""``avis modes``: the rigid-body modes of a table."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "modes"
HELP = "rigid-body modes of a table"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", type=Path, default=None,
                        help="table description (TOML); default: the reference table")
    parser.add_argument("--json", action="store_true", help="machine-readable output")


def run(args: argparse.Namespace) -> int:
    from avis.physics import TableModel, load_table

    modes = TableModel(load_table(args.table)).modes()
    rows = [{"mode": i + 1, "undamped_hz": float(modes.undamped_hz[i]),
             "damped_hz": float(modes.damped_hz[i]), "damping_ratio": float(modes.damping_ratios[i]),
             "shape": [float(v) for v in modes.shapes[:, i]]} for i in range(len(modes.undamped_hz))]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print("mode  undamped (Hz)  damped (Hz)  damping ratio  shape [x y z phi_x phi_y phi_z] "
          "(mass-normalised)")
    for r in rows:
        shape = " ".join(f"{v:+.3f}" for v in r["shape"])
        print(f"{r['mode']:>4}  {r['undamped_hz']:>13.3f}  {r['damped_hz']:>11.3f}  "
              f"{r['damping_ratio']:>13.4f}  [{shape}]")
    return 0
