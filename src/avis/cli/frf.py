"""``avis frf``: the model's frequency response X/V for a drive pattern."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from avis.errors import InputError

NAME = "frf"
HELP = "model frequency response X/V for a drive pattern"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", type=Path, default=None)
    parser.add_argument("--drive", required=True, help='voltage weights, e.g. "A1=1,A2=1,A3=-1,A4=-1"')
    parser.add_argument("--point", required=True, help="M1..M3, acc1..acc8 or an actuator name")
    parser.add_argument("--direction", default=None,
                        help="x, y or z (default: a sensor's own axis)")
    parser.add_argument("--quantity", default="displacement",
                        choices=["displacement", "velocity", "acceleration"])
    parser.add_argument("--f-min", type=float, default=1.0)
    parser.add_argument("--f-max", type=float, default=100.0)
    parser.add_argument("--points", type=int, default=200)
    parser.add_argument("--json", action="store_true")


def parse_drive(text: str) -> dict[str, float]:
    """``"A1=1,A3=-1"`` -> {"A1": 1.0, "A3": -1.0}; a name alone weighs 1."""
    drive: dict[str, float] = {}
    for part in text.split(","):
        name, _, weight = part.partition("=")
        try:
            drive[name.strip()] = float(weight) if weight else 1.0
        except ValueError:
            raise InputError(f"--drive: weight {weight!r} of {name.strip()!r} is not a number") from None
    return drive


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from avis.physics import Response, TableModel, load_table

    model = TableModel(load_table(args.table))
    freqs = np.geomspace(args.f_min, args.f_max, args.points)
    direction = args.direction if args.direction else None
    h = model.frequency_response(freqs, parse_drive(args.drive),
                                 Response(args.point, direction, args.quantity))
    rows = [{"frequency_hz": float(f), "real": float(v.real), "imag": float(v.imag)}
            for f, v in zip(freqs, h)]
    if args.json:
        print(json.dumps(rows))
    else:
        print("frequency_hz,real,imag")
        for r in rows:
            print(f"{r['frequency_hz']:.6g},{r['real']:.9e},{r['imag']:.9e}")
    return 0
