"""Run a sweep on Dask: a local cluster by default, or any ``distributed.Client``.

:func:`run` expands the spec into runs, keys each by a hash of its inputs, skips the
runs the journal already holds (resume), sends the rest to the cluster as
self-contained tasks (:mod:`avis.sweep.tasks`; the FMU bytes reach every worker once,
by a worker plugin, :mod:`avis.sweep.plugin`, not with every task; short runs travel
several to a task, :func:`batch_size`), records each result as it arrives, shows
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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, TextIO

from avis.errors import InputError, RunInterrupted

from .fmus import prepare_fmus
from .plugin import FmuBytesPlugin
from .report import write_report
from .spec import SweepSpec, SweepSpecError, load_spec
from .store import Journal, columns_for, write_results
from .studies import campaign_files, files_digest
from .tasks import RunTask, run_batch, run_key

__all__ = ["SweepOutcome", "Progress", "SchedulerError", "run", "local_client", "plan_tasks",
           "warm_up", "batch_size", "TARGET_TASK_S", "MAX_BATCH"]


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


#: glibc's mmap threshold in the workers [bytes]: its own dynamic ceiling (32 MiB on
#: 64-bit Linux). Dask's nanny sets ``MALLOC_TRIM_THRESHOLD_`` in every worker it starts,
#: and setting any malloc tunable freezes glibc's mmap threshold at 128 KiB: each array of
#: more than 16,000 doubles (a 20 s record at 1 ms) is then a fresh mmap, page-faulted
#: and zeroed, and unmapped when freed. A run cost 13-15 % more CPU that way
#: (docs/performance.md, "Sweeps: what limits the speed-up"). With this threshold such
#: arrays come from the heap again, while Dask's trim threshold still returns freed
#: memory at the top of the heap to the system.
WORKER_MMAP_THRESHOLD = 32 * 2**20


def local_client(workers: int | None = None):
    """A ``LocalCluster`` of ``workers`` processes (default: the machine's cores), one
    thread each, no dashboard, glibc's mmap threshold at :data:`WORKER_MMAP_THRESHOLD`
    in the workers; returns ``(client, cluster)``."""
    import dask
    from distributed import Client, LocalCluster

    n = (os.cpu_count() or 1) if workers is None else workers
    if n < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}) or {})
    environ.setdefault("MALLOC_MMAP_THRESHOLD_", WORKER_MMAP_THRESHOLD)
    with dask.config.set({"distributed.nanny.pre-spawn-environ": environ}):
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
        progress: bool | None = None, report: bool = True, batch: int | None = None,
        say: Callable[[str], None] | None = None) -> SweepOutcome:
    """Run (or resume) a sweep; results go to ``out``.

    ``spec``: a :class:`SweepSpec` or a SPEC.toml path (``overrides`` then apply, e.g.
    ``{"cosim.duration_s": 5}``). ``client``: a ``distributed.Client`` to use (yours:
    any cluster manager's); else ``scheduler`` (an address such as
    ``tcp://127.0.0.1:8786``); else a local cluster of ``workers`` processes, started and
    stopped here. Runs already in ``out``'s journal are skipped; ``retry_failed`` runs
    the failed ones again. ``progress``: True a bar, False lines every 10 %, None a bar
    on a terminal. ``batch``: runs per Dask task (None: chosen from the runs' durations,
    :func:`batch_size`; 1: one run per task). Raises :class:`~avis.errors.RunInterrupted`
    on Ctrl-C after saving what finished.
    """
    if batch is not None and (not isinstance(batch, int) or batch < 1):
        raise InputError(f"batch must be a whole number of runs per task, at least 1, "
                         f"not {batch!r}")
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
            interrupted = _execute(client, pending, fmus, journal, out, progress, say, batch)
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
             progress: bool | None, say: Callable[[str], None],
             batch: int | None = None) -> int | None:
    """Submit the pending runs and record each as it finishes; returns None when all
    finished, or the number finished when interrupted. ``batch``: runs per task (None:
    :func:`batch_size` chooses)."""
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
    # The FMU bytes go to every worker once, by a worker plugin (avis.sweep.plugin): the
    # scheduler sets it up on every worker that joins, a restarted one too, so no run
    # depends on data held by a worker that may die.
    refs: dict[str, str | None] = {"plant": None, "controller": None}
    plugin = None
    if fmus is not None:
        digests = fmus.sha256
        refs = {"plant": digests["plant"], "controller": digests.get("controller")}
        plugin = FmuBytesPlugin({d: b for d, b in ((digests["plant"], fmus.plant),
                                                    (digests.get("controller"), fmus.controller))
                                 if d is not None})
        client.register_plugin(plugin)
    try:
        return _drive(client, pending, refs, journal, out, progress, batch)
    finally:
        if plugin is not None:
            try:
                client.unregister_worker_plugin(plugin.name)
            except Exception:  # noqa: BLE001 - a cluster already gone keeps nothing of ours
                pass


def _drive(client, pending: list[RunTask], refs: Mapping[str, str | None], journal: Journal,
           out: Path, progress: bool | None, batch: int | None) -> int | None:
    """Hand the runs to the cluster in tasks and record each row as it comes back (see
    :func:`_execute`)."""
    from distributed import as_completed

    # At most two tasks per worker thread are handed to the scheduler at a time (more as
    # tasks finish): one running and one waiting, so a worker that finishes a task starts
    # the next without a round trip through this client. Dask's scheduler keeps the
    # waiting ones until a thread is free (root-task queuing), so a worker process that
    # dies -- an FMU that crashes it -- takes down only the task it was running, and a
    # sweep of 10,000 runs keeps a small graph on the scheduler. Short runs travel several
    # to a task (:func:`batch_size`); a task whose worker died is split into its runs,
    # each sent again alone, so the one that crashes is found and the others finish.
    queue = deque(pending)
    retry: deque[RunTask] = deque()  # runs sent again, each alone
    in_flight: dict[str, tuple[Any, list[RunTask]]] = {}
    durations: list[float] = []
    attempts: dict[str, int] = {}  # times a run was sent again (for a key of its own)
    retries: dict[str, int] = {}  # times a run was sent again after a loss not its own

    def threads() -> int:
        return max(1, sum(client.nthreads().values()))

    def submit_one():
        if retry:
            runs = [retry.popleft()]
        else:
            n = batch if batch is not None else batch_size(durations, len(queue), n_threads)
            runs = [queue.popleft() for _ in range(min(n, len(queue)))]
        # a resubmitted run gets a key of its own: the scheduler may still be forgetting
        # the cancelled one, and a new task under that key is cancelled with it
        attempt = attempts.get(runs[0].key, 0)
        key = (f"avis-sweep-{runs[0].key}" + (f"+{len(runs) - 1}" if len(runs) > 1 else "")
               + (f"-{attempt}" if attempt else ""))
        future = client.submit(run_batch, runs, refs["plant"], refs["controller"],
                               key=key, pure=False, retries=0)
        in_flight[future.key] = (future, runs)
        return future

    def waiting() -> bool:
        return bool(queue or retry)

    def lost(runs: list[RunTask], exc: BaseException) -> list[dict]:
        """A task that did not come back. run_batch never raises, so the cluster failed:
        the worker died running it (KilledWorker: Dask gave up after
        ``allowed-failures`` deaths), or its result was lost with the worker that held
        it, or the scheduler dropped it. A batch that killed its workers is split: each
        run is sent again alone, so the one that crashes is found. Any other loss: the
        runs are sent again (three times at most). Returns the rows of the runs given up
        on."""
        killed = type(exc).__name__ == "KilledWorker"
        rows = []
        for task in runs:
            if killed and len(runs) > 1:
                retry.append(task)
            elif not killed and retries.get(task.key, 0) < 3:
                retries[task.key] = retries.get(task.key, 0) + 1
                retry.append(task)
            else:
                rows.append(_lost_run_row(task, exc))
                continue
            attempts[task.key] = attempts.get(task.key, 0) + 1
        return rows

    n_threads = threads()
    cap = 2 * n_threads
    completed = as_completed()
    while waiting() and len(in_flight) < cap:
        completed.add(submit_one())
    checked = time.monotonic()
    bar = Progress(len(pending), interactive=progress)
    finished = 0
    try:
        for future in completed:
            _, runs = in_flight.pop(future.key)
            try:
                rows = future.result()
            except Exception as exc:  # noqa: BLE001 - run_batch never raises: the cluster failed
                future.release()
                rows = lost(runs, exc)
            future.release()
            for row in rows:
                _save_artefacts(out, row)
            journal.append(*rows)
            for row in rows:
                finished += 1
                bar.update(row["status"])
                if row.get("elapsed_s") is not None:
                    durations.append(row["elapsed_s"])
            if time.monotonic() - checked > 1.0:
                n_threads, checked = threads(), time.monotonic()
                cap = 2 * n_threads
            while waiting() and len(in_flight) < cap:
                completed.add(submit_one())
    except KeyboardInterrupt:
        bar.close()
        client.cancel([f for f, _ in in_flight.values()])
        return finished
    bar.close()
    return None


#: a task of several runs aims at about this much work [s]: long enough that the
#: scheduler's and client's share per run (some milliseconds of CPU on the same cores,
#: docs/performance.md) stays small, short enough that progress and a resume lose little
TARGET_TASK_S = 0.5
#: never more runs than this in one task
MAX_BATCH = 32


def batch_size(durations: list[float], queued: int, threads: int) -> int:
    """How many runs the next task takes. While no run has finished (their cost is
    unknown): two when at least eight per thread wait (``ceil(queued / (4 threads)) >=
    2``; this halves a big sweep's first tasks and costs a long run one run of latency),
    else one. Then enough runs of the median duration so far to make
    :data:`TARGET_TASK_S` (at most :data:`MAX_BATCH`), but never more than
    ``ceil(queued / (2 threads))``: with two tasks per thread in flight, the last tasks
    stay small enough that the workers finish together. Runs of 0.5 s or more go one
    to a task."""
    if queued <= 0:
        return 1
    if not durations:
        return max(1, min(2, math.ceil(queued / (4 * max(threads, 1)))))
    recent = sorted(durations[-64:])
    typical = recent[len(recent) // 2]
    want = MAX_BATCH if typical <= 0 else int(min(TARGET_TASK_S / typical, MAX_BATCH))
    share = math.ceil(queued / (2 * max(threads, 1)))
    return max(1, min(want, MAX_BATCH, share))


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
