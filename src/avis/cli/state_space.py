"""``avis state-space``: the plant's state space as .npz or .mat, for controller design."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "state-space"
HELP = ("write the plant's state space (A, B, C, D with signal names) as .npz or .mat for "
        "controller design (python-control, MATLAB)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", type=Path, default=None,
                        help="table description, its [[effect]] entries included (default: "
                             "reference; e.g. the identified_table.toml of avis identify)")
    parser.add_argument("--outputs", default=None,
                        help="comma-separated plant FMU outputs (default: every output, "
                             "docs/interfaces.md)")
    parser.add_argument("--friction", choices=["refuse", "linearise"], default="refuse",
                        help="a friction effect: refuse (default) or linearise (stuck contacts)")
    parser.add_argument("--delay-order", type=int, default=6,
                        help="Pade order for a time_delay effect (default 6)")
    parser.add_argument("--out", type=Path, required=True, help="plant.npz or plant.mat")


def run(args: argparse.Namespace) -> int:
    from avis.controllers.systems import save_plant_state_space
    from avis.physics import TableModel, load_table

    outputs = None if args.outputs is None else [o.strip() for o in args.outputs.split(",")
                                                 if o.strip()]
    model = TableModel(load_table(args.table))
    path = save_plant_state_space(model, args.out, outputs, friction=args.friction,
                                  delay_order=args.delay_order)
    system = model.state_space(outputs, friction=args.friction, delay_order=args.delay_order)
    print(f"wrote {path}: {system.nstates} states, {system.ninputs} inputs "
          f"({', '.join(system.input_labels[:3])} ...), {system.noutputs} outputs; read it with "
          "avis.controllers.systems.load_state_space or MATLAB load")
    return 0
