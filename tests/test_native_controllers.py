"""Native controller FMUs (passive, SISO, MIMO, generic LTI; FMI 2 and 3) against the laws'
exact discretisation, the pythonfmu backend, two C hosts without Python, and in closed
loop with the plant in the avis master.

Ground truth: :class:`avis.controllers.laws.ZohStep` of the law's (Ac, Bc, Cc, Dc)
(another realisation than the descriptor form the C code steps), the pythonfmu FMUs, and
the independent hosts of ../shared/tools.
"""

from __future__ import annotations

import csv
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from avis.controllers import laws
from avis.controllers.build import build_controller_fmu, controller_spec
from avis.controllers.contract import CONTROLLER_INPUTS, CONTROLLER_OUTPUTS, check_controller_fmu
from avis.controllers.design import mimo_design, passive_design, siso_design
from avis.physics import TableModel, reference_table

from support import fmi2_slave
from test_native_plant import TOOLS, check_in_hosts, needs_tools

H = 1e-3
KINDS = ("passive", "siso", "mimo", "lti")


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    """What each kind is built from: the designs, and a stable 4-state LTI law with
    feedthrough in an .npz."""
    model = TableModel(reference_table())
    rng = np.random.default_rng(4)
    A = -np.diag([30.0, 60.0, 90.0, 150.0]) + 5.0 * rng.normal(size=(4, 4))
    law = tmp_path_factory.mktemp("law") / "law.npz"
    np.savez(law, A=A, B=rng.normal(size=(4, 8)), C=rng.normal(size=(8, 4)),
             D=0.01 * rng.normal(size=(8, 8)))
    return {"passive": passive_design(model), "siso": siso_design(model),
            "mimo": mimo_design(model), "lti": law}


@pytest.fixture(scope="module")
def native(sources, tmp_path_factory):
    folder = tmp_path_factory.mktemp("native_controllers")
    return {(kind, v): build_controller_fmu(src, folder / f"{kind}_{v}.fmu", fmi_version=v,
                                            cross=False)
            for kind, src in sources.items() for v in (2, 3)}


@pytest.fixture(scope="module")
def pythonfmu(sources, tmp_path_factory):
    folder = tmp_path_factory.mktemp("pythonfmu_controllers")
    return {kind: build_controller_fmu(src, folder / f"{kind}.fmu", backend="pythonfmu")
            for kind, src in sources.items()}


def drive(n: int, seed: int = 2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * H
    return (0.02 * np.sin(2 * np.pi * 9.0 * t)[:, None] * rng.normal(size=8)
            + 0.005 * rng.normal(size=(n, 8)))


def zoh_reference(source, u: np.ndarray) -> np.ndarray:
    Ac, Bc, Cc, Dc = controller_spec(source).matrices()
    step = laws.ZohStep(Ac, Bc, Cc, Dc)
    S = step.step_matrix(H)
    x, out = np.zeros(Ac.shape[0]), []
    for row in u:
        new = S @ np.concatenate([x, row])
        x, y = new[:Ac.shape[0]], new[Ac.shape[0]:]
        out.append(y)
    return np.array(out)


def run_fmu2(fmu: Path, u: np.ndarray, parameters=None) -> np.ndarray:
    s, vr = fmi2_slave(fmu, "c")
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    if parameters:
        s.setReal([vr[k] for k in parameters], list(parameters.values()))
    s.exitInitializationMode()
    ins, outs = [vr[n] for n in CONTROLLER_INPUTS], [vr[n] for n in CONTROLLER_OUTPUTS]
    rows = []
    for k, row in enumerate(u):
        s.setReal(ins, row.tolist())
        s.doStep(k * H, H)
        rows.append(s.getReal(outs))
    s.terminate()
    s.freeInstance()
    return np.array(rows)


def close_to_peak(got, want, rel) -> float:
    peak = np.max(np.abs(want), axis=0)
    err = np.max(np.abs(got - want), axis=0)
    if not np.any(peak):
        assert np.all(err == 0.0)
        return 0.0
    ratio = float(np.max(err[peak > 0] / peak[peak > 0]))
    assert ratio <= rel and np.all(err[peak == 0] == 0.0), ratio
    return ratio


# --------------------------------------------------------------------------- structure
@pytest.mark.parametrize("kind", KINDS)
def test_validates_and_keeps_the_gains_settable(kind, native, pythonfmu):
    ref = {v.name: v for v in read_model_description(str(pythonfmu[kind])).modelVariables}
    for v in (2, 3):
        fmu = native[(kind, v)]
        assert validate_fmu(str(fmu)) == []
        md = read_model_description(str(fmu))
        got = {x.name: x for x in md.modelVariables if x.causality != "independent"}
        assert list(got) == list(ref)
        for name, x in got.items():
            r = ref[name]
            assert (x.valueReference, x.causality, x.variability, x.unit, x.description) == \
                   (r.valueReference, r.causality, r.variability, r.unit, r.description), name
            if x.causality == "parameter":
                assert float(x.start) == float(r.start), name
        assert all(u.dependencies == [] for u in md.outputs)
        with zipfile.ZipFile(fmu) as zf:
            assert "resources/controller.npz" in zf.namelist()
    if kind == "siso":
        assert [n for n in ref if ref[n].causality == "parameter"][-1] == "wc"


@pytest.mark.parametrize("kind", KINDS)
def test_check_controller_passes(kind, native):
    problems = check_controller_fmu(native[(kind, 2)])
    assert [p for p in problems if p.severity == "error"] == [], problems


# --------------------------------------------------------------------------- the law
@pytest.mark.parametrize("kind", KINDS)
def test_native_equals_the_zoh_law_and_the_pythonfmu_fmu(kind, sources, native, pythonfmu):
    """Same inputs, same steps: the native FMU (descriptor form, C) equals the exact ZOH
    step of (Ac, Bc, Cc, Dc) and the pythonfmu FMU within 1e-12 of each output's peak."""
    u = drive(800)
    got = run_fmu2(native[(kind, 2)], u)
    close_to_peak(got, zoh_reference(sources[kind], u), 1e-12)
    close_to_peak(got, run_fmu2(pythonfmu[kind], u), 1e-12)
    if kind == "passive":
        assert np.all(got == 0.0)


def test_gains_set_before_initialisation_are_used(sources, native, tmp_path):
    """Every SISO gain is a parameter: setting them equals a FMU built from the changed
    design (and not the original one)."""
    design = sources["siso"]
    values = {"kp_A1": 2.0 * design.parameters()["kp_A1"], "kd_A5": 0.5 * design.parameters()["kd_A5"],
              "wc": 1.3 * design.parameters()["wc"]}
    changed = controller_spec(design)
    names = [p[0] for p in changed.parameters]
    changed.parameter_values = [values.get(n, v) for n, v in zip(names, changed.parameter_values)]
    Ac, Bc, Cc, Dc = changed.matrices()
    u = drive(600, seed=8)
    got = run_fmu2(native[("siso", 2)], u, values)
    S = laws.ZohStep(Ac, Bc, Cc, Dc).step_matrix(H)
    x, want = np.zeros(Ac.shape[0]), []
    for row in u:
        new = S @ np.concatenate([x, row])
        x = new[:Ac.shape[0]]
        want.append(new[Ac.shape[0]:])
    close_to_peak(got, np.array(want), 1e-12)
    assert np.max(np.abs(got - run_fmu2(native[("siso", 2)], u))) > 1e-3 * np.max(np.abs(got))


def test_bad_gain_is_an_error_naming_it(native):
    from fmpy.fmi1 import FMICallException

    messages = []
    s, vr = fmi2_slave(native[("siso", 2)], "bad", messages)
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.setReal([vr["wc"]], [-1.0])
    with pytest.raises(FMICallException) as info:
        s.exitInitializationMode()
    assert info.value.status == 3
    assert any("parameter wc = -1.0 is not physical: must be positive" in m
               for st, m in messages if st == 3), messages
    s.freeInstance()


# --------------------------------------------------------------------------- C hosts
def write_input_csv(path: Path, u: np.ndarray) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *CONTROLLER_INPUTS])
        for k, row in enumerate(u):
            w.writerow([repr(k * H), *map(repr, row.tolist())])


@needs_tools
@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_c_hosts_load_and_simulate_each_controller(kind, sources, native, tmp_path):
    """fmuCheck (FMI 2) and fmusim (FMI 2 and 3), 10 runs each with no Python in the
    environment, no abort, no error; fmusim driven by an input file equals the ZOH law."""
    n = 500
    u = drive(n + 1, seed=5)
    inputs = tmp_path / "in.csv"
    write_input_csv(inputs, u)
    want = zoh_reference(sources[kind], u[:n])
    for v in (2, 3):
        got = check_in_hosts(native[(kind, v)], tmp_path / f"fmi{v}", 10, v,
                             fmusim_args=("--input-file", str(inputs)),
                             fmucheck_args=("-i", str(inputs)), stop=n * H)
        sim = got["fmusim"]
        y = np.column_stack([sim[name] for name in CONTROLLER_OUTPUTS])[1:n + 1]
        close_to_peak(y, want, 1e-12)
        if v == 2:
            check = got["fmuCheck"]
            yc = np.column_stack([check[name] for name in CONTROLLER_OUTPUTS])[1:n + 1]
            close_to_peak(yc, want, 1e-12)
    assert TOOLS is not None


# --------------------------------------------------------------------------- closed loop
@pytest.mark.slow
@pytest.mark.parametrize("kind", KINDS)
def test_closed_loop_native_equals_pythonfmu(kind, native, pythonfmu, tmp_path_factory):
    """Plant + controller in the avis master under random base motion, 2 s at 1 ms: the
    native pair records what the pythonfmu pair records, within 1e-12 of each signal's
    peak."""
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.harness.master import run
    from avis.harness.transmissibility import closed_loop_system, vertical_test_motion

    folder = tmp_path_factory.mktemp(f"loop_{kind}")
    plants = {"native": build_plant_fmu(None, folder / "native.fmu", cross=False),
              "pythonfmu": build_plant_fmu(None, folder / "py.fmu", backend="pythonfmu")}
    motion = vertical_test_motion(2.0, H, seed=3)
    signal = np.column_stack([motion.position[:, 2], motion.rate[:, 2]])
    # vertical base motion: the vertical signals (horizontal ones are rounding noise, ~1e-18)
    record = ["plant.disp_M1_z", "plant.acc1", "plant.acc3", "controller.v_A1", "controller.v_A3"]
    results = {}
    for backend, controller in (("native", native[(kind, 2)]), ("pythonfmu", pythonfmu[kind])):
        system = closed_loop_system(plants[backend], controller)
        system = system.with_signals({system.external_inputs[0].targets: signal})
        results[backend] = run(system, 2.0, H, record=record, progress=False)
    for name in record:
        a, b = results["native"][name], results["pythonfmu"][name]
        peak = np.max(np.abs(b))
        if peak == 0.0:
            assert np.all(a == 0.0), name
        else:
            assert np.max(np.abs(a - b)) <= 1e-12 * peak, name


def test_cli_builds_fmi3_and_python_controllers(tmp_path, capsys):
    from avis.cli import main

    out3 = tmp_path / "S3.fmu"
    assert main(["build-controller", "--kind", "siso", "--fmi-version", "3", "--out", str(out3),
                 "--no-cross"]) == 0
    assert "FMI 3.0, native; binaries: x86_64-linux" in capsys.readouterr().out
    assert read_model_description(str(out3)).fmiVersion == "3.0"
    law = tmp_path / "avis_user_gain.py"
    law.write_text(USER_LAW, encoding="utf-8")
    out = tmp_path / "UserGain.fmu"
    assert main(["build-controller", "--python", str(law), "--out", str(out)]) == 0
    assert validate_fmu(str(out)) == []
    md = read_model_description(str(out))
    assert {u.variable.name for u in md.initialUnknowns} == set(CONTROLLER_OUTPUTS)
    assert {v.name: v.unit for v in md.modelVariables}["acc1"] == "m/s2"
    problems = check_controller_fmu(out)
    assert [p for p in problems if p.severity == "error"] == [], problems


USER_LAW = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class UserGain(Fmi2Slave):
    """v_Ai after a step = -0.1 V per m/s2 of acc_i held over it (a user's own law)."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for i in range(1, 9):
            setattr(self, f"acc{i}", 0.0)
            setattr(self, f"v_A{i}", 0.0)
            self.register_variable(Real(f"acc{i}", causality=Fmi2Causality.input))
        for i in range(1, 9):
            self.register_variable(Real(f"v_A{i}", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        for i in range(1, 9):
            setattr(self, f"v_A{i}", -0.1 * getattr(self, f"acc{i}"))
        return True
'''
