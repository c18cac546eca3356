"""PlantStepper, the plant's communication step, tested without FMI.

Ground truth: closed-form solutions of the continuous model for the inputs the step
contract holds exactly (a held voltage from rest: x(t) = A^-1 (e^{A t} - I) B u; a delayed
one: the same shifted by tau; a base ramp: the plate follows a constant base velocity with
no offset, from Eq. 3 in steady state), and the descriptor's state space against the
first-order matrices TableModel uses for frequency responses.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from avis.physics import PlantStepper, Response, TableModel, reference_table

OUTPUTS = [Response("M1", "z"), Response("M3", "x"), Response("acc1", None, "acceleration"), 2]


@pytest.fixture(scope="module")
def model():
    return TableModel(reference_table())


def held_response(model, outputs, u, t):
    """Outputs at time t from rest with inputs u held since 0 (closed form)."""
    r = model.realisation(outputs)
    x = np.linalg.solve(r.A, (expm(r.A * t) - np.eye(r.n_states)) @ (r.B @ u))
    return r.C @ x + r.D @ u


def test_descriptor_state_space_equals_the_frequency_domain_matrices(model):
    for m in (model, model.with_effect("reaction_mass", m_a=0.3, k_a=2000.0),
              model.with_effect("cm_offset", dx=0.01, dy=-0.004)):
        r = m.realisation([0])
        n0 = m.A.shape[0]
        np.testing.assert_allclose(r.A[:n0, :n0], m.A, rtol=0, atol=1e-12 * np.abs(m.A).max())
        np.testing.assert_allclose(r.B[:n0], m.B, rtol=0, atol=1e-12 * np.abs(m.B).max())


def test_held_voltage_is_exact_for_any_step_sizes(model):
    u = np.zeros(20)
    u[0], u[6] = 1.0, -0.5
    rng = np.random.default_rng(3)
    steps = rng.uniform(2e-4, 3e-3, 400)
    stepper = PlantStepper(model.realisation(OUTPUTS))
    t = 0.0
    for h in steps:
        y = stepper.step(t, h, u)
        t += h
    want = held_response(model, OUTPUTS, u, t)
    np.testing.assert_allclose(y, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())


def test_outputs_change_only_at_a_step(model):
    stepper = PlantStepper(model.realisation(OUTPUTS))
    u = np.zeros(20)
    y0 = stepper.initial_outputs(u)
    assert np.all(y0 == 0.0)
    u[0] = 1.0
    # the acceleration output carries the direct voltage term at initialisation only
    y_init = stepper.initial_outputs(u)
    assert y_init[2] == pytest.approx(model.response_row(OUTPUTS[2])[1][0])
    y1 = stepper.step(0.0, 1e-3, u)
    np.testing.assert_allclose(y1, held_response(model, OUTPUTS, u, 1e-3), rtol=1e-10)


def test_base_ramp_is_followed_without_offset(model):
    """Eq. 3 with w = wd + c at constant base velocity gives K c = 0: the plate moves
    with the base."""
    stepper = PlantStepper(model.realisation([Response("M1", "z"), Response("M2", "x")]))
    rate = 1e-3  # m/s
    h, t = 1e-3, 0.0
    for k in range(8000):
        u = np.zeros(20)
        u[8 + 2], u[14 + 2] = rate * t, rate  # base_z and base_z_dot
        y = stepper.step(t, h, u)
        t += h
    assert y[0] == pytest.approx(rate * t, rel=1e-9)
    assert abs(y[1]) < 1e-12


@pytest.mark.parametrize("tau", [1e-3, 1.37e-3, 2.5e-4])
def test_delayed_voltage_is_the_step_response_shifted(model, tau):
    delayed = model.with_effect("time_delay", tau=tau)
    stepper = PlantStepper(delayed.realisation(OUTPUTS))
    u = np.zeros(20)
    u[2] = 1.0
    t, h = 0.0, 1e-3
    for _ in range(300):
        y = stepper.step(t, h, u)
        t += h
    want = held_response(model, OUTPUTS, u, t - tau)
    np.testing.assert_allclose(y, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
    assert np.all(stepper.initial_outputs(u) == 0.0)  # the line starts empty


def test_a_retried_step_equals_a_single_one(model):
    delayed = model.with_effect("time_delay", tau=1.3e-3)
    a, b = (PlantStepper(delayed.realisation(OUTPUTS)) for _ in range(2))
    rng = np.random.default_rng(0)
    t = 0.0
    for k in range(50):
        u = np.zeros(20)
        u[:8] = rng.normal(size=8)
        if k == 20:  # b tries a step, rolls back and retries it with other inputs
            saved = b.snapshot()
            b.step(t, 1e-3, u * 3.0)
            b.restore(saved)
        ya, yb = a.step(t, 1e-3, u), b.step(t, 1e-3, u)
        t += 1e-3
    np.testing.assert_array_equal(ya, yb)


def test_weak_friction_tends_to_the_linear_model(model):
    """A contact force far below the drive's makes the sub-stepped friction step the
    linear one."""
    u = np.zeros(20)
    u[0] = 1.0
    free = PlantStepper(model.realisation(OUTPUTS))
    rough = PlantStepper(model.with_effect("friction", F_c=1e-9).realisation(OUTPUTS))
    t = 0.0
    for _ in range(200):
        y0, y1 = free.step(t, 1e-3, u), rough.step(t, 1e-3, u)
        t += 1e-3
    np.testing.assert_allclose(y1, y0, rtol=1e-6)


def test_strong_friction_holds_the_plate(model):
    """A Coulomb force well above what the drive can push (1 V on A5, 7.5 N against
    four mounts of 20 N each) lets the plate creep only within the smoothing velocity."""
    u = np.zeros(20)
    u[4] = 1.0
    stepper = PlantStepper(model.with_effect("friction", F_c=20.0).realisation([0]))
    t = 0.0
    for _ in range(500):
        y = stepper.step(t, 1e-3, u)
        t += 1e-3
    static = held_response(model, [0], u, 5.0)  # where it would sit without friction
    assert np.all(np.isfinite(y)) and abs(y[0]) < 0.05 * abs(static[0])
