"""Sweep scaling: 16 closed-loop runs of 20 s, serial in one process vs 2 Dask workers.

What is timed (``--repeat`` times, best and worst kept):

* **serial**: the 16 runs of examples/sweep-siso-gains.toml (SISO controller, VC-C floor,
  20 s at 1 ms, the example's four metrics), each by :func:`avis.sweep.tasks.run_task` --
  the very function a worker runs -- one after the other in this process. The FMUs are
  built before timing starts (they are built once per sweep either way).
* **2 workers**: ``avis.sweep.run`` of the same spec on a LocalCluster of 2 worker
  processes (1 thread each) into a fresh folder whose FMUs are already built: planning,
  the FMU bytes' worker plugin, the tasks (short runs several to a task), the journal and
  results.parquet (no report). The
  cluster's start (and the workers' first imports) is timed apart, as *cluster start*.
* **CPU time** of the runs (``time.process_time`` over each run, the ``cpu_s`` column),
  serial and in the workers: a run's own cost without the waits for a shared core; when
  the wall times exceed it, other work took the cores.
* **per-task overhead** of the sweep: (2 x sweep wall time - sum of the 16 runs' own
  times measured in the workers) / 16: the time per run a worker slot spends not
  computing (scheduling, transfers, recording, the tail where one worker idles).
* **Dask round trip**: 200 empty tasks submitted at once and gathered on the same
  cluster, per task.
* **memory**: the serial process's resident memory after its first run and after the
  first 16 serial runs, before a cluster is started in the process (what a worker process
  grows by per run).

Speed-up = serial wall time / 2-worker sweep wall time of the same repeat (cluster start
excluded). On a shared machine the wall times are mostly waits for a core, so the
section also gives the speed-up an idle machine would show, from the runs' CPU times
(see the section it writes). The projection to 10,000 runs on 100 workers uses only these
numbers.

``--longer 200`` times the same 16 runs again with 200 s each (a table of its own): what
the speed-up is once a run costs more than the sweep's fixed costs.

``--malloc`` instead times the 16 serial runs (one BLAS thread) in fresh processes under
three glibc malloc settings: none, Dask's ``MALLOC_TRIM_THRESHOLD_=65536`` (what a Dask
nanny sets in every worker), and that with ``MALLOC_MMAP_THRESHOLD_=33554432`` (what avis's
local cluster adds): what a run costs in a Dask worker, without Dask.

``--unzip`` instead times the 16 serial runs in this process with the FMUs unzipped once
and reused (what run_task does, :func:`avis.harness.master.reuse_extracted_fmus`) against
unzipped afresh for every run (the reuse switched off after each run, which removes the
folders), interleaved.

Usage: ``.venv/bin/python benchmarks/sweep_scaling.py --repeat 3 --longer 200 --write-doc docs/performance.md``,
``.venv/bin/python benchmarks/sweep_scaling.py --malloc --repeat 5`` and
``.venv/bin/python benchmarks/sweep_scaling.py --unzip --repeat 5``
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Sequence

from _common import load_average, machine_info, update_doc

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "examples" / "sweep-siso-gains.toml"
SECTION = "## Sweeps on Dask (issue 12)"
PACKAGES = ("numpy", "fmpy", "pythonfmu", "dask", "distributed", "pyarrow")


def _noop(i: int) -> int:
    return i


def resident_mib() -> float:
    """Resident memory of this process (MiB), from /proc/self/statm."""
    with open("/proc/self/statm") as stream:
        return int(stream.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def measure(repeat: int, log, duration_s: float = 20.0, batch: int | None = None) -> dict:
    from avis.sweep import load_spec, local_client, plan_tasks, run, run_task
    from avis.sweep.fmus import prepare_fmus

    spec = load_spec(SPEC, {"cosim.duration_s": duration_s})
    work = Path(tempfile.mkdtemp(prefix="avis_sweep_bench_"))
    try:
        fmus = prepare_fmus(spec.setup, work / "fmus", log)
        tasks = plan_tasks(spec, fmus.sha256)
        run_task(tasks[0], fmus.plant, fmus.controller)  # imports, as a worker's warm-up does
        rss = [resident_mib()]
        serial, serial_runs, parallel, starts, overheads, run_sums, trips = [], [], [], [], [], [], []
        serial_cpu, worker_cpu = [], []
        for k in range(repeat):
            log(f"repeat {k + 1}/{repeat}: serial, 16 runs of {duration_s:g} s")
            t0 = time.perf_counter()
            rows = [run_task(t, fmus.plant, fmus.controller) for t in tasks]
            serial.append(time.perf_counter() - t0)
            serial_runs.append(sum(r["elapsed_s"] for r in rows))
            serial_cpu.append(sum(r["cpu_s"] for r in rows))
            if k == 0:  # before any cluster lives in this process
                rss.append(resident_mib())
            assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
            log(f"  {serial[-1]:.2f} s; starting a LocalCluster of 2 workers")
            t0 = time.perf_counter()
            client, cluster = local_client(2)
            try:
                from avis.sweep.runner import warm_up

                client.run(warm_up)
                starts.append(time.perf_counter() - t0)
                out = work / f"sweep{k}"
                shutil.copytree(work / "fmus", out / "fmus")
                t0 = time.perf_counter()
                outcome = run(spec, client=client, out=out, report=False, say=lambda _m: None,
                              progress=False, batch=batch)
                parallel.append(time.perf_counter() - t0)
                assert outcome.ok == 16, outcome.summary()
                run_sums.append(sum(r["elapsed_s"] for r in outcome.rows))
                worker_cpu.append(sum(r["cpu_s"] for r in outcome.rows))
                overheads.append((2 * parallel[-1] - run_sums[-1]) / 16)
                t0 = time.perf_counter()
                futures = client.map(_noop, range(200), pure=False)
                client.gather(futures)
                trips.append((time.perf_counter() - t0) / 200)
            finally:
                client.close()
                cluster.close()
            log(f"  2 workers: {parallel[-1]:.2f} s (cluster start {starts[-1]:.2f} s)")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {"serial": serial, "serial_runs": serial_runs, "parallel": parallel,
            "starts": starts, "overheads": overheads, "run_sums": run_sums, "trips": trips,
            "serial_cpu": serial_cpu, "worker_cpu": worker_cpu, "rss": rss}


MALLOC_SETTINGS = (
    ("glibc defaults", {}),
    ("MALLOC_TRIM_THRESHOLD_=65536 (Dask's nanny)", {"MALLOC_TRIM_THRESHOLD_": "65536"}),
    ("that + MALLOC_MMAP_THRESHOLD_=33554432 (avis's local cluster)",
     {"MALLOC_TRIM_THRESHOLD_": "65536", "MALLOC_MMAP_THRESHOLD_": "33554432"}),
)


def _serial_child(duration_s: float) -> None:
    """In a fresh process: build (or reuse) the FMUs, one warm-up run, then print the
    16 runs' wall and CPU time as JSON."""
    import json

    from avis.sweep import load_spec, plan_tasks, run_task
    from avis.sweep.fmus import prepare_fmus

    spec = load_spec(SPEC, {"cosim.duration_s": duration_s})
    fmus = prepare_fmus(spec.setup, Path(os.environ["AVIS_BENCH_FMUS"]), lambda _m: None)
    tasks = plan_tasks(spec, fmus.sha256)
    run_task(tasks[0], fmus.plant, fmus.controller)
    t0, c0 = time.perf_counter(), time.process_time()
    rows = [run_task(t, fmus.plant, fmus.controller) for t in tasks]
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}))


def measure_malloc(repeat: int, log) -> list[tuple[str, list[float], list[float]]]:
    """The 16 serial runs under each of MALLOC_SETTINGS, ``repeat`` fresh processes each
    (interleaved), one BLAS thread: [(setting, walls, cpus)]."""
    import json
    import subprocess

    work = Path(tempfile.mkdtemp(prefix="avis_malloc_bench_"))
    out = [(name, [], []) for name, _ in MALLOC_SETTINGS]
    try:
        for k in range(repeat):
            for (name, extra), (_, walls, cpus) in zip(MALLOC_SETTINGS, out):
                env = {key: v for key, v in os.environ.items() if not key.startswith("MALLOC_")}
                env.update(extra, OPENBLAS_NUM_THREADS="1", AVIS_BENCH_FMUS=str(work))
                done = subprocess.run([sys.executable, __file__, "--serial-child"], env=env,
                                      capture_output=True, text=True, check=True)
                got = json.loads(done.stdout.strip().splitlines()[-1])
                walls.append(got["wall"])
                cpus.append(got["cpu"])
                log(f"repeat {k + 1}/{repeat}, {name}: {got['wall']:.3f} s")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


def measure_unzip(repeat: int, log) -> dict[str, tuple[list[float], list[float]]]:
    """The 16 serial runs with the FMUs reused and unzipped afresh for each run:
    {label: (walls, cpus)}."""
    from avis.harness.master import reuse_extracted_fmus
    from avis.sweep import load_spec, plan_tasks, run_task
    from avis.sweep.fmus import prepare_fmus

    spec = load_spec(SPEC, {"cosim.duration_s": 20.0})
    work = Path(tempfile.mkdtemp(prefix="avis_unzip_bench_"))
    out: dict[str, tuple[list[float], list[float]]] = {"reused": ([], []), "afresh": ([], [])}
    try:
        fmus = prepare_fmus(spec.setup, work / "fmus", log)
        tasks = plan_tasks(spec, fmus.sha256)
        run_task(tasks[0], fmus.plant, fmus.controller)
        for k in range(repeat):
            for label in out:
                t0, c0 = time.perf_counter(), time.process_time()
                for t in tasks:
                    row = run_task(t, fmus.plant, fmus.controller)
                    assert row["status"] == "ok", row["error"]
                    if label == "afresh":
                        reuse_extracted_fmus(False)
                out[label][0].append(time.perf_counter() - t0)
                out[label][1].append(time.process_time() - c0)
                log(f"repeat {k + 1}/{repeat}, {label}: {out[label][0][-1]:.3f} s")
    finally:
        reuse_extracted_fmus(False)
        shutil.rmtree(work, ignore_errors=True)
    return out


def markdown_section(m: dict, machine: dict, command: str, load: tuple[str, str],
                     niceness: int = 0, longer: Sequence[tuple[float, dict]] = ()) -> str:
    rss = m.pop("rss")
    n = len(m["serial"])
    ratios = [a / b for a, b in zip(m["serial"], m["parallel"])]
    median = float(statistics.median(ratios))
    best = {k: min(v) for k, v in m.items()}
    worst = {k: max(v) for k, v in m.items()}
    # On an idle machine a run's wall time is its CPU time (the runs are CPU-bound: one
    # thread, no I/O), so the CPU times give the wall times the machine would show idle:
    # serial = the 16 runs' CPU; 2 workers = half the workers' CPU (16 equal runs split 8
    # and 8 when neither worker is slowed by other work) plus one Dask round trip per run
    # of a worker. Both CPU times were measured under the same contention, which inflates
    # them too (cache misses after each switch), the workers' more: a conservative figure.
    idle = [sc / (wc / 2 + 8 * trip) for sc, wc, trip in
            zip(m["serial_cpu"], m["worker_cpu"], m["trips"])]
    loads = [float(x) for x in load if x != "unknown"]
    quiet = bool(loads) and max(loads) < 2.5
    per_run = best["serial_cpu"] / 16
    overhead = min(m["overheads"])
    projected = 100 * (per_run + best["trips"]) 
    serial_10k = 10_000 * per_run
    rows = "\n".join(
        f"| {k + 1} | {m['serial'][k]:.2f} | {m['parallel'][k]:.2f} | {ratios[k]:.2f}x | "
        f"{m['serial_cpu'][k]:.2f} | {m['worker_cpu'][k]:.2f} | {idle[k]:.2f}x | "
        f"{m['starts'][k]:.2f} |" for k in range(n))
    if quiet:
        verdict = (f"measured median {median:.2f}x: goal {'met' if median >= 1.7 else 'NOT met'}")
    else:
        verdict = (f"not measurable on this run's loaded machine (load {load[0]} -> {load[1]}: "
                   "the wall times are mostly waiting for a core; a serial/parallel ratio then "
                   "says more about the other work than about avis, and can even exceed 2). "
                   f"Measured median {median:.2f}x; from the CPU times, an idle machine would "
                   f"give {statistics.median(idle):.2f}x (median; {min(idle):.2f}x to "
                   f"{max(idle):.2f}x): goal "
                   f"{'met' if statistics.median(idle) >= 1.7 else 'NOT met'} by that estimate, "
                   "to be confirmed on a quiet machine")
    lines = [
        SECTION, "",
        "16 runs of examples/sweep-siso-gains.toml (20 s simulated at 1 ms each, SISO "
        "controller, VC-C floor, metrics transmissibility, band_rms, vc, stability), serial "
        "in one process against `avis.sweep.run` on a LocalCluster of 2 worker processes, "
        f"{n} repeat(s), each serial then parallel. Written by "
        "`benchmarks/sweep_scaling.py` (its docstring says exactly what is timed).", "",
        f"Command: `{command}`", "",
        f"Machine: {machine['cpu']}, {machine['logical_cpus']} logical CPUs, {machine['os']}; "
        f"Python {machine['python']}, numpy {machine['numpy']}, fmpy {machine['fmpy']}, "
        f"pythonfmu {machine['pythonfmu']}, dask {machine['dask']}, distributed "
        f"{machine['distributed']}, pyarrow {machine['pyarrow']}; {machine['date']}; "
        f"1-minute load average {load[0]} at start, {load[1]} at end (the machine is "
        "shared: a load above 2 means other work competed for the two cores)"
        + (f"; the benchmark and its workers ran at niceness {niceness} (other work at 0)"
           if niceness < 0 else "") + ".", "",
        "| repeat | serial, 16 runs (s) | 2 workers, 16 runs (s) | speed-up | CPU serial (s) "
        "| CPU in the workers (s) | idle-machine estimate | cluster start (s) |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
        rows, "",
        f"Per-task overhead of the sweep (2 x wall - the runs' own wall times, per run): "
        f"{overhead:.3f} s best, {max(m['overheads']):.3f} s worst; a Dask round trip of an "
        f"empty task: {1e3 * best['trips']:.2f} ms best, {1e3 * worst['trips']:.2f} ms worst. "
        f"A run's CPU time: {per_run:.3f} s serial, {best['worker_cpu'] / 16:.3f} s in a "
        "worker with the other worker busy (best repeats; what two runs at once cost each "
        "other in caches and memory shows here). The idle-machine estimate is the serial "
        "CPU time over half the workers' CPU time plus 8 Dask round trips (16 equal runs "
        "split 8 and 8): on an idle machine these CPU-bound runs take their CPU time. It is "
        "an estimate from a loaded machine, not a measurement.", "",
        f"Resident memory of the serial process: {rss[0]:.0f} MiB after one run, "
        f"{rss[1]:.0f} MiB after the first 16 serial runs (before any cluster is started in "
        f"it): {(rss[1] - rss[0]) / 16:.2f} MiB per run, what a worker process grows by per "
        "run.", "",
        f"Goal of issue 12, speed-up >= 1.7x with 2 workers: {verdict}.", "",
        "On paper, from these numbers: 10,000 runs of 20 s on 100 workers (one uncontended "
        f"core each) are 100 runs per worker at {per_run:.3f} s (a run's CPU time, best) + "
        f"{1e3 * best['trips']:.1f} ms (a Dask round trip) = {projected:.0f} s, about "
        f"{projected / 60:.1f} min, plus the cluster's start and the FMU bytes' transfer to "
        f"the workers; serially on one core they are {serial_10k:.0f} s "
        f"({serial_10k / 3600:.1f} h). Assumptions: the workers' cores are as fast as this "
        "one; the scheduler keeps up (it handles some thousands of tasks per second, while "
        f"here 100 workers finish about {100 / (per_run + best['trips']):.0f} runs per "
        "second); results are small rows. A 120 s run costs about 6 times a 20 s one.",
    ]
    for duration, other in longer:
        lines += ["", f"### The same 16 runs, {duration:g} s each", ""] + _table(other)
    return "\n".join(lines) + "\n"


def _table(m: dict) -> list[str]:
    """A compact table and verdict for a run length other than the goal's 20 s."""
    m = {k: v for k, v in m.items() if k != "rss"}
    ratios = [a / b for a, b in zip(m["serial"], m["parallel"])]
    rows = [f"| {k + 1} | {m['serial'][k]:.2f} | {m['parallel'][k]:.2f} | {ratios[k]:.2f}x | "
            f"{m['serial_cpu'][k] / 16:.3f} | {m['worker_cpu'][k] / 16:.3f} |"
            for k in range(len(ratios))]
    return ["| repeat | serial, 16 runs (s) | 2 workers, 16 runs (s) | speed-up "
            "| CPU per run, serial (s) | CPU per run, in a worker (s) |",
            "| ---: | ---: | ---: | ---: | ---: | ---: |", *rows, "",
            f"Median speed-up {statistics.median(ratios):.2f}x; per-task overhead "
            f"{min(m['overheads']):.3f} s best."]


def _print_timings(title: str, what: str, rows) -> None:
    """A Markdown table of ``rows`` (label, wall times, CPU times): best and median wall,
    median CPU."""
    print(title)
    print(f"| {what} | wall, best (s) | wall, median (s) | CPU, median (s) |")
    print("| --- | ---: | ---: | ---: |")
    for label, walls, cpus in rows:
        print(f"| {label} | {min(walls):.3f} | {statistics.median(walls):.3f} | "
              f"{statistics.median(cpus):.3f} |")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=1, help="repeats (best and worst kept)")
    parser.add_argument("--write-doc", type=Path, metavar="MD",
                        help="replace (or append) the issue 12 section of this Markdown file")
    parser.add_argument("--nice", type=int, default=0, metavar="N",
                        help="add N to this process's niceness first (negative: a higher CPU "
                             "priority, root only; the worker processes inherit it), so that "
                             "other work on a shared machine disturbs the timings less")
    parser.add_argument("--longer", type=float, nargs="*", default=[], metavar="S",
                        help="also time the same 16 runs with these durations (s), e.g. 200: "
                             "what the speed-up is when a run costs more than the sweep's "
                             "fixed costs")
    parser.add_argument("--batch", type=int, default=None, metavar="N",
                        help="runs per Dask task in the 2-worker sweep (default: avis's rule)")
    parser.add_argument("--malloc", action="store_true",
                        help="only time the serial runs under three malloc settings (see above)")
    parser.add_argument("--unzip", action="store_true",
                        help="only time the serial runs with the FMUs reused against unzipped "
                             "for every run (see above)")
    parser.add_argument("--serial-child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.serial_child:
        _serial_child(20.0)
        return 0
    if args.nice:
        os.nice(args.nice)
    command = ".venv/bin/python benchmarks/sweep_scaling.py " + " ".join(
        sys.argv[1:] if argv is None else argv)

    def log(message: str) -> None:
        print(message, file=sys.stderr, flush=True)

    load_start = load_average()
    if args.unzip:
        found = measure_unzip(args.repeat, log)
        _print_timings(f"16 serial runs of 20 s in one process, {args.repeat} repeat(s); "
                       f"load average {load_start} at start, {load_average()} at end", "FMUs",
                       [(label, walls, cpus) for label, (walls, cpus) in found.items()])
        return 0
    if args.malloc:
        results = measure_malloc(args.repeat, log)
        _print_timings(f"16 serial runs of 20 s, one BLAS thread, {args.repeat} fresh "
                       f"process(es) per setting; load average {load_start} at start, "
                       f"{load_average()} at end", "malloc setting", results)
        return 0
    m = measure(args.repeat, log, batch=args.batch)
    longer = [(d, measure(args.repeat, log, d, args.batch)) for d in args.longer]
    section = markdown_section(m, machine_info(PACKAGES), command.strip(),
                               (load_start, load_average()),
                               os.getpriority(os.PRIO_PROCESS, 0), longer)
    print(section)
    if args.write_doc:
        update_doc(args.write_doc, section, SECTION)
        log(f"wrote the issue 12 section of {args.write_doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
