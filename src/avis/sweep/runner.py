"""Run a sweep on Dask: a local cluster by default, or any ``distributed.Client``.

:func:`run` expands the spec into runs, keys each by a hash of its inputs, skips the
runs the journal already holds (resume), sends the rest to the cluster as
self-contained tasks (:mod:`avis.sweep.tasks`; the FMU bytes are scattered to the
workers once, not sent with every task), records each result as it arrives, shows
progress, and writes ``results.parquet`` and ``report.html``.

Examples
--------
>>> from distributed import Client                                   # doctest: +SKIP
>>> from avis.sweep import run                                       # doctest: +SKIP
>>> with Client("tcp://scheduler:8786") as client:                   # doctest: +SKIP
...     outcome = run("examples/sweep-siso-gains.toml", client=client, out="out/siso")
>>> print(outcome.summary())                                         # doctest: +SKIP
"""

from __future__ import annotations

import importlib
import json
import logging
import math
import os
import sys
import time
from collections import deque
from concurrent.futures import CancelledError
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, TextIO

from avis.errors import InputError, RunInterrupted

from .fmus import prepare_fmus
from .report import write_report
from .spec import SweepSpec, SweepSpecError, load_spec
from .store import Journal, columns_for, write_results
from .studies import campaign_files, files_digest
from .tasks import RunTask, run_key, run_task

__all__ = ["SweepOutcome", "Progress", "SchedulerError", "run", "local_client", "plan_tasks",
           "warm_up"]


class SchedulerError(InputError):
    """The scheduler given cannot be reached (the message names its address)."""


@dataclass
class SweepOutcome:
    """What a sweep did: counts, where its files are, and the rows of results.parquet."""

    out: Path
    results_path: Path
    report_path: Path | None
    total: int
    skipped: int
    ran: int
    ok: int
    failed: int
    elapsed_s: float
    rows: list[dict] = field(default_factory=list, repr=False)

    def summary(self) -> str:
        return (f"{self.total} runs: {self.skipped} already done (skipped), {self.ran} run now; "
                f"{self.ok} ok, {self.failed} failed in all; {self.elapsed_s:.1f} s; "
                f"results in {self.results_path}"
                + (f", report in {self.report_path}" if self.report_path else ""))


class Progress:
    """Runs done of ``total``: a bar redrawn in place on a terminal; otherwise one line
    each time another tenth of the runs is done (and at the end)."""

    def __init__(self, total: int, stream: TextIO | None = None,
                 interactive: bool | None = None):
        self.total = max(total, 0)
        self.stream = sys.stderr if stream is None else stream
        self.interactive = (bool(getattr(self.stream, "isatty", lambda: False)())
                            if interactive is None else interactive)
        self.done = 0
        self.failed = 0
        self.started = time.perf_counter()
        self._next_line = 1

    def _text(self) -> str:
        elapsed = time.perf_counter() - self.started
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.nan
        pct = 100.0 * self.done / self.total if self.total else 100.0
        return (f"{self.done}/{self.total} runs ({pct:3.0f} %), {self.failed} failed, "
                f"{elapsed:.0f} s elapsed" + (f", eta {eta:.0f} s" if self.done < self.total
                                               and math.isfinite(eta) else ""))

    def update(self, status: str) -> None:
        self.done += 1
        self.failed += status != "ok"
        if self.interactive:
            width = 30
            filled = int(width * self.done / self.total) if self.total else width
            self.stream.write(f"\r[{'#' * filled:<{width}}] {self._text()}   ")
            self.stream.flush()
        elif self.total and self.done * 10 >= self._next_line * self.total:
            while self.done * 10 >= self._next_line * self.total:
                self._next_line += 1
            self.stream.write(f"sweep: {self._text()}\n")
            self.stream.flush()

    def close(self) -> None:
        if self.interactive and self.total:
            self.stream.write("\n")
            self.stream.flush()


def local_client(workers: int | None = None):
    """A ``LocalCluster`` of ``workers`` processes (default: the machine's cores), one
    thread each, no dashboard; returns ``(client, cluster)``."""
    from distributed import Client, LocalCluster

    n = (os.cpu_count() or 1) if workers is None else workers
    if n < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None,
                           silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _connect(address: str):
    from distributed import Client

    try:
        return Client(address, timeout=30)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SchedulerError(f"--scheduler {address}: cannot connect ({exc})") from None


#: what a run imports (a design, the co-simulation, FMPy): warm_up imports them on a worker
_RUN_MODULES = ("avis.controllers.design", "avis.harness.transmissibility", "fmpy.fmi2")


def warm_up() -> str:
    """Import what a run needs, once per worker, before the first run is timed."""
    for module in _RUN_MODULES:
        importlib.import_module(module)

    return str(os.getpid())


def plan_tasks(spec: SweepSpec, fmu_sha256: Mapping[str, str | None]) -> list[RunTask]:
    """The spec's runs as tasks, keyed by the hash of their inputs (a campaign folder's
    files are read here and travel with each run that uses it)."""

    setup = spec.setup.to_dict()
    if spec.kind == "cosim":
        outputs = {"metrics": list(spec.outputs.metrics), "point": spec.outputs.point,
                   "peak_band_hz": list(spec.outputs.peak_band_hz),
                   "rms_band_hz": list(spec.outputs.rms_band_hz),
                   "vc_bands_hz": list(spec.outputs.vc_bands_hz),
                   "vc_target": spec.outputs.vc_target}
    else:
        outputs = {"metrics": list(spec.outputs.metrics)}
    base_dir = spec.base_dir
    files: dict[str, dict] = {}
    tasks, seen = [], {}
    problems = []
    for i, assignment in enumerate(spec.assignments()):
        data, digests = {}, None
        campaign = assignment.get("campaign", getattr(spec.setup, "campaign", None))
        if spec.kind != "cosim" and campaign not in (None, "analytic"):
            path = str(base_dir / campaign) if "campaign" in assignment else campaign
            if path not in files:
                try:
                    files[path] = campaign_files(path)
                except (OSError, ValueError) as exc:
                    raise SweepSpecError([("campaign", f"{path}: {exc}")], spec.source) from None
            data = {"campaign": files[path]}
            digests = {"campaign": files_digest(files[path])}
        key = run_key(spec.kind, setup, outputs, assignment, fmu_sha256, digests)
        if key in seen:
            problems.append(("case", f"runs {seen[key]} and {i} have the same inputs "
                                     f"({assignment}); each run must differ"))
        seen[key] = i
        tasks.append(RunTask(key, i, spec.kind, setup, outputs, assignment,
                             spec.outputs.artefacts, data))
    if problems:
        raise SweepSpecError(problems, spec.source)
    return tasks


def run(spec: SweepSpec | str | Path, client=None, *, out: str | Path,
        workers: int | None = None, scheduler: str | None = None,
        overrides: Mapping[str, Any] | None = None, retry_failed: bool = False,
        progress: bool | None = None, report: bool = True,
        say: Callable[[str], None] | None = None) -> SweepOutcome:
    """Run (or resume) a sweep; results go to ``out``.

    ``spec``: a :class:`SweepSpec` or a SPEC.toml path (``overrides`` then apply, e.g.
    ``{"cosim.duration_s": 5}``). ``client``: a ``distributed.Client`` to use (yours:
    any cluster manager's); else ``scheduler`` (an address such as
    ``tcp://127.0.0.1:8786``); else a local cluster of ``workers`` processes, started and
    stopped here. Runs already in ``out``'s journal are skipped; ``retry_failed`` runs
    the failed ones again. ``progress``: True a bar, False lines every 10 %, None a bar
    on a terminal. Raises :class:`~avis.errors.RunInterrupted` on Ctrl-C after saving
    what finished.
    """
    started = time.perf_counter()
    say = say or (lambda message: print(message, file=sys.stderr))
    if not isinstance(spec, SweepSpec):
        spec = load_spec(spec, overrides)
    elif overrides:
        raise ValueError("overrides apply when the spec is given as a path")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fmus = prepare_fmus(spec.setup, out / "fmus", say) if spec.kind == "cosim" else None
    tasks = plan_tasks(spec, fmus.sha256 if fmus else {})
    journal = Journal(out / "runs.jsonl")
    done = journal.load()
    pending = [t for t in tasks if t.key not in done
               or (retry_failed and done[t.key].get("status") != "ok")]
    description = {**spec.describe(), "runs": len(tasks)}
    if fmus is not None:
        description.update({"fmu_sha256": fmus.sha256, "fmus": {
            "plant": str(fmus.plant_path),
            "controller": None if fmus.controller_path is None else str(fmus.controller_path)}})
    _write_json(out / "sweep.json", description)
    skipped = len(tasks) - len(pending)
    say(f"sweep {spec.name}: {len(tasks)} runs, {skipped} already done, {len(pending)} to run")
    interrupted = None
    if pending:
        own = client is None
        cluster = None
        if own:
            client, cluster = ((_connect(scheduler), None) if scheduler
                               else local_client(workers))
        try:
            interrupted = _execute(client, pending, fmus, journal, out, progress, say)
        finally:
            if own:
                _close(client, cluster)
    rows_by_key = journal.load()
    rows = [rows_by_key[t.key] for t in tasks if t.key in rows_by_key]
    columns = columns_for(spec.variables, spec.outputs.metrics, rows)
    results_path = write_results(out / "results.parquet", rows, columns, description)
    report_path = None
    if report and rows:
        report_path = write_report(out)
    n_ok = sum(r.get("status") == "ok" for r in rows)
    outcome = SweepOutcome(out, results_path, report_path, len(tasks), skipped,
                           len(pending) if interrupted is None else interrupted,
                           n_ok, len(rows) - n_ok, time.perf_counter() - started, rows)
    if interrupted is not None:
        raise RunInterrupted(f"interrupted after {interrupted} of {len(pending)} runs; "
                             f"{len(rows)} rows saved in {results_path}; run the same command "
                             "again to resume", result=outcome)
    return outcome


def _execute(client, pending: list[RunTask], fmus, journal: Journal, out: Path,
             progress: bool | None, say: Callable[[str], None]) -> int | None:
    """Submit the pending runs and record each as it finishes; returns None when all
    finished, or the number finished when interrupted."""

    from distributed import as_completed

    workers = client.scheduler_info().get("workers", {})
    if not workers:
        try:
            client.wait_for_workers(1, timeout=120)
        except TimeoutError:
            raise SchedulerError(f"no worker connected to the scheduler "
                                 f"{client.scheduler.address} within 120 s") from None
        workers = client.scheduler_info().get("workers", {})
    threaded = [a for a, w in workers.items() if w.get("nthreads", 1) > 1]
    if threaded:
        say(f"note: {len(threaded)} worker(s) have more than one thread; runs in one worker "
            "process are serialised (pythonfmu), so start workers with --nthreads 1")
    client.run(warm_up)
    # The FMU bytes go to every worker once. Scattered data lives on the workers only: if
    # every worker holding it dies (a crashing FMU can kill them all), the runs waiting for
    # it are cancelled by Dask; they are then scattered again and those runs resubmitted.
    shared: dict[str, Any] = {"plant": None, "controller": None}

    def scatter_fmus() -> None:
        if fmus is not None:
            shared["plant"] = client.scatter(fmus.plant, broadcast=True, hash=False)
            if fmus.controller is not None:
                shared["controller"] = client.scatter(fmus.controller, broadcast=True,
                                                      hash=False)

    scatter_fmus()
    # At most two runs per worker thread are handed to the scheduler at a time (more as
    # runs finish): one running and one waiting, so a worker that finishes a run starts the
    # next without a round trip through this client (which cost about 25 ms per run, a
    # third of a 20 s run on native FMUs). Dask's scheduler keeps the waiting ones until a
    # thread is free (root-task queuing), so a worker process that dies -- an FMU that
    # crashes it -- takes down only the run it was running, and a sweep of 10,000 runs keeps
    # a small graph on the scheduler. The cap follows the cluster as workers come and go.
    queue = deque(pending)
    in_flight: dict[str, tuple[Any, RunTask]] = {}

    def capacity() -> int:
        return 2 * max(1, sum(client.nthreads().values()))

    def submit_one():
        task = queue.popleft()
        # a resubmitted run gets a key of its own: the scheduler may still be forgetting
        # the cancelled one, and a new task under that key is cancelled with it
        attempt = resubmitted.get(task.key, 0)
        key = f"avis-sweep-{task.key}" + (f"-{attempt}" if attempt else "")
        future = client.submit(run_task, task, shared["plant"], shared["controller"],
                               key=key, pure=False, retries=0)
        in_flight[future.key] = (future, task)
        return future

    resubmitted: dict[str, int] = {}

    cap = capacity()
    completed = as_completed([submit_one() for _ in range(min(cap, len(queue)))])
    checked = time.monotonic()
    bar = Progress(len(pending), interactive=progress)
    finished = 0
    try:
        for future in completed:
            _, task = in_flight.pop(future.key)
            try:
                row = future.result()
            except CancelledError as exc:
                # not cancelled by us: its input (the scattered FMU bytes) was lost with the
                # workers that held it; scatter again and run it again (three times at most)
                future.release()
                if resubmitted.get(task.key, 0) < 3:
                    resubmitted[task.key] = resubmitted.get(task.key, 0) + 1
                    if any(f is not None and f.status != "finished" for f in shared.values()):
                        scatter_fmus()
                    queue.appendleft(task)
                    while queue and len(in_flight) < cap:
                        completed.add(submit_one())
                    continue
                row = _lost_run_row(task, exc)
            except Exception as exc:  # noqa: BLE001 - a lost worker, a task that did not run
                row = _lost_run_row(task, exc)
            future.release()
            _save_artefacts(out, row)
            journal.append(row)
            finished += 1
            bar.update(row["status"])
            if time.monotonic() - checked > 1.0:
                cap, checked = capacity(), time.monotonic()
            while queue and len(in_flight) < cap:
                completed.add(submit_one())
    except KeyboardInterrupt:
        bar.close()
        client.cancel([f for f, _ in in_flight.values()])
        return finished
    bar.close()
    return None


def _lost_run_row(task: RunTask, exc: BaseException) -> dict:
    name = type(exc).__name__
    text = str(exc)
    if name == "KilledWorker":
        text = ("the worker process running this run died (and again on the workers it was "
                "retried on): an FMU that crashes its process (segfault, abort) does this. "
                f"Dask: {exc}")
    return {"key": task.key, "index": task.index, **dict(task.assignment), "status": "error",
            "error_type": name, "error": text, "elapsed_s": None, "cpu_s": None, "worker": None,
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def _save_artefacts(out: Path, row: dict) -> None:
    artefacts = row.pop("_artefacts", None)
    if not artefacts:
        return
    folder = out / "runs" / row["key"]
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in artefacts.items():
        (folder / name).write_bytes(data)
    row["artefacts"] = str(folder.relative_to(out))


def _close(client, cluster) -> None:
    """Close the client and the cluster it started. Results are all recorded by now; a
    worker process that aborts while it exits (see docs/sweeps.md) changes none of them."""
    try:
        client.close()
    finally:
        if cluster is not None:
            cluster.close()


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, path)
