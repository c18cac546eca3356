"""The plant as a python-control system, and python-control systems in every loop function.

Ground truth: the model's own frequency responses (a frequency-domain path: the
resolvent of A with the sensor filters and the delay as factors), the designs'
matrices, and python-control's own discretisation for the ZOH inversion.
"""

from __future__ import annotations

import doctest

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

from avis.controllers import systems
from avis.controllers.build import ControllerDimensionError, ControllerBuildError, controller_spec
from avis.controllers.design import (closed_loop_transmissibility, loop_margins, mimo_design,
                                     siso_design, stability_report)
from avis.controllers.sampled_loop import closed_loop_discrete, sampled_transmissibility
from avis.controllers.systems import (controller_law, load_state_space, loop_plant,
                                      save_state_space, zoh_to_continuous)
from avis.errors import DesignError, ModelError
from avis.physics import Response, TableModel, reference_table

F = np.array([1.5, 4.0, 7.3, 12.0, 30.0, 80.0])
EFFECTS = [("sensor_highpass", {"f_hp": 0.8}), ("reaction_mass", {"m_a": 0.3, "k_a": 2000.0}),
           ("actuator_lag", {"tau": 1e-3})]


@pytest.fixture(scope="module")
def model():
    return TableModel(reference_table())


@pytest.fixture(scope="module")
def siso(model):
    return siso_design(model)


def _frf(system, out, inp, f):
    return ct.frequency_response(system[out, inp], 2 * np.pi * f).complex.ravel()


@pytest.mark.parametrize("effects", [(), EFFECTS], ids=["rigid", "with effects"])
def test_state_space_equals_the_frequency_response(effects):
    model = TableModel(reference_table(), list(effects))
    plant = model.state_space(["acc1", "acc5", "disp_M1_z", "acc_M3_x"])
    assert plant.input_labels[:2] == ["v_A1", "v_A2"] and plant.input_labels[8] == "base_x"
    assert plant.output_labels == ["acc1", "acc5", "disp_M1_z", "acc_M3_x"]
    for out, response in ((0, Response("acc1", None, "acceleration")),
                          (1, Response("acc5", None, "acceleration")),
                          (2, Response("M1", "z", "displacement")),
                          (3, Response("M3", "x", "acceleration"))):
        for drive, col in (({"A1": 1.0}, 0), ({"A5": 1.0}, 4)):
            want = model.frequency_response(F, drive, response)
            assert_allclose(_frf(plant, out, col, F), want, rtol=1e-8, atol=1e-14 * np.abs(want).max())


def test_default_outputs_are_the_plant_fmus(model):
    from avis.physics.plant_interface import PlantInterface

    plant = model.state_space()
    assert plant.output_labels == [v.name for v in PlantInterface(reference_table()).outputs]
    assert plant.nstates == 12 and plant.ninputs == 20


def test_delay_refused_without_order_and_pade_follows_the_exact_delay():
    model = TableModel(reference_table(), [("time_delay", {"tau": 2e-3})])
    with pytest.raises(ModelError, match="delay_order"):
        model.state_space(["disp_M1_z"])
    plant = model.state_space(["disp_M1_z"], delay_order=6)
    f = np.array([2.0, 10.0, 50.0])  # 2 pi f tau <= 0.63, well inside the order-6 range
    want = model.frequency_response(f, {"A1": 1.0}, Response("M1", "z"))
    assert_allclose(_frf(plant, 0, 0, f), want, rtol=1e-6)


def test_friction_refused_or_linearised_as_a_stuck_contact():
    """Independent: the plant's stepper with the smoothed Coulomb law itself (what the
    FMU runs), driven so gently that the sliding speed stays far below v_s, where the
    tanh law is its slope F_c / v_s: the linearised state space follows it, up to the
    stepper's first-order error of holding the contact forces over each sub-step
    (measured 2.1e-3 of peak at the default sub-step with the 2-D contacts at the
    actuators, 5.8e-4 at a quarter of it, 1.4e-4 at a sixteenth)."""
    from avis.physics import PlantStepper

    model = TableModel(reference_table(), [("friction", {"F_c": 0.5})])
    with pytest.raises(ModelError, match="friction='linearise'"):
        model.state_space(["disp_M1_z"])
    linear = model.linear_realisation(["disp_M1_z"], friction="linearise")
    assert linear.n_contacts == 0 and linear.B_friction.shape[1] == 0
    realisation = model.realisation([Response("M1", "z")])
    bound = realisation.friction_substep()
    h, n = 1e-3, 2000
    errors = []
    for substep in (bound, bound / 16):
        nonlinear = PlantStepper(realisation, substep=substep)
        stuck = PlantStepper(linear)
        y = np.empty((n, 2))
        for k in range(n):
            u = np.zeros(20)
            u[0] = 1e-6 * np.sin(2 * np.pi * 8.0 * k * h)  # V: sliding ~1e-8 m/s << 1e-4
            y[k] = nonlinear.step(k * h, h, u)[0], stuck.step(k * h, h, u)[0]
        errors.append(np.max(np.abs(y[:, 0] - y[:, 1])) / np.max(np.abs(y[:, 1])))
    assert errors[0] < 5e-3, errors
    # first order in the sub-step: 16 times shorter, at least 8 times closer
    assert errors[1] < errors[0] / 8 and errors[1] < 3e-4, errors
    plant = model.state_space(["disp_M1_z"], friction="linearise")
    assert np.all(np.linalg.eigvals(plant.A).real < 0)


def test_unknown_output_name_is_named(model):
    with pytest.raises(ModelError, match="'disp_M9_z' is not an output"):
        model.state_space(["disp_M9_z"])


# ------------------------------------------------------------------ loops accept python-control
def test_loop_functions_accept_python_control_plant_and_controller(model, siso):
    plant_ss = model.state_space()
    law_ss = siso.controller_ss()
    f = np.array([1.0, 5.0, 20.0, 60.0])
    want = closed_loop_transmissibility(model, siso, f)
    assert_allclose(closed_loop_transmissibility(plant_ss, law_ss, f), want, rtol=1e-9)
    assert_allclose(closed_loop_transmissibility(model, law_ss, f), want, rtol=1e-9)
    assert_allclose(sampled_transmissibility(plant_ss, law_ss, 1e-3, f),
                    sampled_transmissibility(model, siso, 1e-3, f), rtol=1e-9)
    a, b = stability_report(plant_ss, law_ss, h=1e-3), stability_report(model, siso, h=1e-3)
    assert a.stable and b.stable
    assert_allclose(np.sort_complex(a.continuous_poles), np.sort_complex(b.continuous_poles),
                    rtol=1e-8)
    assert a.spectral_radius == pytest.approx(b.spectral_radius, rel=1e-12)
    # a decentralised python-control law gets the other-loops-open margins too
    assert [m.phase_margin_deg for m in a.margins_others_open] == pytest.approx(
        [m.phase_margin_deg for m in b.margins_others_open], rel=1e-6)


def test_mimo_transfer_function_and_named_permuted_controller(model, siso):
    f = np.array([2.0, 9.0, 40.0])
    want = closed_loop_transmissibility(model, siso, f)
    channels = ct.append(*[siso.channel_tf(r) for r in range(8)])   # 8x8 TransferFunction
    assert isinstance(channels, ct.TransferFunction)
    assert_allclose(closed_loop_transmissibility(model, channels, f), want, rtol=1e-8)
    # Named signals are matched by name, whatever their order.
    order = [3, 0, 7, 1, 6, 2, 5, 4]
    ss = siso.controller_ss()
    named = ct.ss(ss.A, ss.B[:, order], ss.C[order[::-1], :], ss.D[np.ix_(order[::-1], order)],
                  inputs=[f"acc{i + 1}" for i in order],
                  outputs=[f"v_A{i + 1}" for i in order[::-1]])
    assert_allclose(closed_loop_transmissibility(model, named, f), want, rtol=1e-9)


def test_mimo_design_on_a_python_control_plant(model):
    a, b = mimo_design(model), mimo_design(model.state_space())
    assert_allclose(a.K, b.K, rtol=1e-6, atol=1e-9 * np.abs(a.K).max())
    assert stability_report(model.state_space(), b, h=1e-3, margins=False).stable


def test_one_channel_law_gets_a_hint_and_discrete_law_a_real_function(model):
    one = ct.tf([-1.0, -2.0], [1.0, 2.0, 1.0])
    with pytest.raises(DesignError, match=r"control\.append\(\*\[law\] \* 8\)"):
        closed_loop_transmissibility(model, one, [1.0])
    with pytest.raises(ControllerDimensionError, match=r"control\.append"):
        controller_spec(one)
    discrete = ct.sample_system(ct.append(*[ct.ss(one)] * 8), 1e-3)
    for call, error in ((lambda: stability_report(model, discrete), DesignError),
                        (lambda: controller_spec(discrete), ControllerBuildError)):
        with pytest.raises(error) as info:
            call()
        text = str(info.value)
        # python-control 0.10 and scipy have no d2c: the hint names what exists
        assert "zoh_to_continuous" in text and "d2c" not in text
    assert not hasattr(ct, "d2c")


def test_zoh_to_continuous_inverts_sample_system():
    sysc = ct.ss(ct.tf([3.0, 40.0], [1.0, 4.0, 400.0]))
    back = zoh_to_continuous(ct.sample_system(sysc, 1e-3, method="zoh"))
    w = 2 * np.pi * np.array([0.5, 3.0, 20.0])
    assert_allclose(ct.frequency_response(back, w).complex.ravel(),
                    ct.frequency_response(sysc, w).complex.ravel(), rtol=1e-8)
    with pytest.raises(DesignError, match="negative real axis"):
        zoh_to_continuous(ct.ss([[-0.5]], [[1.0]], [[1.0]], [[0.0]], 1e-3))


def test_a_voltage_delay_in_the_sampled_loop_is_exact_and_can_destabilise(siso):
    """The rebuilt plant's delay line, as the plant FMU steps it, in the sampled loop: a
    10 ms delay makes the reference SISO loop diverge (radius > 1) where the rigid model
    says stable."""
    rigid = closed_loop_discrete(TableModel(reference_table()), siso, 1e-3)
    delayed = closed_loop_discrete(TableModel(reference_table(), [("time_delay", {"tau": 1e-2})]),
                                   siso, 1e-3)
    assert np.max(np.abs(np.linalg.eigvals(rigid.A))) < 1.0
    assert np.max(np.abs(np.linalg.eigvals(delayed.A))) > 1.0
    assert delayed.nstates == rigid.nstates + 10 * 8  # ten steps of voltages in the line


def test_sampled_loop_with_effects_equals_an_explicit_master_loop(siso):
    """Independent: the plant's own stepper (PlantStepper, what the FMU runs, delay line
    included) and a zero-order-hold controller stepped by hand, Jacobi."""
    from scipy.signal import cont2discrete

    from avis.physics import PlantStepper

    model = TableModel(reference_table(), [("time_delay", {"tau": 2.4e-3})] + EFFECTS[:1])
    outputs = list(model.table.accelerometer_names) + [f"disp_{p}_{a}" for p in
                                                       model.table.point_names for a in "xyz"]
    stepper = PlantStepper(model.linear_realisation(outputs))
    h, n = 1e-3, 300
    Ac, Bc, Cc, Dc = siso.matrices()
    Fd, Gd, *_ = cont2discrete((Ac, Bc, Cc, Dc), h, method="zoh")
    rng = np.random.default_rng(3)
    base = np.hstack([rng.normal(scale=1e-6, size=(n, 6)), rng.normal(scale=1e-4, size=(n, 6))])
    xc, v, y = np.zeros(Ac.shape[0]), np.zeros(8), stepper.initial_outputs(np.zeros(20))
    want = []
    for k in range(n):
        want.append(np.concatenate([y[8:], y[:8], v]))
        acc = y[:8].copy()
        y = stepper.step(k * h, h, np.concatenate([v, base[k]]))
        xc = Fd @ xc + Gd @ acc
        v = Cc @ xc + Dc @ acc
    want = np.array(want)
    got = ct.forced_response(closed_loop_discrete(model, siso, h), T=np.arange(n) * h,
                             U=base.T).outputs.T
    scale = np.abs(want).max(axis=0)
    assert_allclose(got / scale, want / scale, atol=1e-10)


def test_margins_with_a_delay_are_computed_exactly(model, siso):
    """A delay lowers the phase margin by 360 f_gc tau degrees at the same crossover."""
    tau = 2e-3
    plain = loop_margins(model, siso)  # each call costs ~4 s, in python-control's margins
    delayed = loop_margins(TableModel(reference_table(), [("time_delay", {"tau": tau})]), siso)
    for a, b in zip(plain, delayed):
        assert b.gain_crossover_hz == pytest.approx(a.gain_crossover_hz, rel=1e-6)
        assert a.phase_margin_deg - b.phase_margin_deg == pytest.approx(
            360 * a.gain_crossover_hz * tau, rel=1e-3)


# ------------------------------------------------------------------ files
@pytest.mark.parametrize("suffix", [".npz", ".mat"])
def test_state_space_files_round_trip(tmp_path, model, suffix):
    plant = model.state_space(["acc1", "disp_M1_z"])
    path = save_state_space(plant, tmp_path / f"plant{suffix}")
    again = load_state_space(path)
    for m in "ABCD":
        assert_allclose(getattr(again, m), getattr(plant, m), rtol=0, atol=0)
    assert again.input_labels == plant.input_labels
    assert again.output_labels == plant.output_labels
    assert again.state_labels == plant.state_labels
    if suffix == ".mat":  # an independent reader: scipy's loadmat sees MATLAB variables
        from scipy.io import loadmat

        raw = loadmat(path)
        assert raw["A"].shape == (12, 12) and raw["D"].shape == (2, 20)


def test_cli_state_space_writes_the_identified_kind_of_file(tmp_path, capsys, model):
    from avis.cli import main

    out = tmp_path / "plant.mat"
    assert main(["state-space", "--outputs", "acc1,acc2,disp_M2_z", "--out", str(out)]) == 0
    assert "3 outputs" in capsys.readouterr().out
    plant = load_state_space(out)
    want = model.frequency_response([5.0], {"A2": 1.0}, Response("M2", "z"))
    assert_allclose(_frf(plant, 2, 1, np.array([5.0])), want, rtol=1e-9)


def test_loop_plant_of_a_plant_without_base_inputs(model):
    """An identified plant may have only the voltages as inputs: loops still close
    (stability), with the base columns zero."""
    full = model.state_space(list(model.table.accelerometer_names))
    voltages_only = ct.ss(full.A, full.B[:, :8], full.C, full.D[:, :8],
                          inputs=full.input_labels[:8], outputs=full.output_labels)
    plant = loop_plant(voltages_only)
    assert not plant.has_base and plant.displacements == ()
    report = stability_report(voltages_only, siso_design(model), h=1e-3, margins=False)
    assert report.stable
    law = controller_law(siso_design(model), plant)
    assert law.matrices()[0].shape == (16, 16)


def test_docstring_examples():
    failures, tried = doctest.testmod(systems, verbose=False)
    assert tried >= 3 and failures == 0
    import avis.physics.model as model_module
    import avis.progress as progress_module

    for module in (model_module, progress_module):
        failures, tried = doctest.testmod(module, verbose=False)
        assert tried >= 1 and failures == 0


def test_grid_margins_follow_python_control_s_rules():
    """Against python-control's stability_margins on the same frequency data: a loop with
    one phase crossover (a third-order lag) and one with a delay."""
    from avis.controllers.design import grid_margins

    w = np.geomspace(0.01, 1000.0, 4001)
    s = 1j * w
    for L in (4.0 / (s + 1.0) ** 3, 2.0 * np.exp(-0.05 * s) / (s + 1.0)):
        want = ct.stability_margins((np.abs(L), np.degrees(np.unwrap(np.angle(L))), w))
        got = grid_margins(L, w)
        assert_allclose(got[:5], want[:5], rtol=1e-3)
    # 4/(s+1)^3 by hand: phase -180 deg at w = sqrt(3), |L| = 4/8: a gain margin of 2
    got = grid_margins(4.0 / (1j * w + 1.0) ** 3, w)
    # (linear interpolation between lines 0.35 % apart: within 1e-5)
    assert got[0] == pytest.approx(2.0, rel=1e-5) and got[3] == pytest.approx(np.sqrt(3), rel=1e-5)
