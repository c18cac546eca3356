"""The master's compiled loop (avis.harness.fast_loop) against its Python loop.

Ground truth is the Python loop of avis.harness.master (itself pinned by test_master.py's
hand-derived sequences and test_reference_fmus.py's fmusim runs): the compiled loop makes
the same FMI calls with the same values, so every recorded value, time and metadata entry
(but the loop's own entries) must be equal bit for bit, and so must errors (message,
time, partial result). Each comparison first asserts that the compiled loop did run
(``metadata["loop"]``), so it cannot pass by running Python twice. Where the expected
values are known independently (the Reference FMU Feedthrough returns its inputs one step
later, converted to each FMI type) they are checked too.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from avis.harness import fast_loop
from avis.harness.master import DivergenceError, DivergenceRule, FmuStatusError, Master, run
from avis.harness.system import Component, Connection, ExternalInput, System
from avis.harness.transmissibility import closed_loop_system, vertical_test_motion

from fmu_toys import build_all_toys, probe_loop
from test_master import RECORD as TOY_RECORD
from test_master import closed_loop
from support import default_sigint
from test_reference_fmus import (SHARED, keep_all_inputs, reference_fmu,
                                 stair_feedthrough_system)

H = 1e-3
KINDS = ("passive", "siso", "mimo", "lti")
LOOP_KEYS = ("loop", "loop_note", "created_utc")
needs_reference_fmus = pytest.mark.skipif(SHARED is None, reason="../shared/reference-fmus not found")


# ---------------------------------------------------------------------------- helpers
def identical(a, b, *, ignore=()) -> None:
    """Two RunResults are equal bit for bit (times, every signal, metadata but the loop's
    entries and ``ignore``)."""
    assert a.names == b.names
    assert a.time.tobytes() == b.time.tobytes()
    for name in a.names:
        assert a[name].tobytes() == b[name].tobytes(), name
    skip = set(LOOP_KEYS) | set(ignore)
    strip = lambda m: {k: v for k, v in m.items() if k not in skip}  # noqa: E731
    assert strip(a.metadata) == strip(b.metadata)


def both_loops(system, stop, step, **options):
    """(compiled, python) results of the same run; the compiled loop must have run."""
    compiled = run(system, stop, step, **options)
    python = run(system, stop, step, fast=False, **options)
    assert compiled.metadata["loop"] == "compiled", compiled.metadata["loop_note"]
    assert python.metadata["loop"] == "python"
    return compiled, python


def both_errors(error_type, system, stop, step, **options):
    """(compiled, python) errors of the same failing run."""
    errors = []
    for fast in (True, False):
        with pytest.raises(error_type) as caught:
            run(system, stop, step, fast=fast, **options)
        errors.append(caught.value)
    assert errors[0].result.metadata["loop"] == "compiled"
    assert errors[1].result.metadata["loop"] == "python"
    return errors


@pytest.fixture(scope="module")
def toys(tmp_path_factory):
    return build_all_toys(tmp_path_factory.mktemp("toy_fmus"))


@pytest.fixture(scope="module")
def natives(tmp_path_factory):
    """Native plant and controllers (every kind), FMI 2 and FMI 3, linux binaries only."""
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import mimo_design, passive_design, siso_design
    from avis.physics import TableModel, reference_table

    folder = tmp_path_factory.mktemp("native")
    model = TableModel(reference_table())
    rng = np.random.default_rng(4)
    law = folder / "law.npz"  # a stable 4-state LTI law with feedthrough
    np.savez(law, A=-np.diag([30.0, 60.0, 90.0, 150.0]) + 5.0 * rng.normal(size=(4, 4)),
             B=rng.normal(size=(4, 8)), C=rng.normal(size=(8, 4)), D=0.01 * rng.normal(size=(8, 8)))
    sources = {"passive": passive_design(model), "siso": siso_design(model),
               "mimo": mimo_design(model), "lti": law}
    fmus = {("plant", v): build_plant_fmu(None, folder / f"plant_{v}.fmu", fmi_version=v, cross=False)
            for v in (2, 3)}
    fmus.update({(kind, v): build_controller_fmu(src, folder / f"{kind}_{v}.fmu", fmi_version=v,
                                                 cross=False)
                 for kind, src in sources.items() for v in (2, 3)})
    return fmus


def base_motion(duration: float) -> np.ndarray:
    motion = vertical_test_motion(duration, H, seed=5)
    return np.column_stack([motion.position[:, 2], motion.rate[:, 2]])


LOOP_RECORD = ["plant.disp_M1_z", "plant.acc1", "plant.acc3", "controller.v_A1",
               "controller.v_A3", "plant.base_z", "plant.v_A1"]  # the last two are inputs


# ---------------------------------------------------------------------------- native loops
@pytest.mark.parametrize("ordering", ["jacobi", "gauss-seidel"])
@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("kind", KINDS)
def test_native_plant_and_controller_equal_the_python_loop(natives, kind, version, ordering):
    """Random base motion, signals recorded every 3rd step, a clipped last step
    (0.9995 s at 1 ms: 999 steps of 1 ms and one of 0.5 ms)."""
    system = closed_loop_system(natives[("plant", version)], natives[(kind, version)])
    system = system.with_signals({system.external_inputs[0].targets: base_motion(1.0)})
    compiled, python = both_loops(system, 0.9995, H, ordering=ordering, record=LOOP_RECORD,
                                  output_interval=3 * H, progress=False)
    identical(compiled, python)
    assert compiled.completed and compiled.time[-1] == 0.9995 and len(compiled) == 335
    assert np.max(np.abs(compiled["plant.disp_M1_z"])) > 1e-8  # the loop did move
    if kind != "passive":
        assert np.max(np.abs(compiled["controller.v_A1"])) > 0.0
    # an input's row holds the value applied over the step: here the controller's output at t_k
    np.testing.assert_array_equal(compiled["plant.v_A1"], compiled["controller.v_A1"])


@pytest.fixture(scope="module")
def pythonfmu_pair(tmp_path_factory):
    """The plant and the SISO controller as pythonfmu FMUs (``--backend pythonfmu``)."""
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import siso_design
    from avis.physics import TableModel, reference_table

    folder = tmp_path_factory.mktemp("pythonfmu_pair")
    return (build_plant_fmu(None, folder / "plant.fmu", backend="pythonfmu"),
            build_controller_fmu(siso_design(TableModel(reference_table())), folder / "siso.fmu",
                                 backend="pythonfmu"))


@pytest.mark.slow
def test_pythonfmu_plant_and_controller_equal_the_python_loop(pythonfmu_pair):
    """pythonfmu FMUs are ordinary FMI libraries to the compiled loop (their Python runs
    inside their own fmi2DoStep)."""
    system = closed_loop_system(*pythonfmu_pair)
    system = system.with_signals({system.external_inputs[0].targets: base_motion(0.5)})
    for ordering in ("jacobi", "gauss-seidel"):
        compiled, python = both_loops(system, 0.5, H, ordering=ordering, record=LOOP_RECORD,
                                      output_interval=2 * H, progress=False)
        identical(compiled, python)
        assert np.max(np.abs(compiled["controller.v_A1"])) > 0.0


def test_toy_loop_both_orderings_and_call_counts(toys):
    for ordering in ("jacobi", "gauss-seidel"):
        identical(*both_loops(closed_loop(toys), 0.2, H, record=TOY_RECORD, ordering=ordering))
    # one batched get and one set per FMU and step, counted inside the probe FMU
    system = probe_loop(toys)
    compiled, python = both_loops(system, 50 * H, H, record=["probe.get_calls", "probe.set_calls",
                                                             "probe.steps", "plant.y"])
    identical(compiled, python)
    np.testing.assert_array_equal(compiled["probe.get_calls"][1:], 1.0)
    np.testing.assert_array_equal(compiled["probe.set_calls"][1:], 1.0)
    np.testing.assert_array_equal(compiled["probe.steps"], np.arange(51))  # an Integer output


# ---------------------------------------------------------------------------- FMI types
@needs_reference_fmus
@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
def test_every_exchanged_type_goes_through_unchanged(version):
    """Reference FMU Feedthrough (in process) with every numeric and Boolean input driven:
    each output is its input of the step before, converted to the variable's type (Float32
    rounds; integers up to 2**53 are exact), and both loops agree."""
    fmu = reference_fmu(version, "Feedthrough")
    n = 40
    k = np.arange(n + 1)
    wave = np.sin(0.37 * k) * 3.0 + 1.0 / 3.0
    values = {"Float64_continuous_input": wave, "Float64_discrete_input": -wave,
              "Int32_input": (k * 104729) % 2**31 - 2**30, "Boolean_input": (k % 3 == 1) * 1.0,
              "Enumeration_input": 1.0 + k % 2}
    if version == "fmi3":
        values.update({"Float32_continuous_input": wave, "Float32_discrete_input": wave * 1e-3,
                       "Int8_input": (k * 37) % 256 - 128, "UInt8_input": (k * 37) % 256,
                       "Int16_input": (k * 7919) % 65536 - 32768, "UInt16_input": (k * 7919) % 65536,
                       "UInt32_input": (k * 2654435761) % 2**32,
                       "Int64_input": (k - 20) * 2.0**52, "UInt64_input": k * 2.0**58})
    names = list(values)
    signal_ = np.column_stack([np.asarray(values[x], dtype=float) for x in names])
    targets = tuple(f"m.{x}" for x in names)
    system = System([Component("m", fmu)], external_inputs=[ExternalInput(targets, signal_)],
                    keep_start=[t for t in keep_all_inputs(fmu) if t not in targets])
    record = [f"m.{x.replace('_input', '_output')}" for x in names]
    huge = DivergenceRule(limit=1e300)  # the 64-bit integers go far beyond the default 1e10
    compiled, python = both_loops(system, n * 0.125, 0.125, record=record, isolate="none",
                                  divergence=huge)
    identical(compiled, python)
    for name, column in zip(names, signal_.T):
        expected = column.astype(np.float32).astype(float) if name.startswith("Float32") else column
        got = compiled[f"m.{name.replace('_input', '_output')}"]
        np.testing.assert_array_equal(got[1:], expected[:-1], err_msg=name)


@needs_reference_fmus
def test_stop_request_ends_a_three_fmu_chain_alike():
    """Stair (FMI 2) -> Feedthrough (FMI 2) -> Feedthrough (FMI 3), Integer and Boolean
    connections across versions; Stair asks to stop in the step from 8.8 s (fmi2Discard with
    fmi2Terminated), the run ends normally with a last row at 9 s."""
    h, stop = 0.2, 10.0
    n = round(stop / h)
    flags = (np.arange(n + 1) % 4 == 1).astype(float)
    system = stair_feedthrough_system(flags)
    record = ["stair.counter", "ft2.Int32_output", "ft3.Int32_output", "ft3.Boolean_output",
              "ft3.UInt8_output"]
    for ordering in ("jacobi", "gauss-seidel"):
        compiled, python = both_loops(system, stop, h, record=record, isolate="none",
                                      ordering=ordering)
        identical(compiled, python)
        meta = compiled.metadata
        assert meta["status"] == "terminated" and meta["terminated_by"] == ["stair"]
        assert meta["end_time"] == 9.0 and compiled.time[-1] == 9.0
        assert "fmi2Discard" in meta["stop_reason"] and compiled["stair.counter"][-1] == 10


@needs_reference_fmus
def test_fmi3_stop_request_alike():
    fmu = reference_fmu("fmi3", "Stair")
    compiled, python = both_loops(System([Component("m", fmu)]), 10.0, 0.2, record=["m.counter"],
                                  isolate="none")
    identical(compiled, python)
    assert compiled.metadata["status"] == "terminated" and compiled.time[-1] == 9.0
    assert "terminateSimulation" in compiled.metadata["stop_reason"]


# ---------------------------------------------------------------------------- failures
def assert_same_error(compiled, python) -> None:
    assert str(compiled) == str(python)
    assert (compiled.time, compiled.component) == (python.time, python.component)
    identical(compiled.result, python.result)


def test_divergence_gives_the_same_error_and_partial_result(toys):
    system = closed_loop(toys, k=10.0, tau=H)  # unstable (test_master.py)
    compiled, python = both_errors(DivergenceError, system, 1.0, H, record=TOY_RECORD)
    assert_same_error(compiled, python)
    assert (compiled.variable, compiled.value) == (python.variable, python.value)
    assert compiled.result.metadata["status"] == "diverged" and 10 < len(compiled.result) < 100
    # per-variable limits (the weighted prefilter) and decimated rows
    compiled, python = both_errors(DivergenceError, system, 1.0, H, record=TOY_RECORD,
                                   output_interval=4 * H,
                                   divergence=DivergenceRule(limits={"plant.y": 5.0}))
    assert_same_error(compiled, python)
    assert compiled.variable == "plant.y" and abs(compiled.value) > 5.0


def test_a_value_just_beyond_its_limit_trips_both_loops(toys):
    """The exact rule, not the sum-of-squares prefilter, decides: a limit of 3 and an input
    one rounding above it (v * fl(1/3) rounds to 1, so the prefilter alone would pass it)."""
    beyond = math.nextafter(3.0, 4.0)
    assert beyond * (1.0 / 3.0) == 1.0  # what the prefilter would have seen
    signal_ = np.where(np.arange(21) == 7, beyond, 3.0)
    probe = System([Component("probe", toys["avis_toy_probe"])],
                   external_inputs=[ExternalInput("probe.x", signal_)])
    compiled, python = both_errors(DivergenceError, probe, 20 * H, H, record=["probe.x_seen"],
                                   divergence=DivergenceRule(limits={"probe.x": 3.0}))
    assert_same_error(compiled, python)
    assert compiled.variable == "probe.x" and compiled.time == 7 * H and compiled.value == beyond


def test_non_finite_external_value_and_disabled_rule(toys):
    signal_ = np.where(np.arange(21) == 7, np.nan, 0.25)
    probe = System([Component("probe", toys["avis_toy_probe"])],
                   external_inputs=[ExternalInput("probe.x", signal_)])
    compiled, python = both_errors(DivergenceError, probe, 20 * H, H, record=["probe.x_seen"])
    assert_same_error(compiled, python)
    assert "non-finite" in str(compiled) and len(compiled.result) == 8
    off = DivergenceRule(enabled=False)
    compiled, python = both_loops(probe, 20 * H, H, record=["probe.x_seen"], divergence=off)
    identical(compiled, python)
    assert np.isnan(compiled["probe.x_seen"][8])


@pytest.mark.parametrize("ordering", ["jacobi", "gauss-seidel"])
def test_fmu_error_mid_run_gives_the_same_message_log_and_rows(toys, ordering):
    system = System([Component("bad", toys["avis_toy_failing"], {"fail_time": 0.05}),
                     Component("probe", toys["avis_toy_probe"])],
                    [Connection("bad.y", "probe.x")])
    compiled, python = both_errors(FmuStatusError, system, 1.0, 0.01, ordering=ordering,
                                   record=["bad.y", "probe.x_seen", "probe.x"])
    assert_same_error(compiled, python)
    assert (compiled.function, compiled.status, compiled.log) == (python.function, python.status,
                                                                  python.log)
    assert "bad: fmi2DoStep returned" in str(compiled) and "t = 0.05 s" in str(compiled)
    assert len(compiled.result) == (6 if ordering == "jacobi" else 5)
    # The FMU's log lines reach the error (alone in the process: with a second pythonfmu
    # FMU, pythonfmu 0.7 loses them in both loops)
    alone = System([Component("bad", toys["avis_toy_failing"], {"fail_time": 0.05})])
    compiled, python = both_errors(FmuStatusError, alone, 1.0, 0.01, ordering=ordering)
    assert_same_error(compiled, python)
    assert compiled.log == python.log and any("toy failure" in line for line in compiled.log)
    assert "FMU log:" in str(compiled)


# ---------------------------------------------------------------------------- when it runs
def test_falls_back_to_the_python_loop_and_says_why(toys, monkeypatch):
    system = closed_loop(toys)
    reference = run(system, 0.1, H, record=TOY_RECORD)
    assert reference.metadata["loop"] == "compiled" and reference.metadata["loop_note"] is None

    monkeypatch.setattr(fast_loop, "find_compiler", lambda: None)
    no_cc = run(system, 0.1, H, record=TOY_RECORD)
    assert no_cc.metadata["loop"] == "python"
    assert "no C compiler" in no_cc.metadata["loop_note"]
    identical(no_cc, reference)
    monkeypatch.undo()

    monkeypatch.setenv(fast_loop.ENVIRONMENT, "0")
    assert "AVIS_FAST_LOOP=0" in run(system, 0.1, H, record=TOY_RECORD).metadata["loop_note"]
    monkeypatch.delenv(fast_loop.ENVIRONMENT)

    with Master(system, fast=False) as master:
        assert master.run(0.1, H).metadata["loop"] == "python"
        assert master.run(0.1, H, fast=True).metadata["loop"] == "compiled"
    isolated = run(system, 0.1, H, record=TOY_RECORD, isolate="all")
    assert isolated.metadata["loop"] == "python" and "worker" in isolated.metadata["loop_note"]
    identical(isolated, reference, ignore=("isolated", "call_timeout"))

    def ramp(k, t):
        return 1e-3 * k

    def driven(signal_):
        return System(system.components, system.connections,
                      [ExternalInput("controller.r", signal_)], name=system.name)

    callable_run = run(driven(ramp), 0.1, H, record=TOY_RECORD)
    assert callable_run.metadata["loop"] == "python"
    assert "callable" in callable_run.metadata["loop_note"]
    array_run = run(driven(1e-3 * np.arange(101)), 0.1, H, record=TOY_RECORD)
    assert array_run.metadata["loop"] == "compiled"
    identical(callable_run, array_run)


def test_a_compiler_that_fails_is_noted_and_not_retried(toys, monkeypatch, tmp_path):
    failing = tmp_path / "failing-cc"
    failing.write_text(f"#!/bin/sh\necho called >> {tmp_path / 'calls'}\necho 'no such thing' >&2\n"
                       "exit 1\n")
    failing.chmod(0o755)
    monkeypatch.setenv("AVIS_NATIVE_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(fast_loop, "find_compiler", lambda: str(failing))
    for _ in range(2):
        result = run(closed_loop(toys), 0.01, H)
        assert result.metadata["loop"] == "python"
        assert "did not build" in result.metadata["loop_note"]
        assert "no such thing" in result.metadata["loop_note"]
    calls = (tmp_path / "calls").read_text().splitlines()
    assert len(calls) == 2  # its --version banner, then one compilation: not one per run


def test_the_library_is_compiled_once_into_the_cache(tmp_path):
    """Two fresh processes with the same cache: the first compiles, the second loads."""
    env = dict(os.environ, AVIS_NATIVE_CACHE=str(tmp_path))
    script = "from avis.harness.fast_loop import load_library; print(load_library()._name)"
    paths = []
    for _ in range(2):
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                              env=env, timeout=300)
        assert done.returncode == 0, done.stderr
        paths.append(Path(done.stdout.strip()))
    assert paths[0] == paths[1] and paths[0].parent.parent == tmp_path
    assert paths[0].parent.name.startswith("loop-")
    stat = paths[0].stat()
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=env, timeout=300)
    again = paths[0].stat()
    assert (again.st_ino, again.st_mtime_ns) == (stat.st_ino, stat.st_mtime_ns)
    assert len(list(tmp_path.iterdir())) == 1


# ---------------------------------------------------------------------------- Ctrl-C
_INTERRUPTED_RUN = textwrap.dedent("""
    import json, sys
    from avis.errors import RunInterrupted
    from avis.harness.master import run
    from avis.harness.system import System
    from avis.harness.transmissibility import closed_loop_system

    loop = closed_loop_system(sys.argv[1], sys.argv[2])  # the base held still: no array needed
    system = System(loop.components, loop.connections, (),
                    tuple(loop.keep_start) + loop.external_inputs[0].targets)
    print("running", flush=True)
    try:
        run(system, 1e5, 1e-3, record=["plant.disp_M1_z"], output_interval=1.0,
            divergence=None)
    except RunInterrupted as error:
        print(f"avis: {error}", file=sys.stderr)
        result = error.result
        print(json.dumps({"time": error.time, "rows": len(result), "last": float(result.time[-1]),
                          "loop": result.metadata["loop"], "status": result.metadata["status"]}))
        sys.exit(130)
""")


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["native", "pythonfmu"])
def test_ctrl_c_in_the_compiled_loop_ends_the_run_at_once(natives, pythonfmu_pair, tmp_path,
                                                          backend):
    """A 1e5 s run, interrupted after a few seconds: exit 130 within seconds, "interrupted
    at t = ...", the rows up to t kept. Native FMUs: the interrupt is seen when a chunk
    returns; pythonfmu FMUs: mostly inside the FMU's own Python code, which turns it into
    fmi2Fatal, still an interrupt."""
    script = tmp_path / "interrupted.py"
    script.write_text(_INTERRUPTED_RUN)
    fmus = ((natives[("plant", 2)], natives[("siso", 2)]) if backend == "native"
            else pythonfmu_pair)
    proc = subprocess.Popen([sys.executable, str(script), *map(str, fmus)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=default_sigint)
    assert proc.stdout.readline().strip() == "running"
    time.sleep(4.0)
    sent = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    latency = time.perf_counter() - sent
    assert proc.returncode == 130, (stdout, stderr)
    assert "avis: interrupted at t = " in stderr and "Traceback" not in stderr, stderr
    assert "fmi2Fatal" not in stderr
    report = json.loads(stdout)
    assert report["loop"] == "compiled" and report["status"] == "interrupted"
    t = report["time"]
    assert 0.0 < t < 1e5 and abs(t / 1e-3 - round(t / 1e-3)) < 1e-6  # a grid point
    # rows every 1 s up to t: 0, 1, ..., the last one at or before t
    assert report["last"] == report["rows"] - 1 and report["last"] <= t < report["last"] + 1.0 + 1e-9
    assert latency < 10.0
