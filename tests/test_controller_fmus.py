"""Controller FMUs through fmpy against python-control and analytic ground truth.

Ground truth is never the FMU's own code path (laws.ZohStep): it is python-control's
``sample_system(..., method="zoh")`` of the design's ``controller_ss`` (scipy's
cont2discrete), the continuous channel law ``SisoDesign.channel_response`` with the
zero-order hold's aliasing sum written out, and the project's analytic sampled loop
``closed_loop_discrete`` for plant + controller in the harness.

Output timing (the contract): the value read after ``doStep`` from t_k to t_{k+1} is
``y_{k+1} = Cd x_{k+1} + Dd u_k`` with u_k the input held over the step.
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import control as ct
import numpy as np
import pytest
import scipy.io
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.validation import validate_fmu

from avis.controllers.build import (ControllerBuildError, ControllerDimensionError,
                                    ControllerFileError, build_controller_fmu)
from avis.controllers.contract import (CONTROLLER_INPUTS, CONTROLLER_OUTPUTS,
                                       check_controller_fmu, contract_names, error_count)
from avis.controllers.design import mimo_design, passive_design, siso_design
from avis.physics import TableModel, reference_table

H = 1e-3  # s
N_STEPS = 300
# Relative to the largest output magnitude: two exact ZOH discretisations (scipy's
# cont2discrete vs the FMU's expm) of the same law agree to rounding, ~1e-13; 1e-9
# leaves room for the 300-step recursion of a stiff MIMO law.
RTOL = 1e-9


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="session")
def model() -> TableModel:
    return TableModel(reference_table())


@pytest.fixture(scope="session")
def designs(model):
    return {"passive": passive_design(model), "siso": siso_design(model),
            "mimo": mimo_design(model)}


@pytest.fixture(scope="session")
def controller_fmus(designs, tmp_path_factory) -> dict[str, Path]:
    """The native controller FMUs (the default backend); tests/test_native_controllers.py
    holds them to the pythonfmu ones."""
    folder = tmp_path_factory.mktemp("controllers")
    return {kind: build_controller_fmu(d, folder / f"{kind}.fmu", cross=False)
            for kind, d in designs.items()}


# --------------------------------------------------------------------------- fmpy helpers
class Slave:
    """One FMU instance through fmpy with its log captured."""

    _unzipped: dict[Path, str] = {}

    def __init__(self, fmu: Path, parameters: dict[str, float] | None = None,
                 initialize: bool = True):
        md = read_model_description(str(fmu))
        self.md = md
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.messages: list[str] = []
        if fmu not in Slave._unzipped:
            Slave._unzipped[fmu] = extract(str(fmu))
        from fmpy import calloc, free
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(
            lambda env, inst, status, cat, msg: self.messages.append(msg.decode()))
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=Slave._unzipped[fmu],
                             modelIdentifier=md.coSimulation.modelIdentifier, instanceName="c")
        self.fmu.instantiate(callbacks=self._callbacks, loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if parameters:
            self.fmu.setReal([self.vr[n] for n in parameters], list(parameters.values()))
        if initialize:
            self.fmu.exitInitializationMode()
        self.in_vr = [self.vr[n] for n in CONTROLLER_INPUTS]
        self.out_vr = [self.vr[n] for n in CONTROLLER_OUTPUTS]

    def drive(self, U: np.ndarray, check_hold: bool = True) -> np.ndarray:
        """Row k of the result is the output read after the step from t_k, input U[k]."""
        Y = np.empty((len(U), len(self.out_vr)))
        for k, u in enumerate(U):
            before = self.fmu.getReal(self.out_vr)
            self.fmu.setReal(self.in_vr, u.tolist())
            if check_hold:  # setting inputs changes no output before doStep
                assert self.fmu.getReal(self.out_vr) == before
            self.fmu.doStep(k * H, H)
            Y[k] = self.fmu.getReal(self.out_vr)
        return Y

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def held_response(sysd: ct.StateSpace, U: np.ndarray) -> np.ndarray:
    """Y[k] = Cd x_{k+1} + Dd u_k, x_0 = 0 (the contract's output timing)."""
    A, B, C, D = (np.asarray(m) for m in (sysd.A, sysd.B, sysd.C, sysd.D))
    x = np.zeros(A.shape[0])
    Y = np.empty((len(U), C.shape[0]))
    for k, u in enumerate(U):
        x = A @ x + B @ u
        Y[k] = C @ x + D @ u
    return Y


def random_inputs(seed: int = 7, n: int = N_STEPS) -> np.ndarray:
    """Accelerations of order 0.1 m/s2, a different random sequence on each input."""
    return 0.1 * np.random.default_rng(seed).standard_normal((n, len(CONTROLLER_INPUTS)))


def assert_response(Y: np.ndarray, expected: np.ndarray) -> None:
    scale = max(np.max(np.abs(expected)), 1e-300)
    np.testing.assert_allclose(Y, expected, rtol=0, atol=RTOL * scale)


# --------------------------------------------------------------------------- exact responses
def test_contract_names_are_the_reference_tables(model):
    assert contract_names(model.table) == (list(CONTROLLER_INPUTS), list(CONTROLLER_OUTPUTS))


@pytest.mark.parametrize("kind", ["passive", "siso", "mimo"])
def test_fmu_equals_zoh_discretisation_of_design(kind, designs, controller_fmus):
    U = random_inputs()
    slave = Slave(controller_fmus[kind])
    try:
        Y = slave.drive(U)
    finally:
        slave.close()
    if kind == "passive":
        assert np.all(Y == 0.0)
        return
    sysd = ct.sample_system(designs[kind].controller_ss(), H, method="zoh")
    expected = held_response(sysd, U)
    assert np.max(np.abs(expected)) > 1e-3  # the check is not vacuous
    assert_response(Y, expected)


def test_fmu_follows_a_variable_step(designs, controller_fmus):
    """Steps of 1, 2.5 and 0.5 ms: each discretised exactly for its own size."""
    steps = [1e-3, 2.5e-3, 0.5e-3] * 20
    U = random_inputs(3, len(steps))
    slave = Slave(controller_fmus["siso"])
    Y, t = [], 0.0
    for h, u in zip(steps, U):
        slave.fmu.setReal(slave.in_vr, u.tolist())
        slave.fmu.doStep(t, h)
        t += h
        Y.append(slave.fmu.getReal(slave.out_vr))
    slave.close()
    sys_c = designs["siso"].controller_ss()
    x = np.zeros(sys_c.nstates)
    expected = []
    for h, u in zip(steps, U):
        d = ct.sample_system(sys_c, h, method="zoh")
        x = d.A @ x + d.B @ u
        expected.append(d.C @ x)
    assert_response(np.array(Y), np.array(expected))


SISO_FREQUENCIES = (1.0, 5.0, 20.0, 100.0)  # Hz
SETTLE = 8.0  # s: the double leak pole at wc = pi rad/s decays as t e^{-pi t}: 1e-10 by 8 s
WINDOW = 1.0  # s: whole periods of every frequency above, whole samples


def zoh_channel_response(design, r: int, f: float, images: int = 20000) -> complex:
    """Exact sampled response of the held law at z = e^{j w h}, from the continuous
    law ``channel_response`` H(s) alone:

        (1 - e^{-j w h}) / h * sum_k H(s_k) / s_k,   s_k = j (w + k 2 pi / h)

    (the aliasing sum of the step response H(s)/s, which starts at zero, so there is
    no half-jump term). H(s) -> -kd/s for large s, whose part of the sum is known in
    closed form, sum_k 1/s_k^2 = -(h/2)^2 / sin^2(w h / 2); summing only the rest
    numerically leaves a tail ~ 1/K^3 (about 1e-13 relative at K = 2e4)."""
    k = np.arange(-images, images + 1)
    s_k = 2j * np.pi * (f + k / H)
    lead = -design.kd[r] / s_k
    w = 2 * np.pi * f
    rest = np.sum((design.channel_response(r, s_k.imag / (2 * np.pi)) - lead) / s_k)
    lead_sum = -design.kd[r] * (-(H / 2) ** 2 / np.sin(w * H / 2) ** 2)
    return complex((1 - np.exp(-1j * w * H)) / H * (rest + lead_sum))


@pytest.mark.parametrize("r", [0, 4])  # a vertical and a horizontal actuator
def test_siso_channel_response(r, designs, controller_fmus):
    design = designs["siso"]
    slave = Slave(controller_fmus["siso"])
    n_settle, n_window = round(SETTLE / H), round(WINDOW / H)
    try:
        for f in SISO_FREQUENCIES:
            w = 2 * np.pi * f
            U = np.zeros((n_settle + n_window, 8))
            U[:, r] = np.cos(w * H * np.arange(len(U)))
            Y = slave.drive(U, check_hold=False)
            y = Y[n_settle:, r]
            t = (np.arange(n_settle, n_settle + n_window) + 1) * H  # read at t_{k+1}
            measured = 2.0 / n_window * np.sum(y * np.exp(-1j * w * t))
            expected = zoh_channel_response(design, r, f)
            # 1e-8: the start transient left after SETTLE is ~1e-10 of the response.
            assert abs(measured - expected) <= 1e-8 * abs(expected), (f, measured, expected)
            # Decentralized: no other output moves.
            others = np.delete(Y, r, axis=1)
            assert np.max(np.abs(others)) == 0.0
            # The hold is what separates it from the continuous law: at 100 Hz and
            # 1 ms the half-step delay alone is 18 degrees.
            cont = design.channel_response(r, [f])[0]
            assert abs(np.angle(measured / cont, deg=True) + 180 * f * H) < 0.5
            # Restart from rest for the next frequency.
            slave.close()
            slave = Slave(controller_fmus["siso"])
    finally:
        slave.close()


# --------------------------------------------------------------------------- FMU metadata
def test_every_kind_validates_with_distinct_identifiers(controller_fmus):
    identifiers = {}
    for kind, fmu in controller_fmus.items():
        assert validate_fmu(str(fmu)) == [], kind
        md = read_model_description(str(fmu))
        identifiers[kind] = (md.modelName, md.coSimulation.modelIdentifier)
        units = {v.name: v.unit for v in md.modelVariables}
        assert all(units[n] == "m/s2" for n in CONTROLLER_INPUTS)
        assert all(units[n] == "V" for n in CONTROLLER_OUTPUTS)
        assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert identifiers == {"passive": ("PassiveController", "PassiveController"),
                           "siso": ("SisoController", "SisoController"),
                           "mimo": ("MimoController", "MimoController")}


def test_gains_are_fixed_parameters_with_units(designs, controller_fmus):
    md = read_model_description(str(controller_fmus["siso"]))
    params = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    expected = designs["siso"].parameters()
    assert set(params) == set(expected)
    for name, value in expected.items():
        assert params[name].variability == "fixed"
        assert float(params[name].start) == value  # start written at full precision
    assert params["kp_A1"].unit == "V/m" and params["kd_A1"].unit == "V.s/m"
    assert params["wc"].unit == "rad/s"
    md = read_model_description(str(controller_fmus["mimo"]))
    names = {v.name for v in md.modelVariables if v.causality == "parameter"}
    assert names == set(designs["mimo"].parameters())
    units = {v.name: v.unit for v in md.modelVariables}
    assert units["K[1,1]"] == "V/m" and units["K[1,4]"] == "V/rad"
    assert units["K[1,7]"] == "V.s/m" and units["L[1,1]"] == "s" and units["L[7,1]"] == "1"


def test_changed_gains_change_the_law(designs, controller_fmus):
    """kp_A1 doubled and wc halved as FMU parameters equal a redesigned law."""
    import dataclasses

    d = designs["siso"]
    kp = d.kp.copy()
    kp[0] *= 2
    changed = dataclasses.replace(d, kp=kp, wc=d.wc / 2)
    U = random_inputs(11)
    slave = Slave(controller_fmus["siso"], {"kp_A1": float(kp[0]), "wc": d.wc / 2})
    Y = slave.drive(U)
    slave.close()
    assert_response(Y, held_response(ct.sample_system(changed.controller_ss(), H, "zoh"), U))


# --------------------------------------------------------------------------- errors in the FMU
def test_nan_input_is_rejected_naming_the_input(controller_fmus):
    slave = Slave(controller_fmus["siso"])
    with pytest.raises(FMICallException) as info:
        slave.fmu.setReal([slave.vr["acc3"]], [math.nan])
    assert info.value.status >= 3  # fmi2Error or fmi2Fatal (pythonfmu gives fatal)
    assert any("acc3" in m and "nan" in m for m in slave.messages), slave.messages


@pytest.mark.parametrize("name, value, text", [("kp_A2", math.inf, "kp_A2 = inf"),
                                               ("kd_A7", math.nan, "kd_A7 = nan"),
                                               ("wc", -1.0, "wc = -1.0"),
                                               ("K[3,5]", math.nan, "K[3,5] = nan")])
def test_bad_gain_is_rejected_at_initialisation(name, value, text, controller_fmus):
    """A non-finite gain is refused when set (native: fmi2Error) or at the end of
    initialisation (pythonfmu, fatal), naming it; a non-positive wc at the end of
    initialisation."""
    fmu = controller_fmus["mimo" if name.startswith("K") else "siso"]
    slave = Slave(fmu, initialize=False)
    with pytest.raises(FMICallException) as info:
        slave.fmu.setReal([slave.vr[name]], [value])
        slave.fmu.exitInitializationMode()
    assert info.value.status >= 3
    assert any(text in m for m in slave.messages), slave.messages


def test_parameter_cannot_change_after_initialisation(controller_fmus):
    slave = Slave(controller_fmus["siso"])
    with pytest.raises(FMICallException):
        slave.fmu.setReal([slave.vr["kp_A1"]], [1.0])
    assert any("kp_A1 is a parameter" in m for m in slave.messages)


# --------------------------------------------------------------------------- other sources
def test_build_from_npz_with_names_in_another_order(designs, tmp_path):
    """An .npz whose inputs and outputs are listed in reverse order is reordered to
    the contract's; the FMU then equals the design."""
    Ac, Bc, Cc, Dc = designs["siso"].matrices()
    rev = slice(None, None, -1)
    np.savez(tmp_path / "law.npz", A=Ac, B=Bc[:, rev], C=Cc[rev, :], D=Dc[rev][:, rev],
             input_names=list(CONTROLLER_INPUTS)[rev], output_names=list(CONTROLLER_OUTPUTS)[rev])
    fmu = build_controller_fmu(tmp_path / "law.npz", tmp_path / "law.fmu")
    assert validate_fmu(str(fmu)) == []
    assert read_model_description(str(fmu)).coSimulation.modelIdentifier == "LtiController"
    U = random_inputs(5)
    slave = Slave(fmu)
    Y = slave.drive(U)
    slave.close()
    assert_response(Y, held_response(ct.sample_system(designs["siso"].controller_ss(), H, "zoh"), U))


def test_build_from_mat(designs, tmp_path):
    Ac, Bc, Cc, Dc = designs["mimo"].matrices()
    scipy.io.savemat(tmp_path / "mimo.mat", {"A": Ac, "B": Bc, "C": Cc, "D": Dc})
    fmu = build_controller_fmu(tmp_path / "mimo.mat", tmp_path / "mat.fmu", name="TeamBMimo")
    md = read_model_description(str(fmu))
    assert md.modelName == "TeamBMimo" and validate_fmu(str(fmu)) == []
    U = random_inputs(9)
    slave = Slave(fmu)
    Y = slave.drive(U)
    slave.close()
    assert_response(Y, held_response(ct.sample_system(designs["mimo"].controller_ss(), H, "zoh"), U))


def test_build_from_mimo_transfer_function_with_feedthrough(tmp_path):
    """A lead filter (s + 20)/(s + 200) on every channel (direct feedthrough) plus a
    cross term from acc1 to v_A2; ground truth: each entry discretised on its own by
    python-control, outputs summed, with the held-input timing."""
    num = [[[0.0] for _ in range(8)] for _ in range(8)]
    den = [[[1.0] for _ in range(8)] for _ in range(8)]
    for i in range(8):
        num[i][i], den[i][i] = [-(1.0 + 0.1 * i), -20.0], [1.0, 200.0]
    num[1][0], den[1][0] = [5.0], [1.0, 3.0, 50.0]
    G = ct.tf(num, den)
    fmu = build_controller_fmu(G, tmp_path / "tf.fmu")
    # The filter is arbitrary, not a design: the contract holds, the loop with the
    # plant does not (the checker's stability finding is the only problem).
    assert check_controller_fmu(fmu, stability=False) == []
    assert [p.message.split(":")[0] for p in check_controller_fmu(fmu)] == [
        "the sampled closed loop with the avis plant model at h = 0.001 s (Jacobi) is unstable"]
    U = random_inputs(13)
    slave = Slave(fmu)
    Y = slave.drive(U)
    slave.close()
    expected = np.zeros_like(Y)
    for i in range(8):
        for j in range(8):
            if num[i][j] != [0.0]:
                d = ct.sample_system(ct.ss(ct.tf(num[i][j], den[i][j])), H, method="zoh")
                expected[:, i] += held_response(d, U[:, [j]])[:, 0]
    assert abs(expected[0, 0]) > 0.01  # the feedthrough acts at the first read
    assert_response(Y, expected)


def test_build_errors_name_the_problem(tmp_path):
    np.savez(tmp_path / "no_c.npz", A=np.eye(2), B=np.ones((2, 8)), D=np.zeros((8, 8)))
    with pytest.raises(ControllerFileError, match=r"no_c\.npz: missing field\(s\) C"):
        build_controller_fmu(tmp_path / "no_c.npz", tmp_path / "x.fmu")
    np.savez(tmp_path / "bad_b.npz", A=np.eye(2), B=np.ones((3, 8)), C=np.ones((8, 2)),
             D=np.zeros((8, 8)))
    with pytest.raises(ControllerFileError, match=r"bad_b\.npz: B must have shape \(2, 8\), got \(3, 8\)"):
        build_controller_fmu(tmp_path / "bad_b.npz", tmp_path / "x.fmu")
    scipy.io.savemat(tmp_path / "nod.mat", {"A": np.eye(2), "B": np.ones((2, 8)),
                                            "C": np.ones((8, 2))})
    with pytest.raises(ControllerFileError, match=r"nod\.mat: missing field\(s\) D"):
        build_controller_fmu(tmp_path / "nod.mat", tmp_path / "x.fmu")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(ControllerFileError, match=r"junk\.npz: cannot be read"):
        build_controller_fmu(tmp_path / "junk.npz", tmp_path / "x.fmu")
    with pytest.raises(ControllerDimensionError, match="7 inputs, the contract needs 8"):
        build_controller_fmu(ct.ss(-np.eye(2), np.ones((2, 7)), np.ones((8, 2)),
                                   np.zeros((8, 7))), tmp_path / "x.fmu")
    with pytest.raises(ControllerDimensionError, match="inputs a0, a1, .* are not the contract"):
        build_controller_fmu(ct.ss([], [], [], np.eye(8), inputs=[f"a{i}" for i in range(8)],
                                   outputs=list(CONTROLLER_OUTPUTS)), tmp_path / "x.fmu")
    with pytest.raises(ControllerBuildError, match="discrete-time"):
        build_controller_fmu(ct.ss(0.5 * np.eye(8), np.eye(8), np.eye(8), np.zeros((8, 8)),
                                   dt=H), tmp_path / "x.fmu")
    with pytest.raises(ControllerBuildError, match="identifier"):
        build_controller_fmu(tmp_path / "no_c.npz", tmp_path / "x.fmu", name="my model")
    assert not (tmp_path / "x.fmu").exists()


# --------------------------------------------------------------------------- contract check
def test_check_passes_our_fmus(controller_fmus):
    for kind, fmu in controller_fmus.items():
        assert check_controller_fmu(fmu) == [], kind


_BROKEN = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class {name}(Fmi2Slave):
    """{doc}"""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.gain_mode = 0.0
        for i in range(1, 9):
            setattr(self, f"acc{{i}}", 0.0)
            self.register_variable(Real(f"acc{{i}}", causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous))
        for name in {outputs!r}:
            setattr(self, name, 0.0)
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous))
        {extra}

    def do_step(self, current_time, step_size):
        return True
'''


def _toy(tmp_path: Path, name: str, outputs, extra: str, units: dict[str, str]) -> Path:
    from pythonfmu import FmuBuilder

    from avis.build_scripts.model_description import finalize_model_description

    script = tmp_path / f"avis_test_{name.lower()}.py"  # unique module name per toy
    script.write_text(_BROKEN.format(name=name, doc=name, outputs=list(outputs), extra=extra))
    fmu = FmuBuilder.build_FMU(script, dest=tmp_path / f"{name}.fmu")
    finalize_model_description(fmu, units=units, validate=False)
    return Path(fmu)


def test_check_names_every_problem_of_a_broken_fmu(tmp_path):
    outputs = [f"v_A{i}" for i in range(1, 8)] + ["volt_A8"]
    units = {f"acc{i}": "m/s2" for i in range(3, 9)}
    units.update({"acc1": "m/s", **{n: "V" for n in outputs}})
    fmu = _toy(tmp_path, "BrokenController", outputs,
               'self.register_variable(Real("gain_mode", causality=Fmi2Causality.input, '
               'variability=Fmi2Variability.continuous))', units)
    problems = check_controller_fmu(fmu)
    text = [str(p) for p in problems]
    errors = [p for p in problems if p.severity == "error"]
    assert any(p.variable == "v_A8" and "missing output" in p.message for p in errors), text
    assert any(p.variable == "acc1" and "'m/s'" in p.message and p.sourceline for p in errors), text
    assert any(p.variable == "acc2" and p.severity == "warning" and "no unit" in p.message
               for p in problems), text
    assert any(p.variable == "gain_mode" and p.severity == "warning" for p in problems), text
    assert error_count(problems) == 2, text


def test_check_reports_outputs_that_follow_inputs_before_the_step(tmp_path):
    """A controller whose outputs jump when its inputs are set breaks the held-input rule."""
    units = {f"acc{i}": "m/s2" for i in range(1, 9)}
    units.update({n: "V" for n in CONTROLLER_OUTPUTS})
    extra = ("self.get_real = lambda vrs: [(-getattr(self, self.vars[v].name.replace('v_A', 'acc')) "
             "if self.vars[v].name.startswith('v_A') else getattr(self, self.vars[v].name)) "
             "for v in vrs]")
    fmu = _toy(tmp_path, "EagerController", CONTROLLER_OUTPUTS, extra, units)
    problems = check_controller_fmu(fmu)
    assert [p.severity for p in problems] == ["error"], [str(p) for p in problems]
    assert problems[0].variable == "v_A1" and "before doStep" in problems[0].message


def test_check_reports_files_that_are_not_fmus(tmp_path):
    (tmp_path / "a.fmu").write_text("hello")
    assert "not a zip" in check_controller_fmu(tmp_path / "a.fmu")[0].message
    with zipfile.ZipFile(tmp_path / "b.fmu", "w") as zf:
        zf.writestr("binaries/x.txt", "")
    assert "no modelDescription.xml" in check_controller_fmu(tmp_path / "b.fmu")[0].message
    with zipfile.ZipFile(tmp_path / "c.fmu", "w") as zf:
        zf.writestr("modelDescription.xml", '<fmiModelDescription fmiVersion="1.0"/>')
    assert "FMI 2.0" in check_controller_fmu(tmp_path / "c.fmu")[0].message
    with zipfile.ZipFile(tmp_path / "d.fmu", "w") as zf:
        zf.writestr("modelDescription.xml", '<fmiModelDescription fmiVersion="2.0" '
                    'modelName="m" guid="g"><ModelExchange modelIdentifier="m"/>'
                    '</fmiModelDescription>')
    assert "no CoSimulation" in check_controller_fmu(tmp_path / "d.fmu")[0].message


def test_check_reports_an_unstable_closed_loop(tmp_path):
    """A controller with unstable, unobservable states (xc' = 10 xc): every output is
    zero, so the run passes, but the loop's spectral radius is e^{0.01} > 1."""
    fmu = build_controller_fmu(ct.ss(10 * np.eye(2), np.ones((2, 8)), np.zeros((8, 2)),
                                     np.zeros((8, 8))), tmp_path / "unstable.fmu")
    problems = check_controller_fmu(fmu)
    assert len(problems) == 1 and "unstable" in problems[0].message
    assert "1.010050" in problems[0].message


# --------------------------------------------------------------------------- in the harness
def test_plant_and_siso_in_the_harness_equal_the_sampled_loop(model, designs, controller_fmus,
                                                              plant_fmu):
    """0.5 s at 1 ms, Jacobi, base_z = 1e-5 m (1 - cos(2 pi 8 t)) with its exact rate,
    other base coordinates at their zero start values."""
    from avis.controllers.sampled_loop import closed_loop_discrete
    from avis.harness.master import run
    from avis.harness.system import Component, Connection, ExternalInput, System

    n = 500
    t = np.arange(n + 1) * H
    w = 2 * np.pi * 8.0
    wd, wd_dot = 1e-5 * (1 - np.cos(w * t)), 1e-5 * w * np.sin(w * t)
    others = [f"plant.base_{c}" for c in ("x", "y", "phi_x", "phi_y", "phi_z")]
    system = System(
        components=[Component("plant", plant_fmu), Component("controller", controller_fmus["siso"])],
        connections=([Connection(f"plant.{a}", f"controller.{a}") for a in CONTROLLER_INPUTS]
                     + [Connection(f"controller.{v}", f"plant.{v}") for v in CONTROLLER_OUTPUTS]),
        external_inputs=[ExternalInput(("plant.base_z", "plant.base_z_dot"),
                                       np.column_stack([wd, wd_dot]))],
        keep_start=others + [f"{o}_dot" for o in others])
    record = ["plant.disp_M1_z", "plant.acc1", "controller.v_A1", "controller.v_A5"]
    result = run(system, n * H, H, record=record, ordering="jacobi", progress=False)

    loop = closed_loop_discrete(model, designs["siso"], H, ordering="jacobi")
    b = np.zeros((n + 1, 12))
    b[:, 2], b[:, 8] = wd, wd_dot
    z = np.zeros(loop.nstates)
    Y = np.empty((n + 1, loop.noutputs))
    for k in range(n + 1):
        Y[k] = loop.C @ z
        z = loop.A @ z + loop.B @ b[k]
    outputs = list(loop.output_labels)
    np.testing.assert_allclose(result.time, t, rtol=0, atol=1e-12)
    for name, label in zip(record, ["M1_z", "acc1", "v_A1", "v_A5"]):
        expected = Y[:, outputs.index(label)]
        got = result[name]
        scale = np.max(np.abs(expected))
        if label == "v_A5":  # a horizontal actuator: a vertical base drives it not at all
            assert np.max(np.abs(got)) < 1e-12 * np.max(np.abs(result["controller.v_A1"]))
            continue
        assert scale > 0
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9 * scale, err_msg=name)


def test_docstring_examples_run():
    import doctest

    from avis.controllers import build, contract, laws

    for module in (laws, build, contract):
        failures, _ = doctest.testmod(module, verbose=False)
        assert failures == 0, module.__name__
