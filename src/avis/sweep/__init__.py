"""Sweeps and Monte Carlo studies of closed-loop co-simulations on Dask (docs/sweeps.md).

``avis sweep SPEC.toml --out DIR`` and :func:`run` expand a spec (grids, lists, random
draws) into self-contained runs, run them on a local Dask cluster or any
``distributed.Client``, resume what an interrupted sweep left, and write one Parquet
table and an HTML report.
"""

from .report import write_report
from .runner import Progress, SchedulerError, SweepOutcome, local_client, plan_tasks, run
from .spec import (FORMAT, METRICS, SweepSpec, SweepSpecError, load_spec, parse_override,
                   spec_from_dict)
from .store import read_results
from .tasks import RunTask, run_key, run_task

__all__ = ["run", "load_spec", "spec_from_dict", "parse_override", "write_report",
           "read_results", "SweepSpec", "SweepSpecError", "SweepOutcome", "SchedulerError",
           "Progress", "RunTask", "run_task", "run_key", "plan_tasks", "local_client",
           "FORMAT", "METRICS"]
