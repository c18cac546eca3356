"""Model against measurement: misfit in standard deviations, regions, data quality."""

import json

import numpy as np
import pytest

from avis.cli import main
from avis.diagnosis.compare import compare_campaign
from avis.identification.campaign_io import save_campaign
from avis.identification.synthetic import SyntheticNoise, analytic_campaign
from avis.physics import TableModel, reference_table


@pytest.fixture(scope="module")
def noisy():
    return analytic_campaign(reference_table(), noise=SyntheticNoise(), seed=3)


def test_noise_alone_reads_as_one_standard_deviation(noisy):
    result = compare_campaign(noisy, TableModel(reference_table()))
    # chi-square per point of pure noise: 1 within its scatter over ~1000 points.
    assert result.chi2_per_point == pytest.approx(1.0, abs=0.15)
    assert not result.regions
    assert "explains every test" in result.summary()


def test_a_wrong_stiffness_is_localised_to_the_vertical_tests(noisy):
    model = TableModel(reference_table().with_parameters(ks=11300.0 * 1.05))
    result = compare_campaign(noisy, model)
    failing = {r.test for r in result.regions}
    assert {"1", "2", "3", "4"} <= failing
    # ks does not act on the horizontal sway tests 9 and 11 (A6, A8 push along y, read x).
    assert "9" not in failing and "11" not in failing
    vertical = [r for r in result.regions if r.test == "1"]
    assert all(4.0 < r.f_lo and r.f_hi < 20.0 for r in vertical)
    rows = {row["test"]: row for row in result.per_test()}
    assert rows["1"]["chi2_per_point"] > 20 and rows["9"]["chi2_per_point"] < 2
    assert "test 1:" in result.summary() and "standard deviations" in result.summary()


def test_low_coherence_is_data_quality_not_model_failure(noisy):
    result = compare_campaign(noisy, TableModel(reference_table()))
    bands = [(t, a, b) for t, a, b, _ in result.unreliable]
    # SyntheticNoise puts coherence below 0.8 under about 3 Hz in every test (and at a
    # few anti-resonances, where the response itself nearly vanishes).
    for test in noisy.tests:
        low = [(a, b) for t, a, b in bands if t == test.id and a == test.frequency_hz[0]]
        assert low and 2.0 <= low[0][1] < 4.5, (test.id, low)
    assert "not a model failure" in result.summary()
    assert not result.regions


def test_error_measures_by_hand(noisy):
    model = TableModel(reference_table().with_parameters(e1=6.59 * 1.1))
    t = compare_campaign(noisy, model, band=(5.0, 20.0)).tests[0]
    d = np.linalg.norm((t.model - t.measured)[t.reliable])
    m = np.linalg.norm(t.measured[t.reliable])
    assert t.nrmse_db == pytest.approx(20 * np.log10(d / m))
    assert t.fit_percent == pytest.approx(100 * (1 - d / m))
    # A 10 % gain error on the only driven actuator: the misfit is a magnitude error.
    result = compare_campaign(noisy, model, band=(5.0, 20.0))
    assert {r.kind for r in result.regions if r.test == "1"} == {"magnitude"}
    assert all(r.sign.startswith("model too high (x1.1") for r in result.regions if r.test == "1")


def test_report_files_and_cli(noisy, tmp_path, capsys):
    folder = save_campaign(noisy, tmp_path / "campaign").parent
    bad = tmp_path / "table.toml"
    from avis.physics import save_table
    save_table(reference_table().with_parameters(kt=37600 * 0.9), bad)
    assert main(["compare", str(folder), "--table", str(bad), "--out", str(tmp_path / "out"),
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["fails"] and any(r["test"] == "8" for r in report["regions"])
    html = (tmp_path / "out" / "compare.html").read_text()
    assert html.count("data:image/png;base64,") == 2 and "Where the model fails" in html


class _ScaledModel:
    """The reference model times a complex factor: a misfit of known ratio and phase."""

    def __init__(self, factor):
        self.factor = factor
        self.model = TableModel(reference_table())

    def frequency_response(self, f, drive, response):
        return self.factor * self.model.frequency_response(f, drive, response)


@pytest.mark.parametrize("factor, words", [
    (-3.0, ("model too high (x", " deg")),     # 3 times too high, antiphase
    (-125.0, ("model too high (x", " deg")),
    (0.5, ("model too low (x",)),
    (np.exp(0.3j), ("model leads by 17 deg",)),
])
def test_direction_words_are_true_for_large_errors(noisy, factor, words):
    """Issue 8: the words come from |model| / |measured| and arg(model / measured), so a
    model 3-125 times too high in antiphase is never called too low."""
    result = compare_campaign(noisy, _ScaledModel(factor), band=(5.0, 20.0))
    assert result.regions
    for r in result.regions:
        for w in words:
            assert w in r.sign, (r.sign, factor)
        assert "too low" not in r.sign or abs(factor) < 1
    ratio = np.median([r.magnitude_ratio for r in result.regions])
    assert ratio == pytest.approx(abs(factor), rel=0.05)
    phase = np.median([abs(r.phase_deg) for r in result.regions])
    assert phase == pytest.approx(abs(np.degrees(np.angle(factor))), abs=3.0)
