"""Identification (issue 4, "Fitting"): recovery of the reference table from campaigns
computed from the model itself, honesty of the standard errors, identifiability
warnings, the written table, the figures and the CLI hook.

Ground truth: the reference table's parameters; the campaigns are the exact FRFs of
:class:`avis.physics.TableModel` (checked against the fast fitting model below), with
H1 random errors of known standard deviation where noise is wanted.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from avis.identification.fit import IdentificationError, fit_set, identify
from avis.identification.figures import PAPER_FIGURE_TESTS, write_figures
from avis.identification.residuals import measurement_sigma, table_model_factory
from avis.identification.synthetic import SyntheticNoise, analytic_campaign
from avis.identification.table1 import IDENTIFIED_PARAMETERS, PAPER_VALUES, TABLE1_TESTS
from avis.physics import Response, TableModel, load_table, reference_table, save_table

TRUE = reference_table().parameters()
# 30 % off, alternating up and down so no common scale hides an error
START = {n: TRUE[n] * (1.3 if k % 2 == 0 else 0.7) for k, n in enumerate(IDENTIFIED_PARAMETERS)}


def _relative_errors(result):
    return {n: result.values[n] / TRUE[n] - 1 for n in result.parameter_names}


@pytest.fixture(scope="module")
def exact_campaign():
    return analytic_campaign(reference_table())


@pytest.fixture(scope="module")
def noisy_campaign():
    return analytic_campaign(reference_table(), noise=SyntheticNoise(), seed=0)


@pytest.fixture(scope="module")
def noisy_joint(noisy_campaign):
    return identify(noisy_campaign, start=START, starts=2)


def test_fast_model_equals_table_model():
    # The fitting model (batched 6x6 solve, cached unit matrices) against the physics
    # core's state-space FRF, with lengths changed too; agreement to rounding.
    values = dict(ks=12000.0, kt=30000.0, kr=1000.0, L6=0.06, L1=0.40, e3=5.0, Izz=0.4, d2=100.0)
    slow = TableModel(reference_table().with_parameters(values))
    fast = table_model_factory(reference_table())(values)
    f = np.linspace(0.3, 30, 97)
    for quantity in ("displacement", "velocity", "acceleration"):
        for t in TABLE1_TESTS:
            r = Response(t.point, t.direction, quantity)
            np.testing.assert_allclose(fast.frequency_response(f, t.drive, r),
                                       slow.frequency_response(f, t.drive, r), rtol=1e-10, atol=0)


def test_measurement_sigma_follows_coherence_and_averages(noisy_campaign):
    test = noisy_campaign.tests[0]
    sigma, absolute = measurement_sigma(test)
    g2, n = test.coherence, test.averages
    expected = np.abs(test.H) * np.maximum(np.sqrt((1 - g2) / (2 * n * g2)), 1e-3)
    np.testing.assert_allclose(sigma, expected, rtol=1e-12)
    assert absolute
    # perfect coherence: the 0.1 % floor keeps the weights finite
    exact = analytic_campaign(reference_table()).tests[0]
    np.testing.assert_allclose(measurement_sigma(exact)[0], 1e-3 * np.abs(exact.H), rtol=1e-12)


def test_joint_recovers_exact_campaign_from_30_percent_off(exact_campaign):
    result = identify(exact_campaign, start=START, starts=1)
    errors = _relative_errors(result)
    worst = max(errors, key=lambda n: abs(errors[n]))
    assert abs(errors[worst]) < 5e-3, (worst, errors[worst])
    # exact data: the optimum is the truth to solver precision, far inside 0.5 %
    assert abs(errors[worst]) < 1e-6


def test_paper_method_recovers_exact_campaign_from_30_percent_off(exact_campaign):
    result = identify(exact_campaign, method="paper", start=START, starts=1)
    errors = _relative_errors(result)
    worst = max(errors, key=lambda n: abs(errors[n]))
    assert abs(errors[worst]) < 5e-3, (worst, errors[worst])
    assert result.method == "paper" and result.cost == pytest.approx(result.eq4_error, rel=1e-6)


def test_noisy_campaign_has_low_coherence_below_3_hz(noisy_campaign):
    for t in noisy_campaign.tests:
        low = t.frequency_hz < 3.0
        assert np.all(t.coherence[low] < 0.9), t.id
        assert np.median(t.coherence[(t.frequency_hz > 5) & (t.frequency_hz < 15)]) > 0.98


def test_joint_noisy_within_3_percent_and_3_standard_errors(noisy_joint):
    for n in IDENTIFIED_PARAMETERS:
        value, se = noisy_joint.values[n], noisy_joint.standard_errors[n]
        assert abs(value / TRUE[n] - 1) < 0.03, n
        assert abs(value - TRUE[n]) < 3 * se, (n, (value - TRUE[n]) / se)
    # weights are the true noise: chi^2 per degree of freedom near 1 (1704 residuals)
    assert noisy_joint.covariance_kind == "absolute"
    assert 0.85 < noisy_joint.reduced_chi2 < 1.15
    assert all(0.6 < t.chi2_per_point < 1.5 for t in noisy_joint.tests)


def test_joint_standard_errors_are_honest():
    # Normalised errors (estimate - truth) / standard error over 20 parameters and 4
    # seeds: if the standard errors are right they have unit spread (the spread of a
    # sample of 80 is about 1 +- 0.08; correlated parameters widen that a little).
    z = []
    for seed in range(1, 5):
        campaign = analytic_campaign(reference_table(), noise=SyntheticNoise(), seed=seed)
        result = identify(campaign, starts=1)
        z += [(result.values[n] - TRUE[n]) / result.standard_errors[n] for n in IDENTIFIED_PARAMETERS]
    z = np.array(z)
    assert 0.7 < z.std() < 1.3, z.std()
    assert abs(z.mean()) < 0.4


def test_paper_method_noisy_within_3_percent_with_honest_standard_errors():
    z = []
    for seed in range(3):
        campaign = analytic_campaign(reference_table(), noise=SyntheticNoise(), seed=seed)
        result = identify(campaign, method="paper", start=START, starts=1)
        for n in IDENTIFIED_PARAMETERS:
            assert abs(result.values[n] / TRUE[n] - 1) < 0.03, (seed, n)
            z.append((result.values[n] - TRUE[n]) / result.standard_errors[n])
    z = np.array(z)
    assert np.all(np.abs(z) < 4)
    assert 0.6 < z.std() < 1.4, z.std()


def test_well_posed_campaign_warns_only_about_the_torsion_pair(noisy_joint):
    # Test 12 alone fixes Izz and kr; their correlation (0.98) is real, the rest is clean.
    flagged = {w.parameter for w in noisy_joint.warnings}
    assert flagged <= {"Izz", "kr"}
    assert all(w.reason == "correlation" for w in noisy_joint.warnings)


def test_common_scale_is_flagged_as_unidentifiable(noisy_campaign):
    # Scaling M, K, D and E together leaves every X/V unchanged: with m (which the paper
    # takes as known) and d2 also free, J^T J is singular along that direction.
    result = identify(noisy_campaign, parameters=IDENTIFIED_PARAMETERS + ("m", "d2"), starts=1)
    singular = [w for w in result.warnings_for("m") if w.reason == "singular"]
    assert singular and singular[0].partner in IDENTIFIED_PARAMETERS + ("d2",)
    assert singular[0].value < 1e-6
    assert math.isinf(result.standard_errors["m"])
    assert "cannot separate" in result.report()


def test_mass_with_d2_held_is_flagged_by_correlation(noisy_campaign):
    # d2 held at its true value (no tie) breaks the common scale only weakly
    result = identify(noisy_campaign, parameters=IDENTIFIED_PARAMETERS + ("m",), starts=1,
                      ties={})
    warned = result.warnings_for("m")
    assert any(w.reason == "correlation" and w.partner is not None for w in warned)
    # with d2 tied to d1 (the default) the common scale is exact again: m is singular
    tied = identify(noisy_campaign, parameters=IDENTIFIED_PARAMETERS + ("m",), starts=1)
    assert any(w.reason == "singular" for w in tied.warnings_for("m"))


def test_parameter_no_test_depends_on_is_flagged():
    tests = [t for t in TABLE1_TESTS if t.id in ("1", "2", "3", "4")]
    campaign = analytic_campaign(reference_table(), noise=SyntheticNoise(), seed=1, tests=tests)
    result = identify(campaign, parameters=("e1", "e2", "e3", "e4", "ks", "d3", "e5"), starts=1)
    warned = result.warnings_for("e5")
    assert any(w.reason == "singular" for w in warned)
    assert math.isinf(result.standard_errors["e5"])
    assert not result.warnings_for("e1")


def test_paper_method_refuses_a_parameter_no_group_identifies(exact_campaign):
    with pytest.raises(IdentificationError, match="d2"):
        identify(exact_campaign, method="paper", parameters=IDENTIFIED_PARAMETERS + ("d2",))


def test_report_and_json_list_the_paper_values(noisy_joint):
    data = json.loads(noisy_joint.to_json())
    by_name = {p["name"]: p for p in data["parameters"]}
    assert set(by_name) == set(IDENTIFIED_PARAMETERS)
    assert by_name["ks"]["paper_value"] == PAPER_VALUES["ks"]
    assert by_name["ks"]["difference_to_paper"] == pytest.approx(noisy_joint.values["ks"] / 11300 - 1)
    assert len(data["correlation"]["matrix"]) == 20 and len(data["tests"]) == 12
    report = noisy_joint.report()
    assert "paper (T1)" in report and "11300" in report


def test_fitted_table_written_and_reloaded(noisy_joint, noisy_campaign, tmp_path):
    path = save_table(noisy_joint.table, tmp_path / "identified.toml")
    reloaded = load_table(path)
    for n in IDENTIFIED_PARAMETERS:
        assert reloaded.parameters()[n] == pytest.approx(noisy_joint.values[n], rel=1e-12)
    # the reloaded table reproduces the measured FRF within the noise (about 1 %)
    t = noisy_campaign.test("1").band(2.5, 20)
    model = TableModel(reloaded).frequency_response(t.frequency_hz, t.drive, t.response)
    assert np.linalg.norm(model - t.H) / np.linalg.norm(t.H) < 0.03


def test_figures_written_with_the_plotted_data(noisy_joint, noisy_campaign, tmp_path):
    paths = write_figures(noisy_joint, noisy_campaign, tmp_path)
    assert set(paths) == set(PAPER_FIGURE_TESTS) | {"correlation"}
    for key, path in paths.items():
        assert path.stat().st_size > 20_000, key
    for test_id in PAPER_FIGURE_TESTS:
        data = np.loadtxt(paths[test_id].with_suffix(".csv"), delimiter=",", skiprows=1)
        t = noisy_campaign.test(test_id)
        np.testing.assert_allclose(data[:, 0], t.frequency_hz)
        np.testing.assert_allclose(data[:, 1] + 1j * data[:, 2], t.H, rtol=1e-9)
        expected = TableModel(noisy_joint.table).frequency_response(t.frequency_hz, t.drive, t.response)
        np.testing.assert_allclose(data[:, 3] + 1j * data[:, 4], expected, rtol=1e-8)
    corr = np.loadtxt(paths["correlation"].with_suffix(".csv"), delimiter=",", skiprows=1)
    np.testing.assert_allclose(corr, noisy_joint.correlation, atol=1e-12)


def test_cli_hook_writes_table_and_prints_json(noisy_campaign, tmp_path, capsys):
    from avis.identification.campaign_io import save_campaign
    from avis.cli import main as avis_main

    folder = tmp_path / "campaign"
    save_campaign(noisy_campaign, folder)
    out = tmp_path / "out"
    rc = avis_main(["identify", str(folder), "--out", str(out), "--json", "--starts", "1",
                    "--figures", "5"])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    values = {p["name"]: p["value"] for p in data["parameters"]}
    assert all(abs(values[n] / TRUE[n] - 1) < 0.03 for n in IDENTIFIED_PARAMETERS)
    reloaded = load_table(out / "identified_table.toml")
    assert reloaded.parameters()["ks"] == pytest.approx(values["ks"], rel=1e-12)
    assert (out / "figures" / "test_5.png").stat().st_size > 20_000
    assert not (out / "figures" / "test_1.png").exists()


# --------------------------------------------------------------------------- the fit set
def test_d2_is_tied_to_d1_by_default_and_a_3_percent_off_table_is_recovered():
    """Issue 8: a table 3 % off Table 1 in every unknown, with d2 = d1 as the paper
    assumes, measured without noise, started from Table 1: every parameter comes back
    within 0.5 % (with d2 held at 279 instead it cannot: the misfit is misread)."""
    rng = np.random.default_rng(11)
    signs = rng.choice([-1.0, 1.0], len(IDENTIFIED_PARAMETERS))
    truth = {n: TRUE[n] * (1 + 0.03 * s) for n, s in zip(IDENTIFIED_PARAMETERS, signs)}
    truth["d2"] = truth["d1"]
    # the engineer starts from Table 1: the campaign's table is the reference table
    campaign = analytic_campaign(reference_table().with_parameters(truth),
                                 start_table=reference_table())
    result = identify(campaign, starts=1)
    assert result.ties == {"d2": "d1"}
    assert "d2" not in result.fixed and "L1" in result.fixed
    errors = {n: result.values[n] / truth[n] - 1 for n in result.parameter_names}
    assert max(abs(e) for e in errors.values()) < 0.005, errors
    assert result.table.parameters()["d2"] == result.values["d1"]
    assert "tied: d2 = d1" in result.report()
    untied = identify(campaign, starts=1, ties={})
    assert untied.fixed["d2"] == TRUE["d2"]
    assert untied.reduced_chi2 > 100 * max(result.reduced_chi2, 1e-12)


def test_free_and_fix_change_the_fit_set():
    table = reference_table()
    names, ties = fit_set(table, free=["d2"], fix=["L6"])
    assert "d2" in names and "L6" not in names and ties == {}
    names, ties = fit_set(table, fix=["d1"])
    assert "d1" not in names and ties == {}  # a tie whose source is held goes with it
    with pytest.raises(IdentificationError, match="unknown parameter"):
        fit_set(table, free=["dd"])
    with pytest.raises(IdentificationError, match="both free and fixed"):
        fit_set(table, free=["m"], fix=["m"])
