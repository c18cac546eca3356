"""``avis sweep SPEC.toml --out DIR``: many closed-loop runs on Dask; ``--report DIR`` draws them.

Runs on a local Dask cluster (``--workers N`` processes, default: the cores) or on a
running scheduler (``--scheduler tcp://HOST:PORT``). Writes DIR/results.parquet (one row
per run), DIR/report.html, DIR/runs.jsonl (the journal: rerun the same command to
resume) and DIR/fmus/. The SPEC format is in docs/sweeps.md.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from avis.errors import InputError

NAME = "sweep"
HELP = ("run a parameter sweep or Monte Carlo study (co-simulations, identifications, "
        "diagnoses) on Dask")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", type=Path, nargs="?", metavar="SPEC.toml",
                        help="the sweep spec (docs/sweeps.md)")
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help="folder for results.parquet, report.html and the journal")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="local Dask worker processes (default: the number of cores)")
    where.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                       help="run on this Dask scheduler (workers started with --nthreads 1)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a spec field, e.g. --set cosim.duration_s=5 or "
                             "--set random.draws=8 (repeatable; VALUE is read as TOML)")
    parser.add_argument("--batch", type=int, default=None, metavar="N",
                        help="runs per Dask task (default: chosen from the runs' durations, "
                             "several short runs to a task; 1: one run per task)")
    parser.add_argument("--retry-failed", action="store_true",
                        help="run again the runs that failed before (default: skip them too)")
    parser.add_argument("--no-report", action="store_true", help="do not write report.html")
    parser.add_argument("--report", type=Path, default=None, metavar="DIR",
                        help="only (re)draw DIR/report.html from DIR/results.parquet")
    parser.add_argument("--json", action="store_true", help="print a machine-readable summary")


def run(args: argparse.Namespace) -> int:
    """Run or resume the sweep (or only draw the report); 0 when every run is ok,
    1 when some failed (they are in the results with their error)."""
    from avis.sweep import parse_override, run as run_sweep, write_report

    if args.report is not None:
        if args.spec is not None or args.out is not None:
            raise InputError("--report DIR draws an existing sweep; give no SPEC or --out")
        results = args.report / "results.parquet"
        if not results.is_file():
            raise InputError(f"{results}: no such file (run `avis sweep SPEC --out "
                             f"{args.report}` first)")
        path = write_report(args.report)
        print(json.dumps({"report": str(path)}) if args.json else f"wrote {path}")
        return 0
    if args.spec is None or args.out is None:
        raise InputError("give SPEC.toml and --out DIR (or --report DIR)")
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    if args.batch is not None and args.batch < 1:
        raise InputError(f"--batch must be at least 1, got {args.batch}")
    overrides = dict(parse_override(text) for text in args.set)
    outcome = run_sweep(args.spec, out=args.out, workers=args.workers,
                        scheduler=args.scheduler, overrides=overrides,
                        retry_failed=args.retry_failed, report=not args.no_report,
                        batch=args.batch)
    if args.json:
        print(json.dumps({"total": outcome.total, "skipped": outcome.skipped,
                          "ran": outcome.ran, "ok": outcome.ok, "failed": outcome.failed,
                          "elapsed_s": round(outcome.elapsed_s, 3),
                          "results": str(outcome.results_path),
                          "report": None if outcome.report_path is None
                          else str(outcome.report_path)}, indent=2))
    else:
        print(outcome.summary())
        if outcome.failed:
            print(f"{outcome.failed} run(s) failed; their errors are in the results "
                  "(status, error_type, error)", file=sys.stderr)
    return 0 if outcome.failed == 0 else 1
