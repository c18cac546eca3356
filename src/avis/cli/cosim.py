"""``avis cosim``: co-simulate a plant (+ controller) under a floor disturbance."""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

from avis.errors import CosimulationError, InputError

NAME = "cosim"
HELP = ("co-simulate SYSTEM.ssp or --plant P.fmu [--controller C.fmu] under a floor "
        "disturbance; write the run, its metadata and plots, print a summary")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("system", nargs="?", type=Path, default=None, metavar="SYSTEM.ssp",
                        help="an SSP archive (e.g. out/table_siso.ssp written by avis main)")
    parser.add_argument("--plant", type=Path, default=None, help="plant FMU (instead of an SSP)")
    parser.add_argument("--controller", type=Path, default=None,
                        help="controller FMU in the loop with --plant (accelerometers in, "
                             "voltages out; docs/controller-contract.md)")
    parser.add_argument("--floor", default=None,
                        help="VC-A .. VC-E (band levels on the curve), a PSD CSV (frequency_hz "
                             "and one *_psd_* column) or a recorded floor CSV (time and axis "
                             "columns); default: the floor inside SYSTEM.ssp if it has one "
                             "(written with --ssp), else no base motion")
    parser.add_argument("--axes", default="z",
                        help="translations a VC or PSD floor moves, comma-separated (default z)")
    parser.add_argument("--floor-quantity", choices=["displacement", "velocity", "acceleration"],
                        default="acceleration",
                        help="what a recorded floor's columns hold, SI (default acceleration)")
    parser.add_argument("--floor-scale", type=float, default=1.0,
                        help="factor on a recorded floor's columns (9.80665 for g)")
    parser.add_argument("--seed", type=int, default=1, help="seed of a random floor (default 1)")
    parser.add_argument("--stop-time", type=float, default=None,
                        help="run length, s (default: the SSP's, else 20)")
    parser.add_argument("--step", type=float, default=None,
                        help="communication step, s (default: the SSP's, else 0.001)")
    parser.add_argument("--algorithm", choices=["jacobi", "gauss-seidel"], default="jacobi",
                        help="master algorithm (default jacobi)")
    parser.add_argument("--record", default=None,
                        help="comma-separated component.variable names to record (default: "
                             "the controller's outputs, the plant's displacements along the "
                             "moved axes and the base inputs)")
    parser.add_argument("--point", default="M1",
                        help="measurement point of the transmissibility (default M1)")
    parser.add_argument("--segment", type=float, default=4.0,
                        help="H1 segment, s (default 4)")
    parser.add_argument("--settle", type=float, default=2.0,
                        help="start transient left out of the estimates, s (default 2)")
    parser.add_argument("--ssp", type=Path, default=None, metavar="OUT.ssp",
                        help="also write the system run as an SSP archive with the floor "
                             "inside it (a floor-motion source FMU driving the plant's base): "
                             "libcosim and other SSP tools run the disturbed loop from it alone")
    parser.add_argument("--out", type=Path, required=True, help="folder to write")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def run(args: argparse.Namespace) -> int:
    from avis.harness.cosim import CosimOptions, cosimulate, floor, load_system, write_run

    if args.system is not None and args.system.suffix.lower() != ".ssp" and args.plant is None:
        raise InputError(f"{args.system}: SYSTEM must be an .ssp archive (or use --plant)")
    if args.ssp is not None and args.ssp.suffix.lower() != ".ssp":
        raise InputError(f"--ssp {args.ssp}: the SSP archive to write must end in .ssp")
    record = None if args.record is None else tuple(
        n.strip() for n in args.record.split(",") if n.strip())
    options = CosimOptions(stop_time=args.stop_time, step=args.step, algorithm=args.algorithm,
                           record=record, point=args.point, settle_s=args.settle,
                           segment_s=args.segment)
    workdir = tempfile.mkdtemp(prefix="avis_cosim_") if args.system is not None else None
    try:
        system, experiment = load_system(args.system, plant=args.plant,
                                         controller=args.controller, workdir=workdir)
        motion = None
        if args.floor is not None:
            start = getattr(experiment, "start_time", 0.0) or 0.0
            stop = args.stop_time or getattr(experiment, "stop_time", None) or 20.0
            step = args.step or getattr(experiment, "step", None) or 1e-3
            axes = tuple(a.strip() for a in args.axes.split(",") if a.strip())
            motion = floor(args.floor, stop - start, step, axes=axes, seed=args.seed,
                           quantity=args.floor_quantity, scale=args.floor_scale)
        try:
            result = cosimulate(system, motion, options, experiment=experiment,
                                ssp_path=args.ssp)
        except CosimulationError as exc:
            # nothing computed is lost: the rows recorded before the stop go to DIR
            if getattr(exc, "result", None) is not None and len(exc.result):
                args.out.mkdir(parents=True, exist_ok=True)
                exc.result.save(args.out / "result_partial.npz")
                exc.result.to_csv(args.out / "result_partial.csv")
                raise CosimulationError(f"{exc} Written: {args.out / 'result_partial.npz'} and "
                                        ".csv.", exc.result, exc.time, exc.component) from exc
            raise
        files = write_run(result, args.out, command=_command(args))
    finally:
        if workdir is not None:
            shutil.rmtree(workdir, ignore_errors=True)
    if args.json:
        print(json.dumps({**result.summary, "files": {k: str(v) for k, v in files.items()}},
                         indent=2, allow_nan=True))
    else:
        print(result.text())
        print("wrote " + ", ".join(str(p) for p in files.values()))
    return 0


def _command(args: argparse.Namespace) -> list[str]:
    """The options of this run as a command line (for the metadata)."""
    words = ["avis", NAME] + ([str(args.system)] if args.system is not None else [])
    for key, value in sorted(vars(args).items()):
        if key in ("system", "func", "command") or value is None or value is False:
            continue
        words += [f"--{key.replace('_', '-')}"] + ([] if value is True else [str(value)])
    return words
