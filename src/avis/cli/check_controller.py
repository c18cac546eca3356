"""``avis check-controller``: a controller FMU against docs/controller-contract.md."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "check-controller"
HELP = ("check a controller FMU against docs/controller-contract.md (exit code: errors; a run "
        "that crashes, exits or hangs is an error)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("fmu", type=Path)
    parser.add_argument("--table", type=Path, default=None,
                        help="table description whose sensor and actuator names the FMU must use")
    parser.add_argument("--no-run", action="store_true", help="check the model description only")
    parser.add_argument("--isolate", choices=("foreign", "all", "none"), default="foreign",
                        help="run the FMU in a worker process: if avis did not build it "
                             "(foreign, default), always (all) or never (none); a crash, exit or "
                             "hang in a worker is reported as an error")
    parser.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                        help="longest an FMI call of the FMU may take in its worker process "
                             "(default: 20 s)")
    parser.add_argument("--json", action="store_true")


def run(args: argparse.Namespace) -> int:
    from avis.controllers.contract import DEFAULT_TIMEOUT, check_controller_fmu, error_count
    from avis.errors import InputError

    timeout = DEFAULT_TIMEOUT if args.timeout is None else args.timeout
    if not timeout > 0:
        raise InputError(f"--timeout {args.timeout}: must be a positive number of seconds")
    table = None
    if args.table is not None:
        from avis.physics import load_table

        table = load_table(args.table)
    problems = check_controller_fmu(args.fmu, table=table, run=not args.no_run,
                                    isolate=args.isolate, timeout=timeout)
    if args.json:
        print(json.dumps([{"severity": p.severity, "message": p.message, "variable": p.variable,
                           "sourceline": p.sourceline} for p in problems], indent=2))
    else:
        for p in problems:
            print(f"{args.fmu}: {p}")
        n_err = error_count(problems)
        print(f"{args.fmu}: {n_err} error(s), {len(problems) - n_err} warning(s)"
              + (" - conforms to the avis controller contract" if n_err == 0 else ""))
    return min(error_count(problems), 125)
