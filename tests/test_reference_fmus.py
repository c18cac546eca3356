"""The Modelica Reference-FMUs (FMI 2 and FMI 3) in the avis master against fmusim.

fmusim (the Reference-FMUs' own C host, /work/shared/tools) is the independent ground truth:
the same FMU, the same communication step and stop time, co-simulation. The FMUs exercise
what avis's own do not: Integer, Boolean and the FMI 3 integer types (Stair, Resource,
Feedthrough), state events (BouncingBall), a resource file (Resource), an FMU that asks to
stop (Stair: fmi2Discard with fmi2Terminated at t = 8.8 s, fmi3DoStep's terminateSimulation;
fmusim ends the run normally at t = 9 s), and FMI 3 co-simulation.

Tolerance: fmusim writes 16 significant digits and steps with t_{k+1} - t_k where avis
steps with h (both use t_k = t0 + k h); the values agree to a few 1e-16 of each signal's
peak (measured: at most 2.2e-16), so 1e-12 of the peak leaves room while a wrong step, an
off-by-one row or a wrongly typed read fails by orders of magnitude more.

Probe rows of issue 10 pinned here: an Integer output recorded (the master read it with
fmi2GetReal and failed at t = 0), Stair's fmi2Discard (raised as an error), Integer and
Boolean connections between FMUs, and where external inputs at t0 are applied.
"""

from __future__ import annotations

import csv
import subprocess
from pathlib import Path

import numpy as np
import pytest

from avis.harness.master import run
from avis.harness.system import Component, Connection, ExternalInput, System

ROOT = Path(__file__).resolve().parents[1]
SHARED = next((p for p in (ROOT.parent / "shared", ROOT.parent.parent / "shared")
               if (p / "tools" / "fmusim").is_file()), None)
pytestmark = pytest.mark.skipif(SHARED is None, reason="../shared/tools/fmusim not found "
                                "(the project's shared tools folder, see its README)")
REFERENCE = {"BouncingBall": (3.0, 0.01), "Dahlquist": (10.0, 0.1), "Feedthrough": (2.0, 0.004),
             "Resource": (1.0, 0.002), "Stair": (10.0, 0.2), "VanDerPol": (20.0, 0.01)}
CASES = [(v, n) for v in ("fmi2", "fmi3") for n in REFERENCE]


def reference_fmu(version: str, name: str) -> Path:
    return SHARED / "reference-fmus" / version / f"{name}.fmu"


def fmusim(fmu: Path, stop: float, step: float, folder: Path, *extra: str):
    """(header, rows) of fmusim's CSV for a co-simulation of ``fmu``."""
    out = folder / f"{fmu.parent.name}_{fmu.stem}.csv"
    done = subprocess.run([str(SHARED / "tools" / "fmusim"), "--interface-type", "cs",
                           "--stop-time", repr(stop), "--output-interval", repr(step),
                           *extra, "--output-file", str(out), str(fmu)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, (
        f"fmusim failed ({done.returncode}): {done.stderr or done.stdout}; it needs the Debian "
        "packages libsundials-cvode6 libminizip1 libxml2 (see ../shared/tools/README.md)")
    with out.open() as handle:
        rows = list(csv.reader(handle))
    return rows[0], rows[1:]


def numeric_columns(header, rows) -> dict[str, np.ndarray]:
    """fmusim's numeric and Boolean columns as float arrays (strings and binaries left out)."""
    columns = {}
    for j, name in enumerate(header[1:], 1):
        try:
            columns[name] = np.array([float({"true": 1, "false": 0}.get(r[j], r[j])) for r in rows])
        except ValueError:
            continue
    return columns


def keep_all_inputs(fmu: Path, component: str = "m") -> list[str]:
    from fmpy import read_model_description

    md = read_model_description(str(fmu), validate=False)
    return [f"{component}.{v.name}" for v in md.modelVariables if v.causality == "input"]


def stair_feedthrough_system(flags) -> System:
    """Stair (FMI 2) -> Feedthrough (FMI 2) -> Feedthrough (FMI 3): Int32 to Int32, Boolean
    to Boolean, ``flags`` as the external Boolean input of ft2, ft3's UInt8 input at 200;
    every other input kept at its start value."""
    ft2, ft3 = reference_fmu("fmi2", "Feedthrough"), reference_fmu("fmi3", "Feedthrough")
    return System(
        [Component("stair", reference_fmu("fmi2", "Stair")),
         Component("ft2", ft2),
         Component("ft3", ft3, {"UInt8_input": 200})],
        [Connection("stair.counter", "ft2.Int32_input"),
         Connection("ft2.Int32_output", "ft3.Int32_input"),
         Connection("ft2.Boolean_output", "ft3.Boolean_input")],
        external_inputs=[ExternalInput("ft2.Boolean_input", flags)],
        keep_start=[t for t in keep_all_inputs(ft2, "ft2") + keep_all_inputs(ft3, "ft3")
                    if t not in ("ft2.Int32_input", "ft2.Boolean_input", "ft3.Int32_input",
                                 "ft3.Boolean_input", "ft3.UInt8_input")])


def assert_matches_fmusim(result, header, rows, component: str = "m") -> float:
    """Every numeric fmusim column equals the avis recording to 1e-12 of its peak; returns
    the largest difference relative to the peak."""
    time = np.array([float(r[0]) for r in rows])
    np.testing.assert_allclose(result.time, time, rtol=1e-15, atol=1e-13)
    worst = 0.0
    columns = numeric_columns(header, rows)
    assert columns
    for name, expected in columns.items():
        ours = result[f"{component}.{name}"]
        scale = max(float(np.max(np.abs(expected))), 1.0 if not expected.any() else 0.0)
        np.testing.assert_allclose(ours, expected, rtol=0, atol=1e-12 * scale, err_msg=name)
        worst = max(worst, float(np.max(np.abs(ours - expected))) / scale)
    return worst


@pytest.mark.parametrize("version, name", CASES, ids=[f"{v}-{n}" for v, n in CASES])
def test_reference_fmu_matches_fmusim(version, name, tmp_path):
    fmu = reference_fmu(version, name)
    stop, step = REFERENCE[name]
    header, rows = fmusim(fmu, stop, step, tmp_path)
    system = System([Component("m", fmu)], keep_start=keep_all_inputs(fmu))
    result = run(system, stop, step)  # a foreign FMU: in a worker process
    assert result.metadata["isolated"] == ["m"]
    assert_matches_fmusim(result, header, rows)
    if name == "Stair":
        # The FMU asks to stop in the step from 8.8 s; fmusim ends there, at t = 9 s.
        assert result.metadata["status"] == "terminated"
        assert result.time[-1] == 9.0 and result["m.counter"][-1] == 10
        reason = result.metadata["stop_reason"]
        assert ("fmi2Discard" if version == "fmi2" else "terminateSimulation") in reason
    else:
        assert result.completed


@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
def test_integer_output_recorded_and_stop_request_in_process(version, tmp_path):
    """The same two probes with the FMU in the master's own process (the typed batched
    calls of avis.harness.fmu_instance rather than the worker)."""
    fmu = reference_fmu(version, "Stair")
    header, rows = fmusim(fmu, 10.0, 0.2, tmp_path)
    result = run(System([Component("m", fmu)]), 10.0, 0.2, record=["m.counter"], isolate="none")
    assert result.metadata["types"]["m.counter"] == ("Integer" if version == "fmi2" else "Int32")
    assert_matches_fmusim(result, header, rows)
    assert result.metadata["status"] == "terminated" and not result.completed


def feedthrough_inputs(version: str, n: int) -> tuple[list[str], np.ndarray]:
    """Input names and values on the grid k = 0..n: a Real, an Integer, a Boolean (and, in
    FMI 3, a UInt8), all changing every step."""
    k = np.arange(n + 1)
    names = ["Float64_continuous_input", "Int32_input", "Boolean_input"]
    values = [np.sin(0.7 * k) * 3.0, (k % 7) - 3.0, (k % 3 == 0).astype(float)]
    if version == "fmi3":
        names.append("UInt8_input")
        values.append((37.0 * k) % 256)
    return names, np.column_stack(values)


@pytest.mark.parametrize("version", ["fmi2", "fmi3"])
def test_feedthrough_with_typed_inputs_and_the_start_order(version, tmp_path):
    """fmusim sets the inputs at t0 in initialisation mode; the avis master does so with
    inputs_at_start="before-outputs" and then agrees on every row. With the default
    ("after-outputs") only the first row differs: there the outputs are those of the start
    values, since a feedthrough's output follows its input at once."""
    h, n = 0.125, 16  # exact binary times, so fmusim's input lookup hits every row exactly
    names, values = feedthrough_inputs(version, n)
    table = tmp_path / "inputs.csv"
    with table.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time", *names])
        for k, row in enumerate(values):
            writer.writerow([repr(k * h), *[repr(float(v)) if j == 0 else str(int(v))
                                            for j, v in enumerate(row)]])
    fmu = reference_fmu(version, "Feedthrough")
    header, rows = fmusim(fmu, n * h, h, tmp_path, "--input-file", str(table))
    targets = tuple(f"m.{x}" for x in names)
    system = System([Component("m", fmu)], external_inputs=[ExternalInput(targets, values)],
                    keep_start=[t for t in keep_all_inputs(fmu) if t not in targets])
    before = run(system, n * h, h, inputs_at_start="before-outputs")
    assert_matches_fmusim(before, header, rows)
    after = run(system, n * h, h)
    outputs = [x.replace("_input", "_output") for x in names]
    for name in outputs:
        np.testing.assert_array_equal(after[f"m.{name}"][1:], before[f"m.{name}"][1:])
        assert after[f"m.{name}"][0] == 0.0
    assert any(before[f"m.{name}"][0] != 0.0 for name in outputs)
    # The Integer and Boolean values went through unchanged: the output at t_k is the input
    # held over the step before it (at t0, the input set in initialisation mode).
    held = np.vstack([values[:1], values[:-1]])
    np.testing.assert_array_equal(before["m.Int32_output"], held[:, 1])
    np.testing.assert_array_equal(before["m.Boolean_output"], held[:, 2])


def test_integer_and_boolean_connections_across_fmi_versions(tmp_path):
    """Stair's Integer counter -> an FMI 2 Feedthrough -> an FMI 3 Feedthrough (Integer to
    Int32, Boolean to Boolean), a Boolean external input and an FMI 3 UInt8 input given a
    value. Jacobi delays every connection by one step and a feedthrough's output after a
    step is the input it held, so each stage is the previous one shifted by one row, from
    the start values (0) at t0."""
    h, stop = 0.25, 5.0
    n = round(stop / h)
    flags = (np.arange(n + 1) % 4 == 1).astype(float)
    system = stair_feedthrough_system(flags)
    record = ["stair.counter", "ft2.Int32_output", "ft3.Int32_output", "ft2.Boolean_output",
              "ft3.Boolean_output", "ft3.UInt8_output"]
    for isolate in ("foreign", "none"):
        result = run(system, stop, h, record=record, isolate=isolate)
        assert result.completed
        counter = result["stair.counter"]
        np.testing.assert_array_equal(counter, 1 + np.floor(result.time))  # Stair counts seconds
        shift = lambda x: np.concatenate([[0.0], x[:-1]])  # noqa: E731 - one-step delay
        np.testing.assert_array_equal(result["ft2.Int32_output"], shift(counter))
        np.testing.assert_array_equal(result["ft3.Int32_output"], shift(shift(counter)))
        np.testing.assert_array_equal(result["ft2.Boolean_output"], shift(flags))
        np.testing.assert_array_equal(result["ft3.Boolean_output"], shift(shift(flags)))
        np.testing.assert_array_equal(result["ft3.UInt8_output"], 200.0)


def test_external_integer_input_must_be_whole(tmp_path):
    fmu = reference_fmu("fmi2", "Feedthrough")
    system = System([Component("m", fmu)],
                    external_inputs=[ExternalInput("m.Int32_input", np.full(11, 1.5))],
                    keep_start=[t for t in keep_all_inputs(fmu) if t != "m.Int32_input"])
    with pytest.raises(ValueError, match=r"m\.Int32_input is Integer: its values must be whole"):
        run(system, 1.0, 0.1)


def agreement_table(folder: Path) -> str:
    """Markdown table of the avis-fmusim agreement for every case (docs/master.md)."""
    lines = ["| FMU | FMI | step (s) | stop (s) | rows | columns | status | largest difference / peak |",
             "| --- | --- | ---: | ---: | ---: | ---: | --- | ---: |"]
    for version, name in CASES:
        fmu = reference_fmu(version, name)
        stop, step = REFERENCE[name]
        header, rows = fmusim(fmu, stop, step, folder)
        result = run(System([Component("m", fmu)], keep_start=keep_all_inputs(fmu)), stop, step)
        worst = assert_matches_fmusim(result, header, rows)
        lines.append(f"| {name} | {version[-1]} | {step:g} | {stop:g} | {len(rows)} | "
                     f"{len(numeric_columns(header, rows))} | {result.metadata['status']} | {worst:.1e} |")
    return "\n".join(lines)


if __name__ == "__main__":  # .venv/bin/python tests/test_reference_fmus.py
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        print(agreement_table(Path(tmp)))
