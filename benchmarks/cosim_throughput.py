#!/usr/bin/env python3
"""Co-simulation throughput of plant + controller: avis master vs libcosim vs monolithic.

Issue 3's benchmark: steps per second of plant + SISO and plant + MIMO at a 1 ms step for
60 s simulated, for

* the avis master (Jacobi, and Gauss-Seidel with the plant first);
* libcosim (libcosimpy) running the very .ssp archive that the avis harness writes;
* a monolithic discrete-time simulation of the same closed loop
  (:func:`avis.controllers.sampled_loop.closed_loop_discrete`, the exact Jacobi loop), with
  ``scipy.signal.dlsim`` and with a plain numpy loop.

The avis rows run twice: in the master's Python loop (``fast=False``; rows "avis Jacobi",
"avis Gauss-Seidel") and in its compiled loop (rows "..., compiled loop";
:mod:`avis.harness.fast_loop`, the default for FMUs in the master's process with array
inputs); the script checks that each run used the loop it was meant to.

Excitation. SSP 1.0 cannot carry an external signal, so two excitations are timed:

* *random*: band-limited random vertical base motion (the transmissibility test signal),
  an :class:`~avis.harness.system.ExternalInput` array in avis; in libcosim an override
  manipulator sets ``plant.base_z``/``base_z_dot`` from Python before every
  ``execution.step(1)`` (this is what a libcosimpy user must do, and it costs libcosim a
  Python round trip per step);
* *base step*: ``plant.base_z`` = 1 um from t0 as a parameter value in the .ssp, so
  libcosim runs the archive unaided in one ``execution.step(N)``; avis runs the same
  system. This is the like-for-like comparison for the goal (the FMUs do the same work).

What is timed: for avis, ``Master.run`` (check, instantiation, initialisation, all steps,
recording, the result object), after a 10-step warm-up run that extracts the FMUs; for
libcosim, ``execution.step`` (its initialisation and all steps) after ``from_ssp_file``;
for the monolithic loop, building the input array and the simulation. Besides the wall
time, the CPU time of the benchmark's process (``time.process_time``: the master and its
in-process FMUs, or libcosim with its threads) and of the C host (its
``CLOCK_PROCESS_CPUTIME_ID``) is kept: on a machine that other jobs load, the wall time
includes waiting for a core and the CPU time does not. Every run records
``plant.disp_M1_z``, ``plant.acc1`` and ``controller.v_A1`` at every step (libcosim through
a time-series observer), except the libcosim row marked "no observer". Each row gives the
best and the worst of ``--repeat`` runs (libcosim's figures vary much more from run to run
than the others on a small machine: its worker threads and the Python FMUs share the cores
and the GIL). As a self-check the script also prints how far libcosim and the
monolithic loop are from the avis Jacobi recordings (relative to the peak).

Native FMUs (issue 9): the same loop with the native plant and controller FMUs (generated
C, ``avis build``'s default) -- rows "native: avis Jacobi" (random and base step),
"native: avis Jacobi, compiled loop", "native: avis Gauss-Seidel, compiled loop",
"native: libcosim, same .ssp" and "native: minimal C host (Jacobi)" (the master's Jacobi
loop written in C, compiled here with ``cc -O2``: what the FMUs themselves cost, without a
Python master) -- beside the pythonfmu rows above (``--backend pythonfmu`` FMUs) in the
same run; the goal is >= 10x the pythonfmu pair's steps per second in the avis master,
judged with both pairs in the compiled loop and shown against the pythonfmu pair in the
Python loop too.
``--no-native`` skips them.

Isolation (issue 10, ``--isolation``): the same plant + controller loops with the FMUs in the
master's process and in worker processes (``avis.harness.fmu_process``: one pipe round trip
per step and FMU): both in process; the controller as a foreign FMU (a copy whose
generationTool is not avis's, so the master runs it in a worker) with the plant in process;
both in workers (``isolate="all"``); and Gauss-Seidel with the controller in a worker (no
overlap of the two FMUs' steps). Timed like the avis rows above; written to its own section
of docs/performance.md.

Usage::

    .venv/bin/python benchmarks/cosim_throughput.py                      # 60 s, prints a table
    .venv/bin/python benchmarks/cosim_throughput.py --write-doc docs/performance.md
    .venv/bin/python benchmarks/cosim_throughput.py --duration 5 --json  # quick look
    .venv/bin/python benchmarks/cosim_throughput.py --isolation --write-doc docs/performance.md
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
from _common import load_average, machine_info, markdown_table, update_doc

RECORD = ("plant.disp_M1_z", "plant.acc1", "controller.v_A1")
TOY_RECORD = ("plant.y", "controller.u")
BASE_STEP_M = 1e-6  # m, the base step of the unaided excitation
SEED = 3
PACKAGES = ("numpy", "scipy", "fmpy", "pythonfmu", "libcosimpy")
SECTION = "## Co-simulation throughput (issue 3)"
ISOLATION_SECTION = "## FMUs in worker processes (issue 10)"


@dataclass(frozen=True)
class BenchmarkConfig:
    """What to run: simulated duration [s], communication step [s], repeats, controllers."""

    duration: float = 60.0
    step: float = 1e-3
    repeat: int = 1
    controllers: tuple[str, ...] = ("siso", "mimo")
    libcosim_driven: bool = True
    native: bool = True

    @property
    def n_steps(self) -> int:
        return round(self.duration / self.step)


@dataclass
class CaseResult:
    """One timed configuration: best and worst wall time [s] over the repeats, and rates
    (from the best)."""

    controller: str
    case: str
    excitation: str
    n_steps: int
    seconds: float
    worst_seconds: float
    simulated_s: float
    cpu_seconds: float | None = None  # least CPU time of this process (or the C host) over the repeats

    @property
    def steps_per_s(self) -> float:
        return self.n_steps / self.seconds

    @property
    def worst_steps_per_s(self) -> float:
        return self.n_steps / self.worst_seconds

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.seconds

    @property
    def cpu_us_per_step(self) -> float | None:
        return None if self.cpu_seconds is None else 1e6 * self.cpu_seconds / self.n_steps


@dataclass
class Report:
    config: BenchmarkConfig
    machine: dict[str, str]
    command: str
    cases: list[CaseResult] = field(default_factory=list)
    agreement: dict[str, float] = field(default_factory=dict)  # max |diff| / peak
    startup: dict[tuple[str, str], float] = field(default_factory=dict)  # isolation rows: 10-step run [s]

    def find(self, controller: str, case: str, excitation: str | None = None) -> CaseResult | None:
        return next((c for c in self.cases if c.controller == controller and c.case == case
                     and excitation in (None, c.excitation)), None)


# ---------------------------------------------------------------------------- set-up
def build_fmus(folder: Path, controllers: Sequence[str]) -> tuple[Path, dict[str, Path], object]:
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import mimo_design, siso_design
    from avis.physics import TableModel, reference_table

    model = TableModel(reference_table())
    designs = {"siso": siso_design, "mimo": mimo_design}
    plant = build_plant_fmu(None, folder / "IsolationTable.fmu", backend="pythonfmu")
    fmus = {k: build_controller_fmu(designs[k](model), folder / f"{k}.fmu", backend="pythonfmu")
            for k in controllers}
    return plant, fmus, model


def random_system(plant: Path, controller: Path, position: np.ndarray, rate: np.ndarray):
    from avis.harness.transmissibility import closed_loop_system

    system = closed_loop_system(plant, controller)
    return system.with_signals({system.external_inputs[0].targets: np.column_stack([position, rate])})


def base_step_system(plant: Path, controller: Path):
    """Plant + controller, ``plant.base_z`` held at BASE_STEP_M by its (SSP) start value."""
    from avis.harness.system import Component, System
    from avis.harness.transmissibility import closed_loop_system

    loop = closed_loop_system(plant, controller)
    p, c = loop.components
    p = Component(p.name, p.fmu, {**p.parameters, "base_z": BASE_STEP_M})
    return System([p, c], loop.connections, (), tuple(loop.keep_start) + ("plant.base_z_dot",),
                  loop.name)


def best_of(repeat: int, run: Callable[[], object]) -> tuple[tuple[float, float, float], object]:
    """((best, worst) wall time [s], least CPU time of this process [s]) over ``repeat``
    calls of ``run``, and its last output. On a loaded machine the wall time includes
    waiting for a core; the CPU time does not."""
    times, cpu, out = [], [], None
    for _ in range(repeat):
        c, t = time.process_time(), time.perf_counter()
        out = run()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return (min(times), max(times), min(cpu)), out


# ---------------------------------------------------------------------------- runners
def time_avis(system, cfg: BenchmarkConfig, ordering: str, isolate: str = "foreign",
              fast: bool = True):
    """((best, worst, CPU) seconds, the last result) of ``Master.run``; ``fast``: the
    compiled loop (checked: the run says it ran) or the Python loop."""
    from avis.harness.master import Master

    with Master(system, isolate=isolate, fast=fast) as master:
        master.run(10 * cfg.step, cfg.step, ordering=ordering, record=list(RECORD), progress=False)
        timing, result = best_of(cfg.repeat, lambda: master.run(
            cfg.duration, cfg.step, ordering=ordering, record=list(RECORD), progress=False))
    wanted = "compiled" if fast else "python"
    if result.metadata["loop"] != wanted:
        raise RuntimeError(f"the {wanted} loop did not run: {result.metadata['loop_note']}")
    return timing, result


def foreign_copy(fmu: Path, target: Path) -> Path:
    """A copy of ``fmu`` whose generationTool is another team's, so that the master runs it in
    a worker process as it would a foreign FMU (the binary and the numbers are the same)."""
    import zipfile

    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "modelDescription.xml":
                data = re.sub(rb'generationTool="[^"]*"', b'generationTool="another team"', data,
                              count=1)
            zout.writestr(info, data)
    return target


def start_run(cfg: BenchmarkConfig, workdir: Path, command: str, log: Callable[[str], None]):
    """What both runs start with: an empty report, the FMUs, and the vertical base motion
    (position and rate, n + 1 samples)."""
    from avis.harness.transmissibility import vertical_test_motion

    report = Report(cfg, machine_info(PACKAGES), command)
    n, h = cfg.n_steps, cfg.step
    log(f"building FMUs in {workdir}")
    plant, fmus, model = build_fmus(workdir, cfg.controllers)
    motion = vertical_test_motion(n * h, h, seed=SEED)
    return report, plant, fmus, model, (motion.position[:n + 1, 2], motion.rate[:n + 1, 2])


def run_isolation(cfg: BenchmarkConfig, workdir: Path, command: str,
                  log: Callable[[str], None]) -> Report:
    """The isolation rows (see the module docstring); each compared with the recordings of
    the loop in process, which it must equal bit for bit."""
    report, plant, fmus, _model, (position, rate) = start_run(cfg, workdir, command, log)
    n, h = cfg.n_steps, cfg.step
    loops = {kind: (random_system(plant, fmus[kind], position, rate),
                    random_system(plant, foreign_copy(fmus[kind], workdir / f"{kind}_foreign.fmu"),
                                  position, rate)) for kind in cfg.controllers}
    loops["toy"] = toy_loops(workdir)
    for kind, (local, foreign) in loops.items():
        log(f"{'toy loop' if kind == 'toy' else 'plant + ' + kind.upper()}: {n} steps of "
            f"{h * 1e3:g} ms, best of {cfg.repeat}")
        reference = None
        for case, system, ordering, isolate in (
                ("in process", local, "jacobi", "none"),
                ("controller in a worker", foreign, "jacobi", "foreign"),
                ("plant and controller in workers", local, "jacobi", "all"),
                ("Gauss-Seidel, controller in a worker", foreign, "gauss-seidel", "foreign"),
                ("Gauss-Seidel, in process", local, "gauss-seidel", "none")):
            record = TOY_RECORD if kind == "toy" else RECORD
            seconds, startup, result = time_isolation_case(system, cfg, ordering, isolate, record)
            row = CaseResult(kind, case, "random", n, seconds[0], seconds[1], n * h, seconds[2])
            report.cases.append(row)
            report.startup[(kind, case)] = startup
            log(f"  {kind:4s} {case:38s} {row.steps_per_s:10,.0f} steps/s  "
                f"{marginal_us(row, startup):6.1f} us/step after a start-up of {startup:.2f} s "
                f"(best {row.seconds:.2f} s, worst {row.worst_seconds:.2f} s)")
            if ordering == "jacobi" and reference is None:
                reference = result
            elif ordering == "jacobi":
                report.agreement[f"{kind}: {case} vs in process"] = deviation(reference, result,
                                                                               record)
    return report


def time_isolation_case(system, cfg: BenchmarkConfig, ordering: str, isolate: str,
                        record: Sequence[str] = RECORD):
    """((best, worst) time of the full run, best time of a 10-step run, the last full
    result): the short run is the fixed cost of a run (check, start of the workers,
    instantiation, initialisation), the same in the long one."""
    from avis.harness.master import Master

    # the Python loop in every row: the compiled loop does not drive worker processes
    with Master(system, isolate=isolate, fast=False) as master:
        short, _ = best_of(cfg.repeat, lambda: master.run(10 * cfg.step, cfg.step, ordering=ordering,
                                                          record=list(record), progress=False))
        seconds, result = best_of(cfg.repeat, lambda: master.run(
            cfg.duration, cfg.step, ordering=ordering, record=list(record), progress=False))
    return seconds, short[0], result


def marginal_us(case: CaseResult, startup: float) -> float:
    """us per step once the run has started: (full run - 10-step run) / (N - 10)."""
    return 1e6 * (case.seconds - startup) / (case.n_steps - 10)


def toy_loops(workdir: Path):
    """The master tests' closed loop of two tiny pythonfmu FMUs (tests/fmu_toys.py: a low-pass
    plant and a gain controller, a few Python lines per step each): (in process, controller
    foreign). Their steps cost little, so the rows show the worker round trip itself."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from fmu_toys import build_toy

    from avis.harness.system import Component, Connection, System

    folder = workdir / "toys"
    plant, gain = build_toy("avis_toy_lowpass", folder), build_toy("avis_toy_gain", folder)

    def loop(controller: Path) -> System:
        return System([Component("plant", plant, {"tau": 0.004, "gain": 2.0, "y0": 1.0}),
                       Component("controller", controller, {"k": 0.8})],
                      [Connection("plant.y", "controller.y"), Connection("controller.u", "plant.u")],
                      keep_start=["controller.r"], name="toy_loop")
    return loop(gain), loop(foreign_copy(gain, folder / "gain_foreign.fmu"))


def agreement_list(report: Report) -> str:
    """The self-check: one Markdown item per signal."""
    return "\n".join(f"- {k}: {v:.1e}" for k, v in report.agreement.items())


ISOLATION_COLUMNS = ("controller", "configuration", "steps/s (best)", "steps/s (worst)",
                     "start-up (s)", "us/step after start-up", "added us/step",
                     "x real time (best)")


def isolation_table(report: Report) -> str:
    rows = []
    for c in report.cases:
        ordering = "Gauss-Seidel" if c.case.startswith("Gauss-Seidel") else "Jacobi"
        base_name = "in process" if ordering == "Jacobi" else "Gauss-Seidel, in process"
        base = report.find(c.controller, base_name)
        startup = report.startup[(c.controller, c.case)]
        per_step = marginal_us(c, startup)
        added = per_step - marginal_us(base, report.startup[(c.controller, base_name)])
        rows.append(["toy loop" if c.controller == "toy" else c.controller.upper(),
                     c.case if ordering == "Gauss-Seidel" else "Jacobi, " + c.case,
                     f"{c.steps_per_s:,.0f}", f"{c.worst_steps_per_s:,.0f}", f"{startup:.2f}",
                     f"{per_step:.1f}", f"{added:+.1f}", f"{c.real_time_factor:.1f}"])
    return markdown_table(ISOLATION_COLUMNS, rows, text_columns=2)


def isolation_section(report: Report) -> str:
    cfg, m = report.config, report.machine
    agreement = agreement_list(report)
    return f"""{ISOLATION_SECTION}

The plant FMU + controller FMU loops of the section above (random base motion, communication
step {cfg.step * 1e3:g} ms, {cfg.duration:g} s simulated, {cfg.n_steps} steps; best and worst of
{cfg.repeat} runs per row) with the FMUs in the master's process and in worker processes
(docs/master.md, "Foreign FMUs in worker processes"), every row in the master's Python loop (the
compiled loop does not drive worker processes). "Controller in a worker": a copy of the avis controller FMU
with another generationTool, which the master runs in a worker as it would another team's
FMU. "Start-up": the best time of a 10-step run (check, start of the worker processes,
instantiation, initialisation), which every run pays once; "us/step after start-up":
(full run - 10-step run) / (N - 10); "added us/step": that against the in-process row of the
same ordering. Steps/s and real-time factor are over the whole run, start-up included. Written by
`benchmarks/cosim_throughput.py --isolation` (its docstring says what is timed).

Command: `{report.command}`

Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, {m['os']}; Python {m['python']}, numpy
{m['numpy']}, fmpy {m['fmpy']}, pythonfmu {m['pythonfmu']}; {m['date']}; 1-minute load
average {m['load_average']}.

{isolation_table(report)}

In a Jacobi step the master sends the worker its request before it steps the FMUs in its
own process and collects the reply after, so a worker's round trip can overlap the plant's
step when a CPU is free; in Gauss-Seidel the controller waits for the plant and nothing
overlaps. Compare the two orderings' worker rows, and the best and worst columns, with the
load average above: on a machine busy with other jobs the figures move by tens of us per
step from run to run.

Self-check, largest difference from the in-process recordings relative to each signal's peak
(the worker runs the same binary on the same values, so 0 is expected):

{agreement}
"""


def time_libcosim(ssp_path: Path, cfg: BenchmarkConfig, *, observe: bool, drive=None):
    """((best, worst) time of ``execution.step`` over fresh executions of ``ssp_path``),
    recordings."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    n = cfg.n_steps
    times, cpu, series = [], [], {}
    for _ in range(cfg.repeat):
        execution = CosimExecution.from_ssp_file(str(ssp_path))
        index = {s.name.decode(): s.index for s in execution.slave_infos()}
        refs = {c: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
                for c, i in index.items()}
        observer = CosimObserver.create_time_series(buffer_size=n + 10) if observe else None
        if observe:
            assert execution.add_observer(observer)
            for name in RECORD:
                c, v = name.split(".", 1)
                observer.start_time_series(index[c], refs[c][v], CosimVariableType.REAL)
        if drive is None:
            c, t = time.process_time(), time.perf_counter()
            assert execution.step(n)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        else:
            manipulator = CosimManipulator.create_override()
            assert execution.add_manipulator(manipulator)
            slave, vrs = index["plant"], [refs["plant"]["base_z"], refs["plant"]["base_z_dot"]]
            rows = drive[:n].tolist()
            c, t = time.process_time(), time.perf_counter()
            for row in rows:
                manipulator.slave_real_values(slave, vrs, row)
                execution.step(1)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
            if execution.status().current_time != round(n * cfg.step * 1e9):
                raise RuntimeError("libcosim did not reach the stop time")
        if observe:
            for name in RECORD:
                c, v = name.split(".", 1)
                # libcosimpy 0.0.6 drops a sample when step 0 is included: read it apart.
                _, _, first = observer.time_series_real_samples(index[c], refs[c][v], 0, 2)
                _, _, rest = observer.time_series_real_samples(index[c], refs[c][v], 1, n)
                series[name] = np.array([first[0], *rest])
    return (min(times), max(times), min(cpu)), series


def monolithic_matrices(model, controller: str, h: float):
    """(F, G, rows of H for RECORD) of the exact discrete Jacobi loop."""
    from avis.controllers.design import mimo_design, siso_design
    from avis.controllers.sampled_loop import closed_loop_discrete

    design = {"siso": siso_design, "mimo": mimo_design}[controller](model)
    loop = closed_loop_discrete(model, design, h, "jacobi")
    rows = [loop.output_labels.index(n) for n in ("M1_z", "acc1", "v_A1")]
    return loop.A, loop.B, loop.C[rows]


def base_inputs(position: np.ndarray, rate: np.ndarray) -> np.ndarray:
    u = np.zeros((position.size, 12))
    u[:, 2], u[:, 8] = position, rate  # base_z, base_z_dot
    return u


def simulate_dlsim(F, G, Hr, h, position, rate) -> np.ndarray:
    from scipy.signal import dlsim

    _, y, _ = dlsim((F, G, Hr, np.zeros((Hr.shape[0], 12)), h), base_inputs(position, rate))
    return y


def simulate_numpy(F, G, Hr, position, rate) -> np.ndarray:
    gu = base_inputs(position, rate) @ G.T  # one matmul for every step's input term
    z = np.zeros((position.size, F.shape[0]))
    x = z[0]
    for k in range(position.size - 1):
        x = F @ x + gu[k]
        z[k + 1] = x
    return z @ Hr.T


def deviation(reference: dict[str, np.ndarray], other: dict[str, np.ndarray],
              names: Sequence[str] = RECORD) -> float:
    """Largest |difference| over ``names``, each relative to the reference signal's peak."""
    return max(float(np.max(np.abs(other[n] - reference[n])) / np.max(np.abs(reference[n])))
               for n in names)


# ---------------------------------------------------------------------------- the run
def run_benchmark(cfg: BenchmarkConfig, workdir: Path, command: str,
                  log: Callable[[str], None]) -> Report:
    from avis.harness.ssp import write_ssp

    report, plant, fmus, model, (position, rate) = start_run(cfg, workdir, command, log)
    n, h = cfg.n_steps, cfg.step

    def record(controller, case, excitation, timing):
        best, worst, cpu = timing
        result = CaseResult(controller, case, excitation, n, best, worst, n * h, cpu)
        report.cases.append(result)
        log(f"  {controller:4s} {case:44s} {result.steps_per_s:10,.0f} steps/s  "
            f"{result.real_time_factor:7.1f}x real time  (best {result.seconds:.2f} s, "
            f"worst {result.worst_seconds:.2f} s, CPU {result.cpu_seconds:.2f} s)")

    pythonfmu_random: dict[str, object] = {}
    for kind in cfg.controllers:
        log(f"plant + {kind.upper()}: {n} steps of {h * 1e3:g} ms, best of {cfg.repeat}")
        rand = random_system(plant, fmus[kind], position, rate)
        step_sys = base_step_system(plant, fmus[kind])
        ssp_random = write_ssp(rand, workdir / f"plant_{kind}.ssp", stop_time=n * h, step=h)
        ssp_step = write_ssp(step_sys, workdir / f"plant_{kind}_step.ssp", stop_time=n * h, step=h)

        seconds, ours_random = time_avis(rand, cfg, "jacobi", fast=False)
        record(kind, "avis Jacobi", "random", seconds)
        pythonfmu_random[kind] = ours_random
        seconds, compiled = time_avis(rand, cfg, "jacobi")
        record(kind, COMPILED_JACOBI, "random", seconds)
        report.agreement[f"{kind}: avis Jacobi, compiled loop vs Python loop, random"] = \
            deviation(ours_random, compiled)
        seconds, _ = time_avis(rand, cfg, "gauss-seidel", fast=False)
        record(kind, "avis Gauss-Seidel", "random", seconds)
        seconds, _ = time_avis(rand, cfg, "gauss-seidel")
        record(kind, "avis Gauss-Seidel, compiled loop", "random", seconds)
        seconds, ours_step = time_avis(step_sys, cfg, "jacobi", fast=False)
        record(kind, "avis Jacobi", "base step", seconds)
        seconds, _ = time_avis(step_sys, cfg, "jacobi")
        record(kind, COMPILED_JACOBI, "base step", seconds)

        seconds, theirs = time_libcosim(ssp_step, cfg, observe=True)
        record(kind, "libcosim, same .ssp", "base step", seconds)
        report.agreement[f"{kind}: libcosim vs avis Jacobi, base step"] = deviation(ours_step, theirs)
        seconds, _ = time_libcosim(ssp_step, cfg, observe=False)
        record(kind, "libcosim, same .ssp, no observer", "base step", seconds)
        if cfg.libcosim_driven:
            drive = np.column_stack([position, rate])
            seconds, theirs = time_libcosim(ssp_random, cfg, observe=True, drive=drive)
            record(kind, "libcosim, driven from Python", "random", seconds)
            report.agreement[f"{kind}: libcosim vs avis Jacobi, random"] = deviation(ours_random, theirs)

        F, G, Hr = monolithic_matrices(model, kind, h)
        for case, simulate in (("monolithic scipy dlsim", lambda p, r: simulate_dlsim(F, G, Hr, h, p, r)),
                               ("monolithic numpy loop", lambda p, r: simulate_numpy(F, G, Hr, p, r))):
            seconds, y = best_of(cfg.repeat, lambda: simulate(position, rate))
            record(kind, case, "random", seconds)
            report.agreement[f"{kind}: {case} vs avis Jacobi, random"] = deviation(
                ours_random, dict(zip(RECORD, y.T)))  # its cost does not depend on the input
    if cfg.native:
        run_native_rows(cfg, workdir, report, record, position, rate, pythonfmu_random, log)
    return report


# ---------------------------------------------------------------------------- native FMUs (issue 9)
NATIVE_JACOBI = "native: avis Jacobi"
COMPILED_JACOBI = "avis Jacobi, compiled loop"
NATIVE_COMPILED = "native: avis Jacobi, compiled loop"


def build_native_fmus(folder: Path, controllers: Sequence[str]) -> tuple[Path, dict[str, Path]]:
    """The native plant and controller FMUs (linux binaries only: the timing needs no more)."""
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import mimo_design, siso_design
    from avis.physics import TableModel, reference_table

    model = TableModel(reference_table())
    designs = {"siso": siso_design, "mimo": mimo_design}
    plant = build_plant_fmu(None, folder / "native_IsolationTable.fmu", cross=False)
    return plant, {k: build_controller_fmu(designs[k](model), folder / f"native_{k}.fmu",
                                           cross=False) for k in controllers}


def run_native_rows(cfg: BenchmarkConfig, workdir: Path, report: Report, record, position,
                    rate, pythonfmu_random: dict, log: Callable[[str], None]) -> None:
    """The native pair: avis master with its Python loop and its compiled loop (random,
    base step), libcosim on the same .ssp and a minimal C host, with the deviation from the
    pythonfmu pair's recordings (the same loop)."""
    from avis.harness.ssp import write_ssp

    n, h = cfg.n_steps, cfg.step
    plant, fmus = build_native_fmus(workdir, cfg.controllers)
    for kind in cfg.controllers:
        log(f"native plant + native {kind.upper()}: {n} steps of {h * 1e3:g} ms, best of "
            f"{cfg.repeat}")
        rand = random_system(plant, fmus[kind], position, rate)
        step_sys = base_step_system(plant, fmus[kind])
        ssp_step = write_ssp(step_sys, workdir / f"native_{kind}_step.ssp", stop_time=n * h,
                             step=h)
        seconds, ours = time_avis(rand, cfg, "jacobi", fast=False)
        record(kind, NATIVE_JACOBI, "random", seconds)
        if kind in pythonfmu_random:
            report.agreement[f"{kind}: native vs pythonfmu pair, avis Jacobi, random"] = \
                deviation(pythonfmu_random[kind], ours)
        seconds, compiled = time_avis(rand, cfg, "jacobi")
        record(kind, NATIVE_COMPILED, "random", seconds)
        report.agreement[f"{kind}: native, compiled loop vs Python loop, random"] = \
            deviation(ours, compiled)
        seconds, _ = time_avis(rand, cfg, "gauss-seidel")
        record(kind, "native: avis Gauss-Seidel, compiled loop", "random", seconds)
        seconds, ours_step = time_avis(step_sys, cfg, "jacobi", fast=False)
        record(kind, NATIVE_JACOBI, "base step", seconds)
        seconds, _ = time_avis(step_sys, cfg, "jacobi")
        record(kind, NATIVE_COMPILED, "base step", seconds)
        seconds, theirs = time_libcosim(ssp_step, cfg, observe=True)
        record(kind, "native: libcosim, same .ssp", "base step", seconds)
        report.agreement[f"{kind}: native libcosim vs native avis Jacobi, base step"] = \
            deviation(ours_step, theirs)
        if shutil.which("cc"):
            seconds, theirs = time_c_host(plant, fmus[kind], cfg, workdir / f"c_host_{kind}")
            record(kind, "native: minimal C host (Jacobi)", "base step", seconds)
            report.agreement[f"{kind}: native minimal C host vs native avis Jacobi, base step"] = \
                deviation(ours_step, theirs)


_C_HOST = r"""
/* The plant + controller Jacobi loop of the avis master, in C: what the native FMUs cost
 * in a compiled host. Generated by benchmarks/cosim_throughput.py. */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                   fmi2String m, ...) {
    (void)e; (void)c;
    if (s > fmi2Warning) fprintf(stderr, "%s: %s\n", n, m);
}

typedef struct {
    fmi2Component c;
    fmi2SetRealTYPE *set; fmi2GetRealTYPE *get; fmi2DoStepTYPE *step;
} fmu;

static fmu load(const char *lib, const char *guid, const char *name) {
    void *h = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!h) { fprintf(stderr, "%s\n", dlerror()); exit(2); }
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)dlsym(h, "fmi2Instantiate");
    static fmi2CallbackFunctions cb = {logger, NULL, NULL, NULL, NULL};
    fmu f;
    f.c = inst(name, fmi2CoSimulation, guid, "", &cb, fmi2False, fmi2False);
    if (!f.c) exit(3);
    f.set = (fmi2SetRealTYPE *)dlsym(h, "fmi2SetReal");
    f.get = (fmi2GetRealTYPE *)dlsym(h, "fmi2GetReal");
    f.step = (fmi2DoStepTYPE *)dlsym(h, "fmi2DoStep");
    ((fmi2SetupExperimentTYPE *)dlsym(h, "fmi2SetupExperiment"))(f.c, 0, 0, 0.0, 0, 0);
    ((fmi2EnterInitializationModeTYPE *)dlsym(h, "fmi2EnterInitializationMode"))(f.c);

    return f;
}

int main(int argc, char **argv) {
    if (argc != 8) return 1;
    const int n = atoi(argv[5]);
    const double h = atof(argv[6]);
    fmu p = load(argv[1], argv[2], "plant"), c = load(argv[3], argv[4], "controller");
    const unsigned acc[8] = {ACC}, vin[8] = {VIN}, cin[8] = {CIN}, cout[8] = {COUT};
    const unsigned base = BASE, rec_p[2] = {REC_P}, rec_c[1] = {REC_C};
    const double step = BASE_STEP;
    p.set(p.c, &base, 1, &step);
    void *hp = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL), *hc = dlopen(argv[3], RTLD_NOW | RTLD_LOCAL);
    ((fmi2ExitInitializationModeTYPE *)dlsym(hp, "fmi2ExitInitializationMode"))(p.c);
    ((fmi2ExitInitializationModeTYPE *)dlsym(hc, "fmi2ExitInitializationMode"))(c.c);
    double *out = malloc(sizeof(double) * 3 * (size_t)(n + 1)), a[8], v[8];
    struct timespec t0, t1, c0, c1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c0);
    for (int k = 0; k <= n; k++) {
        p.get(p.c, acc, 8, a);          /* Jacobi: every output at t_k, then every step */
        c.get(c.c, cout, 8, v);
        p.get(p.c, rec_p, 2, &out[3 * k]);
        out[3 * k + 2] = v[REC_C_INDEX];
        (void)rec_c;
        if (k == n) break;
        c.set(c.c, cin, 8, a);
        p.set(p.c, vin, 8, v);
        if (p.step(p.c, k * h, h, fmi2True) > fmi2Warning || c.step(c.c, k * h, h, fmi2True) > fmi2Warning)
            return 4;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c1);
    printf("%.9f %.9f\n", (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec),
           (c1.tv_sec - c0.tv_sec) + 1e-9 * (c1.tv_nsec - c0.tv_nsec));
    FILE *f = fopen(argv[7], "wb");
    fwrite(out, sizeof(double), 3 * (size_t)(n + 1), f);
    fclose(f);
    return 0;
}
"""


def time_c_host(plant: Path, controller: Path, cfg: BenchmarkConfig, folder: Path):
    """((best, worst, CPU) loop time [s], recordings) of the native pair in a minimal C host:
    the master's Jacobi loop (read every output at t_k, set, step) with the base held at
    BASE_STEP_M, compiled with ``cc -O2``; recordings as RECORD."""
    from fmpy import extract, read_model_description

    folder.mkdir(parents=True, exist_ok=True)
    mds, dirs = [], []
    for fmu in (plant, controller):
        mds.append(read_model_description(str(fmu)))
        dirs.append(Path(extract(str(fmu), str(folder / fmu.stem))))
    pv = {v.name: v.valueReference for v in mds[0].modelVariables}
    cv = {v.name: v.valueReference for v in mds[1].modelVariables}
    acts = [f"A{i}" for i in range(1, 9)]
    accs = [f"acc{i}" for i in range(1, 9)]
    source = _C_HOST
    for key, values in (("ACC", [pv[a] for a in accs]), ("VIN", [pv[f"v_{a}"] for a in acts]),
                        ("CIN", [cv[a] for a in accs]), ("COUT", [cv[f"v_{a}"] for a in acts]),
                        ("REC_P", [pv["disp_M1_z"], pv["acc1"]]), ("REC_C", [cv["v_A1"]])):
        source = source.replace("{" + key + "}", "{" + ", ".join(map(str, values)) + "}")
    source = (source.replace("BASE_STEP;", f"{BASE_STEP_M!r};").replace("BASE,", f"{pv['base_z']},")
              .replace("REC_C_INDEX", "0"))
    (folder / "host.c").write_text(source)
    exe = folder / "host"
    headers = dirs[0] / "sources"
    subprocess.run(["cc", "-O2", "-I", str(headers), "-o", str(exe), str(folder / "host.c"),
                    "-ldl"], check=True)
    libs = [d / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
            for d, md in zip(dirs, mds)]
    times, cpu = [], []
    for _ in range(cfg.repeat):
        run = subprocess.run([str(exe), str(libs[0]), mds[0].guid, str(libs[1]), mds[1].guid,
                              str(cfg.n_steps), repr(cfg.step), str(folder / "out.bin")],
                             capture_output=True, text=True, check=True)
        wall, used = map(float, run.stdout.split())
        times.append(wall)
        cpu.append(used)
    data = np.fromfile(folder / "out.bin").reshape(-1, 3)
    return (min(times), max(times), min(cpu)), dict(zip(RECORD, data.T))


def native_goals(report: Report) -> list[str]:
    """Issue 9's goal: the native pair >= 10x the pythonfmu pair in the avis master (1 ms,
    random base motion, best times), judged like for like (both in the master's compiled
    loop, its default) and shown against the pythonfmu pair in the Python loop (the loop of
    the issue's baseline); with the CPU-time ratios, which a loaded machine distorts less."""
    lines = []
    for kind in report.config.controllers:
        native = report.find(kind, NATIVE_COMPILED, "random")
        native_python = report.find(kind, NATIVE_JACOBI, "random")
        theirs = report.find(kind, COMPILED_JACOBI, "random")
        theirs_python = report.find(kind, "avis Jacobi", "random")
        if native is None or theirs is None or theirs_python is None:
            continue
        ratio = native.steps_per_s / theirs.steps_per_s
        ratio_python = native.steps_per_s / theirs_python.steps_per_s
        cpu = theirs.cpu_seconds / native.cpu_seconds
        cpu_python = theirs_python.cpu_seconds / native.cpu_seconds
        host = report.find(kind, "native: minimal C host (Jacobi)")
        lines.append(
            f"- native plant + native {kind.upper()} in the avis master, compiled loop: "
            f"{native.steps_per_s:,.0f} steps/s = {ratio:.1f}x the pythonfmu pair in the same "
            f"loop ({theirs.steps_per_s:,.0f} steps/s; goal >= 10x "
            f"{'met' if ratio >= 10 else 'NOT met'}) and {ratio_python:.1f}x the pythonfmu pair "
            f"in the Python loop ({theirs_python.steps_per_s:,.0f} steps/s). CPU time per step "
            f"{native.cpu_us_per_step:.2f} us against {theirs.cpu_us_per_step:.1f} and "
            f"{theirs_python.cpu_us_per_step:.1f} us: {cpu:.1f}x and {cpu_python:.1f}x "
            "(an estimate of the idle-machine ratios).")
        if native_python is not None:
            lines.append(
                f"  The native pair's own speed-up from the compiled loop: "
                f"{native.steps_per_s / native_python.steps_per_s:.1f}x "
                f"({native_python.steps_per_s:,.0f} steps/s in the Python loop)"
                + (f"; the minimal C host: {host.steps_per_s:,.0f} steps/s"
                   if host is not None else "") + ".")
    return lines


# ---------------------------------------------------------------------------- reporting
def goals(report: Report) -> list[str]:
    """The issue's two goals per controller and avis loop, from the best times. The 3x goal
    is judged like for like (both record the same signals every step) and, separately,
    against libcosim recording nothing (its most favourable figure)."""
    def verdict(ok: bool) -> str:
        return "met" if ok else "NOT met"

    lines = []
    for kind in report.config.controllers:
        theirs = report.find(kind, "libcosim, same .ssp")
        bare = report.find(kind, "libcosim, same .ssp, no observer")
        for case, label in (("avis Jacobi", "Python loop"), (COMPILED_JACOBI, "compiled loop")):
            ours = report.find(kind, case, "random")
            ours_step = report.find(kind, case, "base step")
            if ours is None or ours_step is None or theirs is None or bare is None:
                continue
            ratio, ratio_bare = ours_step.steps_per_s / theirs.steps_per_s, ours_step.steps_per_s / bare.steps_per_s
            lines.append(
                f"- plant + {kind.upper()}, {label}: avis Jacobi / libcosim on the same .ssp = "
                f"{ratio:.1f}x like for like (goal >= 3x {verdict(ratio >= 3)}), {ratio_bare:.1f}x "
                f"against libcosim recording nothing ({verdict(ratio_bare >= 3)}); real-time "
                f"factor {ours.real_time_factor:.1f}x under random base motion (goal >= 10x "
                f"{verdict(ours.real_time_factor >= 10)}).")
    return lines


THROUGHPUT_COLUMNS = ("controller", "configuration", "excitation", "steps/s (best)",
                      "steps/s (worst)", "us/step (best)", "CPU us/step", "x real time (best)")


def table(report: Report) -> str:
    rows = [[c.controller.upper(), c.case, c.excitation, f"{c.steps_per_s:,.0f}",
             f"{c.worst_steps_per_s:,.0f}", f"{1e6 / c.steps_per_s:.2f}",
             "" if c.cpu_us_per_step is None else f"{c.cpu_us_per_step:.2f}",
             f"{c.real_time_factor:.1f}"] for c in report.cases]
    return markdown_table(THROUGHPUT_COLUMNS, rows, text_columns=3)


def markdown_section(report: Report) -> str:
    cfg, m = report.config, report.machine
    agreement = agreement_list(report)
    return f"""{SECTION}

Plant FMU + controller FMU (SISO and MIMO designs of the reference table), communication
step {cfg.step * 1e3:g} ms, {cfg.duration:g} s simulated ({cfg.n_steps} steps), best and worst of
{cfg.repeat} runs per row;
written by `benchmarks/cosim_throughput.py` (its docstring says exactly what is timed).

Command: `{report.command}`

Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, {m['os']}; Python {m['python']}, numpy
{m['numpy']}, scipy {m['scipy']}, fmpy {m['fmpy']}, pythonfmu {m['pythonfmu']}, libcosimpy
{m['libcosimpy']}; {m['date']}; 1-minute load average {m['load_average']}.

{table(report)}

Loops: rows "avis ..." without "compiled loop" run the master's Python loop (`fast=False`);
rows "..., compiled loop" run the same steps in C (`avis.harness.fast_loop`, the master's
default when every FMU is in its process and every external input is an array; the same
calls and the same results bit for bit, see the self-check). Every avis row times a whole
`Master.run` (check, instantiation, initialisation, steps, recording, the result object),
so its fixed cost of a few ms weighs on the fastest rows. "CPU us/step": the least CPU time
of the benchmark's process over the repeats (for the C host, of the host process; for
libcosim, all its threads), which excludes the time spent waiting for a core on a loaded
machine.

Excitation *random*: band-limited random vertical base motion (1 um rms, seed {SEED}), an
external input in avis, set by an override manipulator before every `execution.step(1)` in
libcosim. *Base step*: `plant.base_z` = 1 um from t0 as a parameter value inside the .ssp,
so libcosim runs the archive unaided (`execution.step({cfg.n_steps})`); this is the like-for-like
comparison. All runs record `plant.disp_M1_z`, `plant.acc1`, `controller.v_A1` every step
except "no observer". Monolithic: `closed_loop_discrete(model, design, h, "jacobi")`, the
exact discrete loop the master runs, simulated with `scipy.signal.dlsim` and with a numpy
loop `z = F z + (G u)_k`.

Goals of issue 3 (from the best times; avis Jacobi with the base step, the same work as
libcosim's unaided run, against libcosim on the same .ssp; for each avis loop):

{chr(10).join(goals(report))}

Rows "native: ..." run the native FMUs (generated C, `avis build`'s default); the other
avis and libcosim rows the pythonfmu FMUs (`--backend pythonfmu`). "native: minimal C
host (Jacobi)" is the master's Jacobi loop (read every output at t_k, set the inputs, step
both FMUs) written in C and compiled by the script: the cost of the native FMUs
themselves, with no Python in the loop (its recordings equal the avis master's, see the
self-check). Goal of issue 9 (best times, random base motion; the machine's load, given
above, stretches every wall time, so the CPU-time ratios are given too, as an estimate):

{chr(10).join(native_goals(report)) or "- (native rows not run)"}

Self-check, largest difference from the avis Jacobi recordings (Python loop) relative to
each signal's peak (the runs compute the same loop; compiled against Python loop must be 0):

{agreement}
"""


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated time [s]")
    parser.add_argument("--step", type=float, default=1e-3, help="communication step [s]")
    parser.add_argument("--repeat", type=int, default=1, help="runs per case, best is kept")
    parser.add_argument("--controllers", nargs="+", choices=("siso", "mimo"), default=["siso", "mimo"])
    parser.add_argument("--no-libcosim-driven", action="store_true",
                        help="skip libcosim driven step by step from Python (the slowest case)")
    parser.add_argument("--no-native", action="store_true",
                        help="skip the native FMU rows (issue 9)")
    parser.add_argument("--workdir", type=Path, help="where FMUs and .ssp go (default: temporary)")
    parser.add_argument("--write-doc", type=Path, metavar="MD",
                        help="replace the issue 3 section of this Markdown file")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument("--isolation", action="store_true",
                        help="only the in-process against worker-process rows (issue 10), "
                             "written to their own section")
    args = parser.parse_args(argv)
    if args.repeat < 1 or args.duration <= 0 or args.step <= 0:
        parser.error("--repeat, --duration and --step must be positive")
    cfg = BenchmarkConfig(args.duration, args.step, args.repeat, tuple(args.controllers),
                          not args.no_libcosim_driven, not args.no_native)
    argv_used = sys.argv[1:] if argv is None else list(argv)
    command = " ".join([".venv/bin/python", "benchmarks/cosim_throughput.py",
                        *map(shlex.quote, argv_used)])

    def log(message: str) -> None:
        print(message, file=sys.stderr if args.json else sys.stdout, flush=True)

    with tempfile.TemporaryDirectory(prefix="avis_bench_") as tmp:
        workdir = args.workdir or Path(tmp)
        workdir.mkdir(parents=True, exist_ok=True)
        report = (run_isolation if args.isolation else run_benchmark)(cfg, workdir, command, log)
    report.machine["load_average"] += f" at start, {load_average()} at end"
    if args.json:
        print(json.dumps({"config": asdict(cfg), "machine": report.machine, "command": command,
                          "cases": [{**asdict(c), "steps_per_s": c.steps_per_s,
                                     "worst_steps_per_s": c.worst_steps_per_s,
                                     "real_time_factor": c.real_time_factor} for c in report.cases],
                          "agreement": report.agreement}, indent=2))
    elif args.isolation:
        print()
        print(isolation_table(report))
    else:
        print()
        print(table(report))
        print()
        print("\n".join(goals(report)))
        print("\n".join(native_goals(report)))
    if args.write_doc and args.isolation:
        update_doc(args.write_doc, isolation_section(report), ISOLATION_SECTION)
        log(f"wrote the issue 10 section of {args.write_doc}")
    elif args.write_doc:
        update_doc(args.write_doc, markdown_section(report), SECTION)
        log(f"wrote the issue 3 section of {args.write_doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
