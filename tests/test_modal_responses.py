"""TableModel.frequency_responses (the modal form a diagnosis evaluates its twelve tests
with) against TableModel.frequency_response one test at a time (a stacked solve of the
second-order system per frequency: another method, the reference)."""

import numpy as np
import pytest

from avis.diagnosis.effect_fit import CampaignData, FrfModel
from avis.identification.synthetic import analytic_campaign
from avis.identification.table1 import TABLE1_TESTS
from avis.physics import Response, TableModel, reference_table

F = np.linspace(0.5, 100.0, 400)
QUANTITIES = ("displacement", "velocity", "acceleration")


def _tests(quantity="displacement"):
    return [(dict(t.drive), Response(t.point, t.direction, quantity)) for t in TABLE1_TESTS]


def _one_by_one(model, tests, f=F):
    return np.array([model.frequency_response(f, d, r) for d, r in tests])


def _relative(a, b):
    """Largest |a - b| relative to |b|, with a floor of 1e-6 of each test's largest
    response (a node of the response has no relative error to speak of)."""
    floor = 1e-6 * np.abs(b).max(axis=1, keepdims=True)
    return float(np.max(np.abs(a - b) / (np.abs(b) + floor)))


# typical values, and one effect of each kind of state it adds (drive path, base frame,
# elastic mode, moving masses)
MODELS = {
    "rigid": [],
    "actuator_lag": [("actuator_lag", {"tau": 2e-3})],
    "time_delay + highpass": [("time_delay", {"tau": 1e-3}), ("sensor_highpass", {"f_hp": 2.0})],
    "base_compliance": [("base_compliance", {"m_b": 15.0, "k_z": 4e6, "k_h": 3e6})],
    "plate_mode": [("plate_mode", {"f_p": 55.0, "zeta_p": 0.02})],
    "reaction_mass": [("reaction_mass", {"m_a": 0.2, "k_a": 3e4, "d_a": 5.0, "k_c": 1e4,
                                         "d_c": 2.0})],
    "back_emf + mount_damping": [("back_emf", {}), ("mount_damping", {})],
}


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("quantity", QUANTITIES)
def test_the_modal_form_gives_the_stacked_solves_numbers(name, quantity):
    model = TableModel(reference_table(), MODELS[name])
    tests = _tests(quantity)
    assert model.modal_form_applies(F)  # the modal path ran
    assert _relative(model.frequency_responses(F, tests), _one_by_one(model, tests)) < 1e-10


def test_velocity_and_acceleration_are_s_and_s2_times_the_displacement():
    model = TableModel(reference_table(), MODELS["plate_mode"])
    s = 2j * np.pi * F
    x, v, a = (model.frequency_responses(F, _tests(q)) for q in QUANTITIES)
    np.testing.assert_allclose(v, s * x, rtol=1e-12)
    np.testing.assert_allclose(a, s ** 2 * x, rtol=1e-12)


def test_a_model_beyond_the_limits_is_solved_one_test_at_a_time():
    # a 1.2 kg frame with a 12 mm radius of gyration about x on a stiff floor (values
    # drawn across the bounds): a rocking mode at some 6e10 rad/s, where the modal form's
    # rounding shows (the reason for the limit)
    stiff = TableModel(reference_table(), [("base_compliance", {
        "m_b": 1.184, "r_x": 0.01196, "r_y": 0.2166, "r_z": 0.207, "depth": 0.0308,
        "k_h": 2.439e8, "k_z": 4.594e7, "k_rx": 2.991e9, "k_ry": 1.376e5, "k_rz": 128.8,
        "h_e": -0.045, "beta_h": 0.00245, "beta_v": 0.00367})])
    tests = _tests()
    lam = stiff._modal_form()[0]
    assert np.max(np.abs(lam)) > stiff.MODAL_SPREAD_LIMIT * 2 * np.pi * F.max()
    assert not stiff.modal_form_applies(F)
    reference = _one_by_one(stiff, tests)
    np.testing.assert_array_equal(stiff.frequency_responses(F, tests), reference)

    class NoLimits(TableModel):
        MODAL_CONDITION_LIMIT = np.inf
        MODAL_SPREAD_LIMIT = np.inf
    unguarded = NoLimits(stiff.table, stiff.effects)
    assert _relative(unguarded.frequency_responses(F, tests), reference) > 1e-8


def test_a_defective_model_is_solved_one_test_at_a_time():
    # reaction masses on no spring: free masses, double integrators (Jordan blocks at 0)
    free = TableModel(reference_table(), [("reaction_mass", {"m_a": 0.2})])
    assert free._modal_form()[3] >= free.MODAL_CONDITION_LIMIT
    assert not free.modal_form_applies(F)
    tests = _tests("acceleration")
    np.testing.assert_array_equal(free.frequency_responses(F, tests), _one_by_one(free, tests))


def test_an_amplitude_dependent_model_is_refused():
    model = TableModel(reference_table(), [("friction", {"F_c": 0.5})])
    assert model.amplitude_dependent
    with pytest.raises(ValueError, match="friction"):
        model.frequency_responses(F, _tests())


def test_campaign_residuals_batched_equal_the_test_by_test_ones():
    campaign = analytic_campaign(reference_table())
    data = CampaignData(campaign, (0.5, 25.0))
    model = FrfModel(TableModel(reference_table(), MODELS["plate_mode"]), data.drive_band)

    class OneByOne:  # the same model without frequency_responses
        amplitude_dependent = False

        def frequency_response(self, *args, **kwargs):
            return model.frequency_response(*args, **kwargs)

    for subset in (False, True):
        # the fits' residuals (the stacked solve, tests batched): the same bits
        np.testing.assert_array_equal(data.residuals(model, subset=subset),
                                      data.residuals(OneByOne(), subset=subset))
        np.testing.assert_allclose(data.residuals(model, subset=subset, modal=True),
                                   data.residuals(OneByOne(), subset=subset),
                                   rtol=1e-9, atol=1e-9)
    # points added to the fit subset are evaluated from then on (the kept grids renewed)
    before = data.n_fit_residuals
    missing = sorted(set(data.tests[0].frequency_hz) - set(data.tests[0].frequency_hz[data.fit_index[0]]))
    assert data.augment(missing[:3]) > 0
    r = data.residuals(model, subset=True)
    assert len(r) == data.n_fit_residuals > before
    np.testing.assert_array_equal(r, data.residuals(OneByOne(), subset=True))


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("quantity", QUANTITIES)
def test_the_stacked_batch_is_the_one_test_solve_bit_for_bit(name, quantity):
    """frequency_responses(modal=False), what fits evaluate: the very numbers of
    frequency_response test by test (a fit's path follows its rounding)."""
    model = TableModel(reference_table(), MODELS[name])
    tests = _tests(quantity)
    np.testing.assert_array_equal(model.frequency_responses(F, tests, modal=False),
                                  _one_by_one(model, tests))
