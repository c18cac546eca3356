"""The scripted Table 1 tests on the plant FMU, against the model they must reproduce.

Ground truth: the continuous model of the physics core (``TableModel.A``,
``TableModel.B_voltage`` and the displacement output row), sampled here by scipy's
matrix exponential -- not by the FMU's own discretisation. The master holds each
voltage over a step, so the sampled displacement per volt of the held samples is

    X(z) = C (z I - Phi)^-1 Gamma w,   z = exp(j w h),

with Phi = e^{A h}, Gamma = int_0^h e^{A s} ds B. The measurement divides its H1 by the
hold's response sinc(f h) e^{-j pi f h}, so it must equal X(z) / ZOH(f); that in turn is
the continuous X/V up to the aliases of the sampling (checked below to be < 0.1 %).

Tolerance: a noise-free Welch H1 still scatters, because a finite window cuts the
response of inputs before it (leakage); Bendat and Piersol's random error of |H1|,
sigma = sqrt((1 - g2) / (2 n g2)), applies with the measured coherence g2 and n
averages. The complex error has components of std sigma, so its modulus exceeds 5 sigma
with probability exp(-12.5) = 4e-6 per point: over the 12 x 141 points a false alarm is
below 1 %. Each point must lie within 5 sigma plus 0.5 % (the Hann-window bias at the
lightly damped peaks for an 8 s segment, 0.24 % measured on a 400 s record), and the
median error of every test must stay below 1 % (measured: 0.3 to 0.8 %).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from scipy.linalg import expm

from avis.cli import main as avis_main
from avis.errors import MeasureError
from avis.harness.measure import GroundNoise, MeasureOptions, measure_campaign
from avis.identification.campaign_io import load_campaign
from avis.identification.table1 import TABLE1_TESTS, DriveTest
from avis.physics import Response, TableModel, reference_table

H = 1e-3
OPTIONS = MeasureOptions(duration_s=40.0, segment_s=8.0, keep_timeseries=True, seed=7)
BAND = (2.5, 20.0)


@pytest.fixture(scope="module")
def model() -> TableModel:
    return TableModel(reference_table())


def sampled_x_per_volt(model: TableModel, f: np.ndarray, drive, point: str, axis: str,
                       h: float = H) -> np.ndarray:
    """X/V of the sampled, hold-driven plant, referred to the analog drive (divided by
    the zero-order hold's response)."""
    n, nu = model.A.shape[0], model.B_voltage.shape[1]
    F = np.zeros((n + nu, n + nu))
    F[:n, :n], F[:n, n:] = model.A, model.B_voltage
    E = expm(F * h)
    phi, gamma = E[:n, :n], E[:n, n:]
    C, _ = model.response_row(Response(point, axis, "displacement"))
    w = model.drive_vector(dict(drive))
    f = np.asarray(f, dtype=float)
    z = np.exp(2j * np.pi * f * h)
    x = np.array([C @ np.linalg.solve(zi * np.eye(n) - phi, gamma @ w) for zi in z])
    return x / (np.sinc(f * h) * np.exp(-1j * np.pi * f * h))


@pytest.fixture(scope="module")
def clean(plant_fmu):
    return measure_campaign(plant_fmu, TABLE1_TESTS, OPTIONS, progress=lambda s: None)


@pytest.fixture(scope="module")
def noisy(plant_fmu):
    options = MeasureOptions(duration_s=40.0, segment_s=8.0, seed=7, ground_noise=GroundNoise())
    return measure_campaign(plant_fmu, TABLE1_TESTS, options, progress=lambda s: None)[0]


def test_noise_free_frfs_equal_the_model_for_all_twelve_tests(clean, model):
    campaign, _ = clean
    assert [t.id for t in campaign.tests] == [t.id for t in TABLE1_TESTS]
    for test in campaign.tests:
        band = test.band(*BAND)
        assert test.quantity == "displacement" and band.frequency_hz.size == 141
        expected = sampled_x_per_volt(model, band.frequency_hz, test.drive, test.point,
                                      test.direction)
        error = np.abs(band.H / expected - 1.0)
        g2 = np.clip(band.coherence, 1e-6, 1.0)
        sigma = np.sqrt((1.0 - g2) / (2.0 * band.averages * g2))
        worst = np.argmax(error - 5 * sigma)
        assert np.all(error <= 5 * sigma + 0.005), (
            f"test {test.id}: {error[worst]:.4f} at {band.frequency_hz[worst]} Hz "
            f"(sigma {sigma[worst]:.4f})")
        assert np.median(error) < 0.01, f"test {test.id}: median error {np.median(error):.4f}"


def test_the_hold_correction_is_not_a_formality(clean, model):
    """Uncorrected, the held drive lags the continuous X/V by half a step (3.6 degrees
    at 20 Hz); corrected, the measurement is the continuous X/V up to aliases."""
    test = clean[0].test("1")
    band = test.band(2.5, 20.0)
    continuous = model.frequency_response(band.frequency_hz, test.drive, Response("M1", "z"))
    reference = sampled_x_per_volt(model, band.frequency_hz, test.drive, "M1", "z")
    # Aliases of the 1 kHz sampling: below 0.1 % in 2.5-20 Hz.
    assert np.max(np.abs(reference / continuous - 1.0)) < 1e-3
    hold = np.sinc(band.frequency_hz * H) * np.exp(-1j * np.pi * band.frequency_hz * H)
    lag = np.degrees(np.angle(hold[-1]))
    assert lag == pytest.approx(-3.6, abs=0.05)
    measured_phase = np.degrees(np.angle(band.H[-1] / continuous[-1]))
    assert abs(measured_phase) < abs(lag) / 4
    assert test.extra["hold_corrected_s"] == H


def test_ground_noise_spoils_low_frequencies_only(noisy, clean, model):
    """GroundNoise() (50 um rms per axis, flat 0.5-3 Hz): every test's coherence drops
    below 0.9 under 3 Hz; in 5-20 Hz it stays above 0.95 wherever the response is at
    least a fifth of its peak (at the anti-resonances of tests 3 and 4 the window's
    leakage lowers it noise-free too) and the ground costs less than 0.01 anywhere."""
    for test, reference in zip(noisy.tests, clean[0].tests):
        f = test.frequency_hz
        assert test.coherence[f < 3.0].min() < 0.9, f"test {test.id}"
        mid = (f >= 5.0) & (f <= 20.0)
        x = np.abs(model.frequency_response(f[mid], test.drive, Response(test.point, test.direction)))
        strong = x >= 0.2 * x.max()
        assert test.coherence[mid][strong].min() > 0.95, f"test {test.id}"
        assert np.max(reference.coherence[mid] - test.coherence[mid]) < 0.01, f"test {test.id}"


def test_conditioner_high_pass_shapes_the_frf(plant_fmu, model):
    options = MeasureOptions(duration_s=24.0, segment_s=8.0, conditioner_highpass_hz=1.0, seed=3)
    campaign, _ = measure_campaign(plant_fmu, TABLE1_TESTS[:1], options, progress=lambda s: None)
    band = campaign.tests[0].band(*BAND)
    sos = signal.butter(2, 1.0, btype="highpass", fs=1 / H, output="sos")
    _, hp = signal.sosfreqz(sos, worN=band.frequency_hz, fs=1 / H)
    ideal = sampled_x_per_volt(model, band.frequency_hz, {"A1": 1.0}, "M1", "z")
    error = np.abs(band.H / (ideal * hp) - 1.0)
    g2 = np.clip(band.coherence, 1e-6, 1.0)
    assert np.all(error <= 5 * np.sqrt((1 - g2) / (2 * band.averages * g2)) + 0.005)
    # The check discriminates: at 2.5 Hz the filter leads by ~35 degrees, so the
    # measurement is far from the ideal conditioner's.
    assert np.degrees(np.angle(hp[0])) == pytest.approx(35.0, abs=5.0)
    assert abs(band.H[0] / ideal[0] - 1.0) > 0.3
    assert "high-pass at 1 Hz" in campaign.tests[0].extra["conditioner"]


def test_same_seed_same_record(plant_fmu):
    options = MeasureOptions(duration_s=8.0, segment_s=4.0, seed=11,
                             ground_noise=GroundNoise(), sensor_noise=1e-3)
    a = measure_campaign(plant_fmu, TABLE1_TESTS[7:8], options, progress=lambda s: None)[0]
    b = measure_campaign(plant_fmu, TABLE1_TESTS[7:8], options, progress=lambda s: None)[0]
    np.testing.assert_array_equal(a.tests[0].H, b.tests[0].H)


def test_options_are_validated_all_at_once():
    with pytest.raises(MeasureError) as info:
        MeasureOptions(duration_s=-1.0, step_s=0.0, band=(5.0, 1.0), sensor_noise=-1.0,
                       overlap=1.5, seed=-2)
    text = str(info.value)
    for name in ("duration_s", "step_s", "band", "sensor_noise", "overlap", "seed"):
        assert name in text
    with pytest.raises(MeasureError, match="Nyquist"):
        MeasureOptions(band=(0.5, 600.0))
    with pytest.raises(MeasureError, match="rms_m"):
        GroundNoise(rms_m=-1.0)


def test_unmeasurable_tests_are_named(plant_fmu):
    tests = [DriveTest("p", {"A1": 1.0}, (0.1, 0.0, 0.0), "z", (), "x"),
             DriveTest("d", {"A1": 1.0}, "M1", (0.6, 0.8, 0.0), (), "x"),
             DriveTest("a", {"A9": 1.0}, "M1", "z", (), "x")]
    with pytest.raises(MeasureError) as info:
        measure_campaign(plant_fmu, tests, MeasureOptions(duration_s=8.0, segment_s=4.0),
                         progress=lambda s: None)
    problems = info.value.problems
    assert len(problems) == 3
    assert "test p" in problems[0] and "measurement point" in problems[0]
    assert "test d" in problems[1] and "not an axis" in problems[1]
    assert "test a" in problems[2] and "A9" in problems[2]


def test_cli_writes_a_uff_campaign(plant_fmu, tmp_path, capsys):
    out = tmp_path / "cli"
    code = avis_main(["measure", "--fmu", str(plant_fmu), "--tests", "1,12", "--duration", "8",
                         "--segment", "4", "--uff", "--ground-noise", "5e-5", str(out)])
    assert code == 0
    assert "test 12 (2/2)" in capsys.readouterr().err
    campaign = load_campaign(out)
    assert [t.id for t in campaign.tests] == ["1", "12"]
    assert (out / "test_1.uff").is_file()
    assert campaign.extra["measurement"]["ground_noise"]["rms_m"] == 5e-5
    assert avis_main(["measure", "--fmu", str(plant_fmu), "--tests", "13", str(out)]) == 2
