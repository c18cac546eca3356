"""The pythonfmu plant FMU (``avis build --backend pythonfmu``) through real importers
(fmpy and libcosim) against the physics core; tests/test_native_plant.py holds the native
FMU to the same references and to this one.

Ground truth is the core's continuous model (TableModel.frequency_response and
transmissibility, or its A and B matrices) or hand formulas; the FMU's own code path
(expm of the augmented system, stacked output matrix) is never reused as the reference.
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.validation import validate_fmu

from avis.physics import (Response, TableModel, ramp_hold_step, reference_table,
                          table_from_dict, table_to_toml)

H = 1e-3  # s, the communication step of the checks
FREQUENCIES = (2.5, 5.0, 10.0, 20.0)  # Hz, the paper's band
# The slowest pole of the reference table decays at 6.74 1/s: after 2 s the start
# transient is below 1.4e-6 of its initial size, far under the 0.1 dB (1.2 %) tolerance.
SETTLE = 2.0  # s
WINDOW = 0.4  # s: whole periods at every frequency (1, 2, 4, 8) and whole samples
DB_TOLERANCE = 0.1  # dB, the tolerance
DEG_TOLERANCE = 1.0  # degree, the tolerance

# Table 1 of the paper: (test, voltage weights, response point, axis).
TABLE1_PAIRS = [
    (1, {"A1": 1}, "M1", "z"), (2, {"A2": 1}, "M1", "z"),
    (3, {"A3": 1}, "M1", "z"), (4, {"A4": 1}, "M1", "z"),
    (5, {"A1": 1, "A2": 1, "A3": -1, "A4": -1}, "M3", "z"),
    (6, {"A1": 1, "A4": 1, "A2": -1, "A3": -1}, "M2", "z"),
    (7, {"A1": 1, "A4": 1, "A2": -1, "A3": -1}, "M1", "x"),
    (8, {"A5": 1}, "M1", "x"), (9, {"A6": 1}, "M1", "x"),
    (10, {"A7": 1}, "M1", "x"), (11, {"A8": 1}, "M1", "x"),
    (12, {"A5": 1, "A7": 1}, "M3", "x"),
]


# --------------------------------------------------------------------------- fmpy helpers
class Plant:
    """One FMU instance through fmpy, with every log message captured."""

    _unzipped: dict[Path, str] = {}

    def __init__(self, fmu: Path, name: str, parameters: dict[str, float] | None = None,
                 start_inputs: dict[str, float] | None = None, initialize: bool = True):
        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages: list[tuple[int, str]] = []
        if fmu not in Plant._unzipped:
            Plant._unzipped[fmu] = extract(str(fmu))
        self._callbacks = fmi2CallbackFunctions()
        self._logger = fmi2CallbackLoggerTYPE(
            lambda env, inst, status, cat, msg: self.messages.append((status, msg.decode())))
        self._callbacks.logger = self._logger
        from fmpy import calloc, free
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=Plant._unzipped[fmu],
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set({**(parameters or {}), **(start_inputs or {})})
        if initialize:
            self.fmu.exitInitializationMode()

    def set(self, values: dict[str, float]) -> None:
        if values:
            self.fmu.setReal([self.vr[n] for n in values], [float(v) for v in values.values()])

    def get(self, names: list[str]) -> list[float]:
        return self.fmu.getReal([self.vr[n] for n in names])

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def sine_dwell_fmpy(plant: Plant, drive: dict[str, float], output: str, f: float,
                    h: float = H) -> complex:
    """Complex amplitude per volt of ``output`` sampled at t_{k+1} when the drive
    pattern carries v_k = cos(2 pi f t_k), held over each step (one batched set and one
    get per step, as a master does)."""
    names = [f"v_{a}" for a in drive]
    weights = np.array([drive[a] for a in drive], dtype=float)
    vrs = [plant.vr[n] for n in names]
    out_vr = [plant.vr[output]]
    n_settle, n_window = round(SETTLE / h), round(WINDOW / h)
    w = 2 * np.pi * f
    y = np.empty(n_window)
    for k in range(n_settle + n_window):
        plant.fmu.setReal(vrs, (weights * math.cos(w * k * h)).tolist())
        plant.fmu.doStep(k * h, h)
        value = plant.fmu.getReal(out_vr)[0]
        if k >= n_settle:
            y[k - n_settle] = value
    t = (np.arange(n_settle, n_settle + n_window) + 1) * h  # samples are at t_{k+1}
    return single_bin(y, t, w)


def single_bin(y: np.ndarray, t: np.ndarray, w: float) -> complex:
    """Complex amplitude of the cos(w t) component: exact for a sampled sine over
    whole periods (the sampled sinusoids are orthogonal there)."""
    return complex(2.0 / len(y) * np.sum(y * np.exp(-1j * w * t)))


def zoh_expectation(model: TableModel, drive: dict[str, float], response: Response,
                    f: float, h: float = H, images: int = 20) -> complex:
    """What a sampled output sees of the continuous X/V when the drive is cos(w t_k)
    held over each step.

    The staircase of samples of e^{jwt} has, at every w_n = w + n 2 pi/h, the component
    Z(w_n) = (1 - e^{-j w_n h}) / (j w_n h) (the zero-order hold: a half-step delay and
    a sinc). Sampling the response at t_k folds every w_n back onto w, so the sampled
    output is exactly sum_n H(j w_n) Z(w_n). The n != 0 images are ~1e-5 of the n = 0
    term for this low-pass displacement; they are summed anyway (|n| <= 20).
    H is the core's continuous frequency response, not the FMU's discretisation.
    """
    n = np.arange(-images, images + 1)
    fn = f + n / h
    wn = 2 * np.pi * fn
    Z = (1 - np.exp(-1j * wn * h)) / (1j * wn * h)
    return complex(np.sum(model.frequency_response(fn, drive, response) * Z))


def db_deg(measured: complex, expected: complex) -> tuple[float, float]:
    ratio = measured / expected
    return 20 * math.log10(abs(ratio)), math.degrees(math.atan2(ratio.imag, ratio.real))


@pytest.fixture(scope="module")
def model() -> TableModel:
    return TableModel(reference_table())


@pytest.fixture(scope="module")
def plant_fmu(tmp_path_factory) -> Path:
    """The pythonfmu backend's plant (the session fixture of conftest is the native one)."""
    from avis.build_scripts.build_plant import build_plant_fmu

    return build_plant_fmu(None, tmp_path_factory.mktemp("pythonfmu") / "IsolationTable.fmu",
                           backend="pythonfmu")


# --------------------------------------------------------------------------- structure
def test_validates_with_fmpy(plant_fmu):
    assert validate_fmu(str(plant_fmu)) == []


def test_variables_units_and_structure(plant_fmu):
    md = read_model_description(str(plant_fmu))
    by_name = {v.name: v for v in md.modelVariables}
    inputs = ([f"v_A{i}" for i in range(1, 9)]
              + [f"base_{c}" for c in ("x", "y", "z", "phi_x", "phi_y", "phi_z")]
              + [f"base_{c}_dot" for c in ("x", "y", "z", "phi_x", "phi_y", "phi_z")])
    outputs = ([f"acc{i}" for i in range(1, 9)]
               + [f"{q}_M{p}_{a}" for q in ("disp", "acc") for p in (1, 2, 3) for a in "xyz"]
               + ["x", "y", "z", "phi_x", "phi_y", "phi_z"])
    parameters = (["m", "Ixx", "Iyy", "Izz"] + [f"L{i}" for i in range(1, 7)]
                  + ["ks", "kt", "kr"] + [f"d{i}" for i in range(1, 7)]
                  + [f"e{i}" for i in range(1, 9)])
    assert [v.name for v in md.modelVariables if v.causality == "input"] == inputs
    assert [v.name for v in md.modelVariables if v.causality == "output"] == outputs
    assert [v.name for v in md.modelVariables if v.causality == "parameter"] == parameters
    for v in md.modelVariables:
        assert v.description, v.name
        assert v.unit, v.name
    assert by_name["acc1"].unit == "m/s2" and by_name["base_phi_x_dot"].unit == "rad/s"
    assert by_name["Ixx"].unit == "kg.m2" and by_name["d4"].unit == "N.m.s/rad"
    assert by_name["ks"].variability == "fixed" and float(by_name["ks"].start) == 11300.0
    # Outputs change only in doStep: no direct feedthrough, so no algebraic loop with
    # a controller.
    assert all(u.dependencies == [] for u in md.outputs)
    assert {u.variable.name for u in md.initialUnknowns} == set(outputs)


def test_embedded_physics_has_hashed_names_and_no_avis_import(plant_fmu):
    with zipfile.ZipFile(plant_fmu) as zf:
        names = zf.namelist()
        module = zf.read("resources/slavemodule.txt").decode().strip()
        source = zf.read(f"resources/{module}.py").decode()
    assert module.startswith("avis_isolation_table_") and len(module) == len("avis_isolation_table_") + 8
    packages = {n.split("/")[1] for n in names if n.startswith("resources/avis_physics_")}
    assert len(packages) == 1
    (package,) = packages
    assert f'PHYSICS_PACKAGE = "{package}"' in source
    assert '"avis.physics"' not in source


def test_runs_where_avis_is_not_importable(plant_fmu, tmp_path):
    """An external tool has no avis: block the import and run the FMU in a fresh process."""
    script = textwrap.dedent(f"""
        import sys
        sys.modules["avis"] = None  # any `import avis...` now raises ImportError
        from fmpy import simulate_fmu
        r = simulate_fmu({str(plant_fmu)!r}, stop_time=0.05, step_size=1e-3,
                         start_values={{"v_A1": 1.0}}, output=["disp_M1_z"])
        assert r["disp_M1_z"][-1] > 0.0, r["disp_M1_z"][-1]
        assert sys.modules["avis"] is None
        print("ok", [m for m in sys.modules if m.startswith("avis")])
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    loaded = run.stdout.split("ok", 1)[1]
    assert "avis_physics_" in loaded and "avis_isolation_table_" in loaded
    assert "'avis." not in loaded


# --------------------------------------------------------------------------- semantics
def test_initial_outputs_and_input_latency(plant_fmu, model):
    """At initialisation: zero state and the start inputs (y = D u0); setting an input
    changes no output until the next doStep."""
    plant = Plant(plant_fmu, "init", start_inputs={"v_A1": 2.0})
    # Hand formula: at rest a force e1 v1 along z at p1 = (L1/2, L2/2, -L3) accelerates
    # that point along z by e1 v1 (1/m + (L2/2)^2/Ixx + (L1/2)^2/Iyy).
    acc1, z, disp = plant.get(["acc1", "z", "disp_M1_z"])
    assert acc1 == pytest.approx(6.59 * 2.0 * (1 / 19.3 + 0.15**2 / 0.340 + 0.174**2 / 0.259),
                                 rel=1e-12)
    assert z == 0.0 and disp == 0.0
    before = plant.get(["acc1", "acc_M1_z", "x"])
    plant.set({"v_A1": -5.0, "base_z": 0.01, "base_z_dot": 0.3})
    assert plant.get(["acc1", "acc_M1_z", "x"]) == before
    plant.fmu.doStep(0.0, H)
    assert plant.get(["acc1"]) != before[:1]
    plant.close()


def test_one_step_matches_hand_integration(plant_fmu, model):
    """First step from rest under a held voltage, against a fine-grained RK4 of the
    core's continuous A, B (independent of the FMU's matrix exponential)."""
    plant = Plant(plant_fmu, "rk4")
    v = np.zeros(20)
    v[0], v[8 + 2], v[14 + 2] = 1.5, 0.002, 0.1  # v_A1, base_z, base_z_dot
    plant.set({"v_A1": v[0], "base_z": v[10], "base_z_dot": v[16]})
    h = 4e-3
    plant.fmu.doStep(0.0, h)
    got = np.array(plant.get(["x", "y", "z", "phi_x", "phi_y", "phi_z", "acc_M1_z"]))
    plant.close()

    def rhs(t, x):
        u = v.copy()
        u[8:14] = v[8:14] + t * v[14:20]  # the base ramp inside the step
        return model.A @ x + model.B @ u

    x, n = np.zeros(12), 400
    dt = h / n
    for i in range(n):
        t = i * dt
        k1 = rhs(t, x)
        k2 = rhs(t + dt / 2, x + dt / 2 * k1)
        k3 = rhs(t + dt / 2, x + dt / 2 * k2)
        k4 = rhs(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    u_end = v.copy()
    u_end[8:14] += h * v[14:20]
    C, D = model.response_row(Response("M1", "z", "acceleration"))
    expected = np.concatenate([x[:6], [C @ x + D @ u_end]])
    # RK4 with 400 sub-steps: error ~ (dt * |lambda|max)^4, far below 1e-9 relative.
    np.testing.assert_allclose(got, expected, rtol=1e-8, atol=1e-14)


def test_variable_step_is_exact(plant_fmu):
    """Steps of 0.5, 1 and 2 ms that never cross a change of the held inputs give the
    fixed 1 ms trajectory at every common point (the discretisation is exact; only
    rounding differs)."""
    rng = np.random.default_rng(7)
    # Voltages change every 2 ms; the base moves at a constant rate.
    n_blocks = 150
    volts = rng.normal(size=(n_blocks, 8))
    rate = 0.02  # m/s
    outputs = ["disp_M1_z", "acc_M2_x", "acc5", "phi_z", "z"]

    def run(pattern_for_block) -> np.ndarray:
        plant = Plant(plant_fmu, "variable")
        t, rows = 0.0, []
        for b in range(n_blocks):
            for h in pattern_for_block(b):
                plant.set({**{f"v_A{i + 1}": volts[b, i] for i in range(8)},
                           "base_z": rate * t, "base_z_dot": rate})
                plant.fmu.doStep(t, h)
                t += h
            rows.append(plant.get(outputs))
        plant.close()
        return np.array(rows)

    fixed = run(lambda b: [1e-3, 1e-3])
    patterns = [[2e-3], [1e-3, 1e-3], [0.5e-3, 0.5e-3, 1e-3], [1e-3, 0.5e-3, 0.5e-3]]
    variable = run(lambda b: patterns[rng.integers(len(patterns))])
    scale = np.max(np.abs(fixed), axis=0)
    assert np.all(scale > 0)
    # expm(2h) and expm(h)^2 differ only by rounding: 1e-9 of each output's range.
    for j, name in enumerate(outputs):
        assert np.max(np.abs(variable[:, j] - fixed[:, j])) <= 1e-9 * scale[j], name


# --------------------------------------------------------------------------- frequency responses
def _check_pair(model, measure, pair, f):
    test, drive, point, axis = pair
    response = Response(point, axis, "displacement")
    measured = measure(drive, f"disp_{point}_{axis}", f)
    expected = zoh_expectation(model, drive, response, f)
    return db_deg(measured, expected)


def test_zero_order_hold_is_visible(plant_fmu, model):
    """The hold-aware reference is not a formality: against the bare continuous X/V the
    same FMU run is off by the half-step delay, 3.6 degrees at 20 Hz and 1 ms."""
    plant = Plant(plant_fmu, "zoh")
    drive, response = {"A1": 1}, Response("M1", "z", "displacement")
    measured = sine_dwell_fmpy(plant, drive, "disp_M1_z", 20.0)
    plant.close()
    _, naive_deg = db_deg(measured, complex(model.frequency_response([20.0], drive, response)[0]))
    assert naive_deg == pytest.approx(-360 * 20.0 * H / 2, abs=0.05)
    db, deg = db_deg(measured, zoh_expectation(model, drive, response, 20.0))
    assert abs(db) < DB_TOLERANCE and abs(deg) < DEG_TOLERANCE


@pytest.mark.parametrize("pair", [TABLE1_PAIRS[0], TABLE1_PAIRS[4], TABLE1_PAIRS[11]],
                         ids=lambda p: f"test{p[0]}")
def test_sine_dwell_fmpy_quick(plant_fmu, model, pair):
    plant = Plant(plant_fmu, f"quick{pair[0]}")
    for f in FREQUENCIES:
        db, deg = _check_pair(model, lambda d, o, fr: sine_dwell_fmpy(plant, d, o, fr), pair, f)
        assert abs(db) < DB_TOLERANCE and abs(deg) < DEG_TOLERANCE, (pair[0], f, db, deg)
    plant.close()


@pytest.mark.slow
def test_sine_dwell_fmpy_all_twelve_pairs(plant_fmu, model):
    errors = []
    for pair in TABLE1_PAIRS:
        plant = Plant(plant_fmu, f"dwell{pair[0]}")
        for f in FREQUENCIES:
            db, deg = _check_pair(model, lambda d, o, fr: sine_dwell_fmpy(plant, d, o, fr), pair, f)
            errors.append((pair[0], f, db, deg))
        plant.close()
    worst_db = max(abs(e[2]) for e in errors)
    worst_deg = max(abs(e[3]) for e in errors)
    print(f"fmpy, 12 pairs x {len(FREQUENCIES)} frequencies: max {worst_db:.2e} dB, "
          f"{worst_deg:.2e} deg")
    bad = [e for e in errors if abs(e[2]) >= DB_TOLERANCE or abs(e[3]) >= DEG_TOLERANCE]
    assert not bad, bad


def sine_dwell_libcosim(fmu: Path, drive: dict[str, float], output: str, f: float,
                        h: float = H) -> complex:
    """The same dwell through libcosim: an override manipulator sets the voltages
    before each step, a last-value observer reads the output after it."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)  # libcosim's debug log floods the test output
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    execution = CosimExecution.from_step_size(round(h * 1e9))
    slave = CosimLocalSlave(fmu_path=str(fmu), instance_name="plant")
    index = execution.add_local_slave(slave)
    manipulator = CosimManipulator.create_override()
    observer = CosimObserver.create_last_value()
    assert execution.add_manipulator(manipulator) is not False
    assert execution.add_observer(observer) is not False
    vrs = [vr[f"v_{a}"] for a in drive]
    weights = np.array([drive[a] for a in drive], dtype=float)
    n_settle, n_window = round(SETTLE / h), round(WINDOW / h)
    w = 2 * np.pi * f
    y = np.empty(n_window)
    for k in range(n_settle + n_window):
        assert manipulator.slave_real_values(index, vrs, (weights * math.cos(w * k * h)).tolist())
        assert execution.step(1)
        if k >= n_settle:
            y[k - n_settle] = observer.last_real_values(index, [vr[output]])[0]
    t = (np.arange(n_settle, n_settle + n_window) + 1) * h
    return single_bin(y, t, w)


@pytest.mark.parametrize("pair", [TABLE1_PAIRS[0], TABLE1_PAIRS[5], TABLE1_PAIRS[8],
                                  TABLE1_PAIRS[11]], ids=lambda p: f"test{p[0]}")
def test_sine_dwell_libcosim(plant_fmu, model, pair):
    for f in FREQUENCIES:
        db, deg = _check_pair(model, lambda d, o, fr: sine_dwell_libcosim(plant_fmu, d, o, fr),
                              pair, f)
        assert abs(db) < DB_TOLERANCE and abs(deg) < DEG_TOLERANCE, (pair[0], f, db, deg)


# --------------------------------------------------------------------------- transmissibility
def base_dwell(plant: Plant, f: float, h: float, amplitude: float = 1e-3) -> complex:
    """disp_M1_z per unit base_z when base_z = A cos(w t_k), base_z_dot = -A w sin(w t_k)."""
    w = 2 * np.pi * f
    vrs = [plant.vr["base_z"], plant.vr["base_z_dot"]]
    out = [plant.vr["disp_M1_z"]]
    n_settle, n_window = round(SETTLE / h), round(WINDOW / h)
    y = np.empty(n_window)
    for k in range(n_settle + n_window):
        t = k * h
        plant.fmu.setReal(vrs, [amplitude * math.cos(w * t), -amplitude * w * math.sin(w * t)])
        plant.fmu.doStep(t, h)
        if k >= n_settle:
            y[k - n_settle] = plant.fmu.getReal(out)[0]
    t = (np.arange(n_settle, n_settle + n_window) + 1) * h
    return single_bin(y, t, w) / amplitude


def ramp_hold_transmissibility(model: TableModel, f: float, h: float, images: int = 20) -> complex:
    """The transmissibility a sampled output sees when the base is the FMU's ramp hold
    of samples of e^{jwt}: position e^{jw t_k}(1 + jw tau) and rate jw e^{jw t_k} for
    tau in [0, h). At each w_n = w + n 2 pi/h the position has the component
    P_n = (1/h) int_0^h (1 + jw tau) e^{-j w_n tau} dtau and the rate jw Z(w_n);
    sampling folds every w_n back onto w. Built from the core's A, B_base, B_base_rate."""
    C, _ = model.response_row(Response("M1", "z", "displacement"))
    g = np.eye(6)[2]
    w = 2 * np.pi * f
    total = 0j
    for n in range(-images, images + 1):
        a = 1j * (w + 2 * np.pi * n / h)
        Z = (1 - np.exp(-a * h)) / (a * h)
        tau_term = (1 - np.exp(-a * h) * (1 + a * h)) / (a * a * h)  # (1/h) int tau e^{-a tau}
        P = Z + 1j * w * tau_term
        resolvent = np.linalg.inv(a * np.eye(12) - model.A)
        total += C @ resolvent @ (model.B_base @ g * P + model.B_base_rate @ g * (1j * w * Z))
    return complex(total)


def test_passive_transmissibility_hold_aware(plant_fmu, model):
    """At 1 ms the FMU's vertical transmissibility equals the model's with the base
    ramp hold applied (the held rate delays the damping force by half a step: 0.27 dB
    and 1.4 degrees at 20 Hz, so the bare T(jw) is not the right reference here)."""
    plant = Plant(plant_fmu, "trans1ms")
    for f in FREQUENCIES:
        db, deg = db_deg(base_dwell(plant, f, H), ramp_hold_transmissibility(model, f, H))
        assert abs(db) < DB_TOLERANCE and abs(deg) < DEG_TOLERANCE, (f, db, deg)
    plant.close()


def test_passive_transmissibility_equals_model(plant_fmu, model):
    """At 0.1 ms the hold effects are 100x smaller (0.003 dB, 0.02 degree at 20 Hz), so
    the FMU must give TableModel.transmissibility itself within the issue's tolerance."""
    plant = Plant(plant_fmu, "trans01ms")
    h = 1e-4
    for f in FREQUENCIES:
        expected = complex(model.transmissibility([f], "M1", "z")[0])
        db, deg = db_deg(base_dwell(plant, f, h), expected)
        assert abs(db) < DB_TOLERANCE and abs(deg) < DEG_TOLERANCE, (f, db, deg)
    plant.close()


# --------------------------------------------------------------------------- several FMUs in one process
GAIN_SLAVE = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class AvisTestDoubler(Fmi2Slave):
    """y after a step is twice the input held over it."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y = 2.0 * self.u
        return True
'''


@pytest.fixture(scope="module")
def doubler_fmu(tmp_path_factory) -> Path:
    from pythonfmu import FmuBuilder

    src = tmp_path_factory.mktemp("doubler_src") / "avis_test_doubler_slave.py"
    src.write_text(GAIN_SLAVE)
    saved = list(sys.path)
    try:
        return FmuBuilder.build_FMU(src, dest=tmp_path_factory.mktemp("doubler"))
    finally:
        sys.path[:] = saved
        sys.modules.pop("avis_test_doubler_slave", None)


def core_trajectory(table, inputs: np.ndarray, h: float, responses: list[Response]) -> np.ndarray:
    """Reference outputs from the core alone: exact steps x+ = Phi x + G u and outputs
    y = C x + D u_end at each step's end."""
    model = TableModel(table)
    step = ramp_hold_step(model.A, model.B_voltage, model.B_base, model.B_base_rate, h)
    C, D = model.output_matrices(responses)
    x, out = np.zeros(12), []
    for u in inputs:
        x = step.Phi @ x + step.G @ u
        u_end = u.copy()
        u_end[8:14] += h * u[14:20]
        out.append(C @ x + D @ u_end)
    return np.array(out)


def test_two_plants_and_another_pythonfmu_interleaved(plant_fmu, doubler_fmu):
    stiff = reference_table().with_parameters(ks=2 * 11300.0, d3=100.0)
    a = Plant(plant_fmu, "plantA")
    b = Plant(plant_fmu, "plantB", parameters={"ks": 2 * 11300.0, "d3": 100.0})
    c = Plant(doubler_fmu, "doubler")
    n = 600
    t = np.arange(n) * H
    ua, ub = np.zeros((n, 20)), np.zeros((n, 20))
    ua[:, 0] = np.sin(2 * np.pi * 7 * t)  # A1 on plant A
    ub[:, 10] = 1e-3 * np.sin(2 * np.pi * 11 * t)  # base z on plant B, with its rate
    ub[:, 16] = 1e-3 * 2 * np.pi * 11 * np.cos(2 * np.pi * 11 * t)
    names = ["disp_M1_z", "acc_M3_z", "acc1"]
    ya, yb, yc = [], [], []
    for k in range(n):
        a.set({"v_A1": ua[k, 0]})
        c.set({"u": float(k)})
        b.set({"base_z": ub[k, 10], "base_z_dot": ub[k, 16]})
        a.fmu.doStep(t[k], H)
        c.fmu.doStep(t[k], H)
        b.fmu.doStep(t[k], H)
        ya.append(a.get(names))
        yc.append(c.get(["y"])[0])
        yb.append(b.get(names))
    for p in (a, b, c):
        p.close()
    responses = [Response("M1", "z"), Response("M3", "z", "acceleration"),
                 Response("acc1", None, "acceleration")]
    ref_a = core_trajectory(reference_table(), ua, H, responses)
    ref_b = core_trajectory(stiff, ub, H, responses)
    for got, ref in ((ya, ref_a), (yb, ref_b)):
        got = np.array(got)
        # Same exact step computed two ways (stacked matrix vs. step then outputs):
        # rounding only, 1e-9 of each output's range.
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))
    assert yc == [2.0 * k for k in range(n)]


# --------------------------------------------------------------------------- bad values
def test_non_physical_parameter_is_fatal_and_named(plant_fmu):
    for name, value in (("ks", -1.0), ("m", 0.0)):
        plant = Plant(plant_fmu, f"bad_{name}", parameters={name: value}, initialize=False)
        with pytest.raises(FMICallException) as info:
            plant.fmu.exitInitializationMode()
        # pythonfmu 0.7 maps any Python exception to fmi2Fatal (no fmi2Error from Python).
        assert info.value.status == 4
        text = " ".join(m for s, m in plant.messages if s == 4)
        assert f"parameter {name} = {value!r}" in text, plant.messages
        # No further call: after fmi2Fatal the FMI standard allows none, and pythonfmu
        # has already released its Python instance.


@pytest.mark.parametrize("name, value", [("base_z", math.nan), ("v_A3", math.inf),
                                         ("ks", -math.inf)])
def test_non_finite_value_is_fatal_and_named(plant_fmu, name, value):
    # Parameters are settable only before initialisation ends.
    plant = Plant(plant_fmu, f"nan_{name}", initialize=name != "ks")
    with pytest.raises(FMICallException) as info:
        plant.set({"v_A1": 1.0, name: value})
    assert info.value.status == 4
    text = " ".join(m for s, m in plant.messages if s == 4)
    assert f"{name} = {value!r} is not a finite number" in text, plant.messages


def test_parameter_after_initialisation_is_rejected(plant_fmu):
    plant = Plant(plant_fmu, "late_param")
    with pytest.raises(FMICallException):
        plant.set({"kt": 1000.0})
    assert any("kt is a parameter" in m for _, m in plant.messages), plant.messages


def test_importer_survives_a_bad_parameter(plant_fmu, tmp_path):
    """An importer that follows FMI 2.0 (no further call after fmi2Fatal) gets the error
    and its process exits cleanly; fmpy's own simulate_fmu reports it as an exception
    and carries on.

    simulate_fmu also calls fmi2FreeInstance after the fatal status, which FMI 2.0 does
    not allow; pythonfmu 0.7 then releases its Python instance twice and the process
    may abort at interpreter exit ("corrupted double-linked list", seen in about 1 run
    in 3), after the script has finished. Its exit code is therefore not asserted;
    docs/interfaces.md states this."""
    standard = textwrap.dedent(f"""
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        md = read_model_description({str(plant_fmu)!r})
        vr = {{v.name: v.valueReference for v in md.modelVariables}}
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract({str(plant_fmu)!r}),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bad")
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.setReal([vr["ks"]], [-1.0])
        try:
            s.exitInitializationMode()
        except Exception as exc:
            print("raised:", exc)
        print("alive")
    """)
    for _ in range(3):  # the abort seen with simulate_fmu is intermittent; this must never
        run = subprocess.run([sys.executable, "-c", standard], capture_output=True, text=True,
                             timeout=120, cwd=tmp_path)
        assert run.returncode == 0, run.stderr
        assert "raised:" in run.stdout and "status 4" in run.stdout and "alive" in run.stdout
    via_fmpy = textwrap.dedent(f"""
        from fmpy import simulate_fmu
        try:
            simulate_fmu({str(plant_fmu)!r}, stop_time=0.01, step_size=1e-3,
                         start_values={{"ks": -1.0}})
        except Exception as exc:
            print("raised:", exc)
        print("alive", flush=True)
    """)
    run = subprocess.run([sys.executable, "-c", via_fmpy], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert "raised:" in run.stdout and "alive" in run.stdout, (run.stdout, run.stderr)


# --------------------------------------------------------------------------- other tables
def test_non_reference_table_builds_and_is_used(tmp_path, model):
    from avis.build_scripts.build_plant import build_plant_fmu

    data = reference_table().to_dict()
    data["name"] = "heavier"
    data["inertia"]["m"] = 25.0
    data["suspension"]["ks"] = 15000.0
    data["point"].append({"name": "M4", "position": [0.0, 0.0, "-L6"]})
    table = table_from_dict(data)
    path = tmp_path / "heavier.toml"
    path.write_text(table_to_toml(table))
    fmu = build_plant_fmu(path, tmp_path / "Heavier.fmu", backend="pythonfmu")
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    by_name = {v.name: v for v in md.modelVariables}
    assert float(by_name["m"].start) == 25.0 and float(by_name["ks"].start) == 15000.0
    assert "disp_M4_z" in by_name
    plant = Plant(fmu, "heavier")
    drive, response = {"A1": 1, "A2": 1, "A3": 1, "A4": 1}, Response("M4", "z")
    measured = sine_dwell_fmpy(plant, drive, "disp_M4_z", 10.0)
    plant.close()
    db, deg = db_deg(measured, zoh_expectation(TableModel(table), drive, response, 10.0))
    assert abs(db) < DB_TOLERANCE and abs(deg) < DEG_TOLERANCE
    # ...and it is not the reference table's response (the mass moved the mode).
    at_m4 = Response((0.0, 0.0, -0.054), "z")  # M4 on the reference table
    ref_db, _ = db_deg(measured, zoh_expectation(model, drive, at_m4, 10.0))
    assert abs(ref_db) > 1.0
