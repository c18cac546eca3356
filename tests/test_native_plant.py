"""The native plant FMU (generated C) against the physics core, the pythonfmu backend and
two C FMI hosts that have no Python in them.

Ground truth: TableModel.frequency_response (hold-aware, as test_plant_fmu does for the
pythonfmu FMU), avis.physics.PlantStepper (the Python step contract the C runtime must
reproduce to rounding), an FMU built from a changed table, and the independent hosts of
../shared/tools (fmuCheck: FMI Library; fmusim: the Modelica Reference-FMUs' simulator).
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from avis.physics import PlantStepper, Response, TableModel, reference_table, table_to_toml
from avis.physics.effects.entries import effects_to_table
from avis.physics.plant_interface import PlantInterface

from test_plant_fmu import (DB_TOLERANCE, DEG_TOLERANCE, FREQUENCIES, TABLE1_PAIRS, Plant,
                            db_deg, sine_dwell_fmpy, zoh_expectation)

ROOT = Path(__file__).resolve().parents[1]
H = 1e-3


def shared_tools() -> Path | None:
    """../shared/tools from the project's root (a worktree has it one level further up)."""
    env = os.environ.get("AVIS_SHARED_TOOLS")
    for candidate in ([Path(env)] if env else []) + [ROOT.parent / "shared" / "tools",
                                                     ROOT.parent.parent / "shared" / "tools"]:
        if (candidate / "fmusim").is_file():
            return candidate
    return None


TOOLS = shared_tools()
needs_tools = pytest.mark.skipif(TOOLS is None, reason="../shared/tools (fmuCheck, fmusim) not found")
NO_PYTHON_ENV = {"PATH": "/usr/bin:/bin"}  # env -i with only PATH: no PYTHONPATH, no preload


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def native_fmu(tmp_path_factory) -> Path:
    from avis.build_scripts.build_plant import build_plant_fmu

    return build_plant_fmu(None, tmp_path_factory.mktemp("native") / "IsolationTable.fmu",
                           cross=False)


@pytest.fixture(scope="module")
def native_fmu3(tmp_path_factory) -> Path:
    from avis.build_scripts.build_plant import build_plant_fmu

    return build_plant_fmu(None, tmp_path_factory.mktemp("native3") / "IsolationTable_fmi3.fmu",
                           fmi_version=3, cross=False)


@pytest.fixture(scope="module")
def pythonfmu_fmu(tmp_path_factory) -> Path:
    from avis.build_scripts.build_plant import build_plant_fmu

    return build_plant_fmu(None, tmp_path_factory.mktemp("pyfmu") / "IsolationTable.fmu",
                           backend="pythonfmu")


@pytest.fixture(scope="module")
def model() -> TableModel:
    return TableModel(reference_table())


def run_steps(plant: Plant, inputs: np.ndarray, steps, outputs: list[str]) -> np.ndarray:
    """Set every input row, step, read the outputs (one batched call each)."""
    in_vr = [plant.vr[n] for n in INPUTS]
    out_vr = [plant.vr[n] for n in outputs]
    t, rows = 0.0, []
    for u, h in zip(inputs, steps):
        plant.fmu.setReal(in_vr, u.tolist())
        plant.fmu.doStep(t, h)
        t += h
        rows.append(plant.fmu.getReal(out_vr))
    return np.array(rows)


INPUTS = ([f"v_A{i}" for i in range(1, 9)]
          + [f"base_{c}" for c in ("x", "y", "z", "phi_x", "phi_y", "phi_z")]
          + [f"base_{c}_dot" for c in ("x", "y", "z", "phi_x", "phi_y", "phi_z")])
OUTPUTS = [v.name for v in PlantInterface(reference_table()).outputs]


def random_inputs(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 20))
    u[:, 8:] *= 1e-3  # base motion in mm and mm/s
    return u


def stepper_reference(table, inputs: np.ndarray, steps, values=None) -> np.ndarray:
    stepper = PlantStepper(PlantInterface(table).realisation(values))
    t, rows = 0.0, []
    for u, h in zip(inputs, steps):
        rows.append(stepper.step(t, h, u))
        t += h
    return np.array(rows)


def assert_close_to_peak(got: np.ndarray, want: np.ndarray, rel: float, names) -> float:
    """Every output within ``rel`` of its own peak; returns the worst ratio."""
    peak = np.max(np.abs(want), axis=0)
    err = np.max(np.abs(got - want), axis=0)
    ratio = np.where(peak > 0, err / np.where(peak > 0, peak, 1.0), err)
    worst = int(np.argmax(ratio))
    assert ratio[worst] <= rel, (names[worst], ratio[worst])
    return float(ratio[worst])


# --------------------------------------------------------------------------- structure
def test_validates_and_declares_what_a_host_needs(native_fmu, native_fmu3):
    assert validate_fmu(str(native_fmu)) == []
    assert validate_fmu(str(native_fmu3)) == []
    for fmu in (native_fmu, native_fmu3):
        md = read_model_description(str(fmu))
        cs = md.coSimulation
        assert cs.canHandleVariableCommunicationStepSize and cs.canGetAndSetFMUstate
        assert cs.canSerializeFMUstate
        assert float(md.defaultExperiment.stepSize) == 1e-3
        assert all(u.dependencies == [] for u in md.outputs)
        assert {c.name for c in md.logCategories} >= {"logStatusError", "logAll"}
    read_model_description(str(native_fmu))  # fmpy reads it with its validation on
    with zipfile.ZipFile(native_fmu) as zf:
        names = zf.namelist()
    assert "binaries/linux64/IsolationTable.so" in names
    assert {"sources/model_data.c", "sources/avis_model.c", "sources/fmi2_cs.c",
            "sources/fmi2Functions.h"} <= set(names)
    with zipfile.ZipFile(native_fmu3) as zf:
        names3 = zf.namelist()
    assert "binaries/x86_64-linux/IsolationTable.so" in names3
    assert "sources/buildDescription.xml" in names3


def test_same_interface_as_the_pythonfmu_plant(native_fmu, native_fmu3, pythonfmu_fmu):
    """Names, value references, units, descriptions and causalities as the pythonfmu FMU
    (docs/interfaces.md), except the structural parameters; FMI 3 adds `time`."""
    ref = {v.name: v for v in read_model_description(str(pythonfmu_fmu)).modelVariables}
    for fmu in (native_fmu, native_fmu3):
        md = read_model_description(str(fmu))
        got = {v.name: v for v in md.modelVariables if v.causality != "independent"}
        assert list(got) == list(ref)
        for name, v in got.items():
            r = ref[name]
            assert (v.valueReference, v.unit) == (r.valueReference, r.unit), name
            if name in ("L1", "L2", "L3"):
                assert (v.causality, v.variability) == ("calculatedParameter", "fixed")
                assert v.description.startswith(r.description)
                assert "(structural: fixed at build time; rebuild with avis build --table" \
                       in v.description
            else:
                assert (v.causality, v.variability, v.description) == \
                       (r.causality, r.variability, r.description), name
                if v.causality in ("parameter", "input"):
                    assert float(v.start) == float(r.start), name


def test_parameters_settable_and_structural(native_fmu):
    from avis.build_scripts.native import affine_model, plant_spec

    model = affine_model(plant_spec(reference_table()))
    assert set(model.structural) == {"L1", "L2", "L3"}
    assert "not affine" in model.structural["L1"]
    assert model.max_error <= 1e-12 and model.trials >= 4
    names = [v.name for v in PlantInterface(reference_table()).parameters]
    assert model.settable == [n for n in names if n not in ("L1", "L2", "L3")]
    from fmpy.fmi1 import FMICallException

    plant = Plant(native_fmu, "structural", initialize=False)
    with pytest.raises(FMICallException) as info:
        plant.set({"L1": 0.4})
    assert info.value.status == 3
    assert any("L1 is a structural parameter" in m for _, m in plant.messages), plant.messages
    assert plant.get(["L1"]) == [0.348]  # readable, unchanged
    plant.fmu.exitInitializationMode()
    plant.close()


def test_binary_needs_no_python(native_fmu):
    with zipfile.ZipFile(native_fmu) as zf:
        data = zf.read("binaries/linux64/IsolationTable.so")
    path = Path(extract(str(native_fmu))) / "binaries" / "linux64" / "IsolationTable.so"
    assert path.read_bytes() == data
    undefined = subprocess.run(["nm", "-D", "--undefined-only", str(path)], capture_output=True,
                               text=True, check=True).stdout.split()
    assert undefined and not [s for s in undefined if s.startswith("Py") or "_Py" in s]
    needed = subprocess.run(["readelf", "-d", str(path)], capture_output=True, text=True,
                            check=True).stdout
    libs = {line.split("[")[1].rstrip("]") for line in needed.splitlines() if "(NEEDED)" in line}
    assert libs <= {"libc.so.6", "libm.so.6"}, libs
    exported = subprocess.run(["nm", "-D", "--defined-only", str(path)], capture_output=True,
                              text=True, check=True).stdout
    functions = {line.split()[-1] for line in exported.splitlines() if " T " in line}
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2GetReal", "fmi2SerializeFMUstate"} <= functions
    assert not [f for f in functions if not f.startswith("fmi2")]  # nothing else leaks


def test_sources_rebuild_the_binary(native_fmu, tmp_path):
    """sources/ is complete: the files listed in <SourceFiles> compile to a working FMU."""
    md = read_model_description(str(native_fmu))
    unzipped = Path(extract(str(native_fmu), str(tmp_path / "fmu")))
    files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles  # from <SourceFiles>
    assert "model_data.c" in files
    out = unzipped / "binaries" / "linux64" / "IsolationTable.so"
    out.unlink()
    subprocess.run(["cc", "-shared", "-fPIC", "-O2", "-I", str(unzipped / "sources"), "-o", str(out),
                    *[str(unzipped / "sources" / f) for f in files], "-lm"], check=True)
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(unzipped), modelIdentifier="IsolationTable",
                  instanceName="rebuilt")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s.setReal([vr["v_A1"]], [1.0])
    s.doStep(0.0, 1e-3)
    assert s.getReal([vr["disp_M1_z"]])[0] > 0.0
    s.terminate()
    s.freeInstance()


# --------------------------------------------------------------------------- against the core
def test_steps_equal_the_python_step_contract(native_fmu):
    """Random held voltages and base ramps with variable steps: every output within 1e-12
    of its peak of PlantStepper's (the C runtime does the same arithmetic)."""
    n = 1500
    u = random_inputs(n, 1)
    steps = np.tile([1e-3, 5e-4, 2e-3, 1e-3], n // 4 + 1)[:n]
    plant = Plant(native_fmu, "contract")
    got = run_steps(plant, u, steps, OUTPUTS)
    plant.close()
    assert_close_to_peak(got, stepper_reference(reference_table(), u, steps), 1e-12, OUTPUTS)


@pytest.mark.parametrize("pair", TABLE1_PAIRS, ids=lambda p: f"test{p[0]}")
def test_frf_equals_the_model(native_fmu, model, pair):
    """The twelve Table 1 tests: X/V of the native FMU by a sine dwell through fmpy
    against the core's continuous model with the hold applied, within 0.1 dB / 1 deg."""
    test, drive, point, axis = pair
    plant = Plant(native_fmu, f"frf{test}")
    for f in FREQUENCIES:
        measured = sine_dwell_fmpy(plant, drive, f"disp_{point}_{axis}", f)
        db, deg = db_deg(measured, zoh_expectation(model, drive, Response(point, axis), f))
        assert abs(db) < DB_TOLERANCE and abs(deg) < DEG_TOLERANCE, (test, f, db, deg)
    plant.close()


def test_native_equals_pythonfmu_on_the_table1_tests(native_fmu, pythonfmu_fmu):
    """Same inputs, same steps: each Table 1 drive pattern carries a two-tone voltage for
    0.6 s; all 32 outputs of the two backends agree within 1e-12 of each one's peak."""
    n = 600
    t = np.arange(n) * H
    worst = 0.0
    for test, drive, _, _ in TABLE1_PAIRS:
        signal = np.sin(2 * np.pi * 7.0 * t) + 0.5 * np.sin(2 * np.pi * 23.0 * t + 1.0)
        u = np.zeros((n, 20))
        for a, w in drive.items():
            u[:, int(a[1:]) - 1] = w * signal
        results = []
        for fmu in (native_fmu, pythonfmu_fmu):
            plant = Plant(fmu, f"parity{test}")
            results.append(run_steps(plant, u, [H] * n, OUTPUTS))
            plant.close()
        worst = max(worst, assert_close_to_peak(results[0], results[1], 1e-12, OUTPUTS))
    print(f"native vs pythonfmu, twelve Table 1 tests: worst {worst:.1e} of peak")


def test_parameters_set_equal_a_rebuilt_table(native_fmu, tmp_path):
    """Parameters set before initialisation give the outputs of an FMU built from the
    table with those values (and of the core's stepper for it)."""
    from avis.build_scripts.build_plant import build_plant_fmu

    values = {"m": 25.0, "Ixx": 0.4, "ks": 15000.0, "kt": 30000.0, "d3": 100.0, "e1": 7.5,
              "L6": 0.06, "d6": 0.0}
    changed = reference_table().with_parameters(values)
    path = tmp_path / "changed.toml"
    path.write_text(table_to_toml(changed), encoding="utf-8")
    rebuilt = build_plant_fmu(path, tmp_path / "Changed.fmu", cross=False)
    n = 800
    u = random_inputs(n, 5)
    steps = [H] * n
    a = Plant(native_fmu, "set", parameters=values)
    got = run_steps(a, u, steps, OUTPUTS)
    a.close()
    b = Plant(rebuilt, "rebuilt")
    want = run_steps(b, u, steps, OUTPUTS)
    b.close()
    assert_close_to_peak(got, want, 1e-12, OUTPUTS)
    assert_close_to_peak(got, stepper_reference(changed, u, steps), 1e-12, OUTPUTS)
    # and it is not the reference table's response
    plain = Plant(native_fmu, "plain")
    ref = run_steps(plain, u, steps, OUTPUTS)
    plain.close()
    assert np.max(np.abs(ref - got)) > 1e-3 * np.max(np.abs(ref))


def test_outputs_in_initialisation_follow_the_values_set(native_fmu):
    plant = Plant(native_fmu, "init", parameters={"e1": 2 * 6.59}, start_inputs={"v_A1": 2.0},
                  initialize=False)
    acc1 = plant.get(["acc1"])[0]
    # Hand formula (test_plant_fmu): e1 v1 (1/m + (L2/2)^2/Ixx + (L1/2)^2/Iyy).
    assert acc1 == pytest.approx(2 * 6.59 * 2.0 * (1 / 19.3 + 0.15**2 / 0.340 + 0.174**2 / 0.259),
                                 rel=1e-12)
    plant.fmu.exitInitializationMode()
    before = plant.get(["acc1", "x"])
    plant.set({"v_A1": -5.0})
    assert plant.get(["acc1", "x"]) == before  # no feedthrough at a communication point
    plant.close()


# --------------------------------------------------------------------------- bad values
@pytest.mark.parametrize("name, value, expected", [
    ("ks", -1.0, "parameter ks = -1.0 is not physical: must be positive and finite"),
    ("m", 0.0, "parameter m = 0.0 is not physical: must be positive and finite"),
    ("d2", -3.0, "parameter d2 = -3.0 is not physical: must be non-negative"),
])
def test_non_physical_parameter_is_an_error_and_named(native_fmu, name, value, expected):
    from fmpy.fmi1 import FMICallException

    plant = Plant(native_fmu, f"bad_{name}", parameters={name: value}, initialize=False)
    with pytest.raises(FMICallException) as info:
        plant.fmu.exitInitializationMode()
    assert info.value.status == 3  # fmi2Error, not fatal: the instance can be freed
    assert any(expected in m for s, m in plant.messages if s == 3), plant.messages
    plant.fmu.freeInstance()


def test_singular_stiffness_is_an_error(native_fmu):
    from fmpy.fmi1 import FMICallException

    plant = Plant(native_fmu, "singular", parameters={"kt": 0.0, "kr": 0.0}, initialize=False)
    with pytest.raises(FMICallException):
        plant.fmu.exitInitializationMode()
    assert any("singular stiffness matrix" in m for _, m in plant.messages), plant.messages
    plant.fmu.freeInstance()


@pytest.mark.parametrize("name, value", [("base_z", math.nan), ("v_A3", math.inf),
                                         ("ks", -math.inf)])
def test_non_finite_value_is_an_error_and_named(native_fmu, name, value):
    from fmpy.fmi1 import FMICallException

    plant = Plant(native_fmu, f"nan_{name}", initialize=name != "ks")
    before = plant.get(["v_A1"])
    with pytest.raises(FMICallException) as info:
        plant.set({"v_A1": 1.0, name: value})
    assert info.value.status == 3
    assert any(f"{name} = {value!r} is not a finite number" in m for _, m in plant.messages)
    assert plant.get(["v_A1"]) == before  # nothing of the call was stored
    plant.fmu.freeInstance()


def test_setting_an_output_or_a_late_parameter_is_an_error(native_fmu):
    from fmpy.fmi1 import FMICallException

    plant = Plant(native_fmu, "late")
    for name, why in (("kt", "kt is a parameter (variability fixed) and cannot change after "
                             "initialisation"), ("acc1", "acc1 is an output and cannot be set")):
        with pytest.raises(FMICallException):
            plant.set({name: 1.0})
        assert any(why in m for _, m in plant.messages), plant.messages
    plant.close()


# --------------------------------------------------------------------------- FMU state
def test_state_get_set_and_serialize_round_trip(tmp_path):
    """With a delay line in the state: continue from a restored (and a deserialized, in
    another instance) state and get exactly what the uninterrupted run gives."""
    from avis.build_scripts.build_plant import build_plant_fmu

    table = effects_to_table(reference_table(), [{"id": "time_delay", "tau": 1.37e-3}])
    path = tmp_path / "delay.toml"
    path.write_text(table_to_toml(table), encoding="utf-8")
    fmu = build_plant_fmu(path, tmp_path / "Delay.fmu", cross=False)
    u = random_inputs(300, 9)
    a = Plant(fmu, "a")
    run_steps(a, u[:100], [H] * 100, OUTPUTS)
    state = a.fmu.getFMUstate()
    blob = a.fmu.serializeFMUstate(state)
    tail = [np.array(a.get(OUTPUTS))]
    in_vr = [a.vr[n] for n in INPUTS]
    out_vr = [a.vr[n] for n in OUTPUTS]

    def continue_run(plant):
        rows = []
        for k in range(100, 300):
            plant.fmu.setReal(in_vr, u[k].tolist())
            plant.fmu.doStep(k * H, H)
            rows.append(plant.fmu.getReal(out_vr))
        return np.array(rows)

    first = continue_run(a)
    a.fmu.setFMUstate(state)
    assert np.array_equal(np.array(a.get(OUTPUTS)), tail[0])
    again = continue_run(a)
    a.fmu.freeFMUstate(state)
    a.close()
    b = Plant(fmu, "b")
    restored = b.fmu.deSerializeFMUstate(blob)
    b.fmu.setFMUstate(restored)
    other = continue_run(b)
    b.fmu.freeFMUstate(restored)
    b.close()
    assert np.array_equal(first, again) and np.array_equal(first, other)
    # a state of another model is refused
    c = Plant(native_fmu_path(tmp_path), "c")
    from fmpy.fmi1 import FMICallException
    with pytest.raises(FMICallException):
        c.fmu.deSerializeFMUstate(blob)
    assert any("saved by another model" in m for _, m in c.messages)
    c.close()


def native_fmu_path(tmp_path: Path) -> Path:
    from avis.build_scripts.build_plant import build_plant_fmu

    return build_plant_fmu(None, tmp_path / "Other.fmu", cross=False)


# --------------------------------------------------------------------------- effects
EFFECTS = [{"id": "time_delay", "tau": 1.3e-3},
           {"id": "friction", "F_c": 2.0, "v_s": 1e-3},
           {"id": "sensor_highpass", "f_hp": 0.5},
           {"id": "reaction_mass", "m_a": 0.3, "k_a": 2000.0, "d_a": 5.0}]


def test_effects_match_the_python_stepper(tmp_path):
    """A table with a delay, friction, a sensor high-pass and reaction masses: the native
    FMU's outputs equal PlantStepper's within 1e-12 of each output's peak, also with an
    effect parameter set (which ones are settable is reported)."""
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.build_scripts.native import affine_model, plant_spec

    table = effects_to_table(reference_table(), EFFECTS)
    path = tmp_path / "effects.toml"
    path.write_text(table_to_toml(table), encoding="utf-8")
    fmu = build_plant_fmu(path, tmp_path / "Effects.fmu", cross=False)
    model = affine_model(plant_spec(table))
    assert "sensor_highpass_f_hp" in model.structural  # the corner enters squared
    settable_effects = [n for n in model.settable if "_" in n and n.split("_")[0] in
                        ("time", "friction", "reaction", "sensor")]
    assert "time_delay_tau" in settable_effects and "friction_F_c" in settable_effects
    n = 600
    u = random_inputs(n, 3)
    steps = np.tile([1e-3, 7e-4, 1.6e-3], n // 3 + 1)[:n]
    names = OUTPUTS
    for values in ({}, {"time_delay_tau": 2.1e-3, "friction_F_c": 1.0, "m": 21.0}):
        plant = Plant(fmu, "effects", parameters=values)
        got = run_steps(plant, u, steps, names)
        plant.close()
        want = stepper_reference(table, u, steps, values)
        assert_close_to_peak(got, want, 1e-12, names)


# --------------------------------------------------------------------------- C hosts
def _fmucheck(fmu: Path, workdir: Path, stop: float, *extra: str) -> subprocess.CompletedProcess:
    # -n: output points, one per step (its default of 500 would decimate)
    return subprocess.run([str(TOOLS / "fmuCheck.linux64"), "-h", "1e-3", "-s", repr(stop),
                           "-n", str(round(stop / 1e-3)), "-o", str(workdir / "check.csv"),
                           *extra, str(fmu)], capture_output=True,
                          text=True, env=NO_PYTHON_ENV, cwd=workdir, timeout=120)


def _fmusim(fmu: Path, workdir: Path, stop: float, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(TOOLS / "fmusim"), "--interface-type", "cs", "--output-interval",
                           "1e-3", "--stop-time", repr(stop), *extra, "--output-file",
                           str(workdir / "sim.csv"), str(fmu)], capture_output=True, text=True,
                          env=NO_PYTHON_ENV, cwd=workdir, timeout=120)


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return [h.strip('"') for h in rows[0]], np.array(rows[1:], dtype=float)


def check_in_hosts(fmu: Path, workdir: Path, runs: int, fmi_version: int,
                   fmusim_args=(), fmucheck_args=(), stop: float = 1.0) -> dict[str, np.ndarray]:
    """fmuCheck (FMI 2 only) and fmusim, ``runs`` times each, in an environment without
    Python: every run exits 0 (no abort), fmuCheck reports no error; returns the last
    CSV of each host by column."""
    out = {}
    workdir.mkdir(parents=True, exist_ok=True)
    for _ in range(runs):
        if fmi_version == 2:
            run = _fmucheck(fmu, workdir, stop, *fmucheck_args)
            assert run.returncode == 0, (run.returncode, run.stdout[-2000:], run.stderr[-2000:])
            report = run.stdout + run.stderr
            assert "0 Error(s)" in report and "0 warning(s) and error(s)" in report, report[-1500:]
            assert "Simulation finished successfully" in report
        run = _fmusim(fmu, workdir, stop, *fmusim_args)
        assert run.returncode == 0, (run.returncode, run.stdout[-2000:], run.stderr[-2000:])
    if fmi_version == 2:
        header, data = read_csv(workdir / "check.csv")
        out["fmuCheck"] = dict(zip(header, data.T))
    header, data = read_csv(workdir / "sim.csv")
    out["fmusim"] = dict(zip(header, data.T))
    return out


@needs_tools
def test_c_hosts_load_and_simulate_the_plant(native_fmu, native_fmu3, tmp_path):
    """fmuCheck and fmusim load, check and simulate both FMUs with no Python in their
    environment, 10 times each without an abort; fmusim's step response equals the core's
    (1 V on A1 from t = 0, 1 s at 1 ms)."""
    n = 1000
    u = np.zeros((n, 20))
    u[:, 0] = 1.0
    want = stepper_reference(reference_table(), u, [H] * n)
    for fmu, version in ((native_fmu, 2), (native_fmu3, 3)):
        got = check_in_hosts(fmu, tmp_path / f"fmi{version}", 10, version,
                             fmusim_args=("--start-value", "v_A1", "1"))
        sim = got["fmusim"]
        assert np.allclose(sim["time"][1:], np.arange(1, n + 1) * H, rtol=0, atol=1e-12)
        for j, name in enumerate(OUTPUTS):
            peak = np.max(np.abs(want[:, j]))
            assert np.max(np.abs(sim[name][1:] - want[:, j])) <= 1e-12 * max(peak, 1e-300), name
        if version == 2:
            # fmuCheck with its default start values: the plant at rest stays at rest.
            assert all(np.all(got["fmuCheck"][name] == 0.0) for name in OUTPUTS)


@pytest.mark.slow
def test_cross_compiled_binaries(tmp_path):
    """With ziglang installed, the build adds win64 and darwin binaries that export the
    FMI functions (a PE DLL, a universal Mach-O of x86_64 and arm64)."""
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.build_scripts.native import fmu_platforms
    from avis.build_scripts.native.compiler import zig_available

    if not zig_available():
        pytest.skip("ziglang is not installed")
    fmu2 = build_plant_fmu(None, tmp_path / "P2.fmu", cross=True)
    fmu3 = build_plant_fmu(None, tmp_path / "P3.fmu", fmi_version=3, cross=True)
    assert fmu_platforms(fmu2) == ["darwin64", "linux64", "win64"]
    assert fmu_platforms(fmu3) == ["aarch64-darwin", "x86_64-darwin", "x86_64-linux",
                                   "x86_64-windows"]
    with zipfile.ZipFile(fmu2) as zf:
        dll = zf.read("binaries/win64/IsolationTable.dll")
        dylib = zf.read("binaries/darwin64/IsolationTable.dylib")
    assert dll[:2] == b"MZ" and b"fmi2DoStep" in dll
    assert dylib[:4] == bytes.fromhex("cafebabe") and int.from_bytes(dylib[4:8], "big") == 2
    assert b"_fmi2DoStep" in dylib
    with zipfile.ZipFile(fmu3) as zf:
        arm = zf.read("binaries/aarch64-darwin/IsolationTable.dylib")
    assert arm[:4] == bytes.fromhex("cffaedfe") and b"_fmi3DoStep" in arm


def test_interfaces_doc_is_current(native_fmu):
    from avis.build_scripts.interfaces_doc import interfaces_markdown

    committed = ROOT / "docs" / "interfaces.md"
    assert committed.read_text(encoding="utf-8") == interfaces_markdown(native_fmu), (
        "docs/interfaces.md is stale: run python -m avis.build_scripts.interfaces_doc")


def test_cli_build_reports_platforms_and_structural_parameters(tmp_path, capsys):
    from avis.cli import main

    assert main(["build", "--out", str(tmp_path / "P.fmu"), "--fmi-version", "3",
                 "--no-cross"]) == 0
    out = capsys.readouterr().out
    assert "FMI 3.0, native; binaries: x86_64-linux" in out
    assert "structural parameters (fixed at build time): L1, L2, L3" in out
    assert shutil.which("cc")  # the build above used the system compiler
    assert main(["build", "--backend", "pythonfmu", "--fmi-version", "3", "--out",
                 str(tmp_path / "X.fmu")]) == 2
    assert "builds FMI 2.0 only" in capsys.readouterr().err


def test_fmi3_errors_state_and_steps(native_fmu3):
    """The FMI 3.0 FMU through fmpy's FMU3Slave: fmi3Error naming a bad value, the same
    steps as the Python contract, and a serialized state that continues exactly."""
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(native_fmu3))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    messages = []
    s = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(native_fmu3)),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fmi3")
    s.instantiate(logMessage=lambda env, status, category, message:
                  messages.append((status, message.decode())))
    s.enterInitializationMode(startTime=0.0)
    with pytest.raises(FMICallException) as info:
        s.setFloat64([vr["ks"]], [-math.inf])
    assert info.value.status == 3
    assert any("ks = -inf is not a finite number" in m for _, m in messages), messages
    s.setFloat64([vr["ks"]], [-1.0])
    with pytest.raises(FMICallException):
        s.exitInitializationMode()
    assert any("parameter ks = -1.0 is not physical" in m for _, m in messages), messages
    s.setFloat64([vr["ks"]], [11300.0])
    s.exitInitializationMode()
    n = 200
    u = random_inputs(n, 4)
    ins, outs = [vr[x] for x in INPUTS], [vr[x] for x in OUTPUTS]
    rows = []
    for k in range(n):
        if k == 100:
            blob = s.serializeFMUState(s.getFMUState())
        s.setFloat64(ins, u[k].tolist())
        s.doStep(k * H, H)
        rows.append(s.getFloat64(outs))
    assert s.getFloat64([vr["time"]])[0] == pytest.approx(n * H, abs=1e-12)
    assert_close_to_peak(np.array(rows), stepper_reference(reference_table(), u, [H] * n),
                         1e-12, OUTPUTS)
    s.setFMUState(s.deserializeFMUState(blob))
    again = []
    for k in range(100, n):
        s.setFloat64(ins, u[k].tolist())
        s.doStep(k * H, H)
        again.append(s.getFloat64(outs))
    assert np.array_equal(np.array(again), np.array(rows[100:]))
    s.terminate()
    s.freeInstance()


def test_the_binary_cache_key_names_zig_not_the_interpreter_that_runs_it(tmp_path, monkeypatch):
    """The compile cache (build_scripts.native.compiler) is keyed by the command and the
    sources. The command runs zig through the current interpreter (python -m ziglang),
    whose path differs between virtual environments; the key names the ziglang version
    instead, so two clones share entries, and another zig is another entry."""
    import sys

    from avis.build_scripts.native import compiler

    (tmp_path / "a.c").write_text("int f(void) { return 1; }\n")
    src, out = [tmp_path / "a.c"], tmp_path / "a.so"
    target = next(t for t in compiler.TARGETS if t.key == "windows")
    cmd = compiler._command(target, src, tmp_path, out, True)
    assert cmd[0] == sys.executable
    key = compiler._cache_key(cmd, src, tmp_path, out)
    other_venv = ["/elsewhere/.venv/bin/python", *cmd[1:]]
    monkeypatch.setattr(sys, "executable", "/elsewhere/.venv/bin/python")
    assert compiler._cache_key(other_venv, src, tmp_path, out) == key
    monkeypatch.setattr(compiler, "_zig_version", lambda: "0.0.1")
    assert compiler._cache_key(other_venv, src, tmp_path, out) != key
    (tmp_path / "a.c").write_text("int f(void) { return 2; }\n")
    monkeypatch.undo()
    assert compiler._cache_key(cmd, src, tmp_path, out) != key
