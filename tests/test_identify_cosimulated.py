"""Identification from campaigns measured by co-simulation of the reference plant FMU
(issue 4, "Checks"): the whole chain `avis measure` -> `avis identify`.

Ground truth: the reference table's parameters, from which the plant FMU was built. Every
start is 30 % off the truth, alternately up and down (e1 +30 %, e2 -30 %, ...), so no
common scale of the parameters hides an error; the joint fit adds three starts perturbed
with seed 0.

Campaigns (each measured once per module):

* noise-free: ``MeasureOptions()`` as `avis measure` uses it (64 s records, 8 s Welch
  segments, 15 averages, 1 ms step, 1 V rms);
* noisy: white accelerometer noise of 1e-3 m/s^2 rms (a general-purpose piezoelectric
  accelerometer's broadband noise) and ground motion of 100 um rms per axis, flat in
  0.5-3 Hz, which keeps the coherence of every test below 0.9 everywhere under 3 Hz; with
  128 s records and 32 s Welch segments (7 averages). Why 32 s: the Hann window's
  resolution bias (about (df / B_r)^2 / 3 at a mode of half-power bandwidth B_r = 2.1-3 Hz)
  raises the fitted dampings. With d2 tied to d1 (the paper's assumption, now the
  default), d1 is fitted from the x and the y tests, so its standard error is about
  1/sqrt(2) of what it was and the bias counts for more of it: at 16 s segments d1 came
  out at +3.03 standard errors (seed 20240; +1.90 at seed 1). 32 s segments cut the bias
  fourfold; the largest |error / SE| was then 1.75, 1.61, 2.71 at seeds 20240, 1, 2
  (measured 2026-12-16 with a script looping over seeds around this module's settings).
  The 100 um ground motion (not the 50 um default) keeps the coherence under 3 Hz below
  0.9 with only 7 averages (few averages bias the coherence estimate up).

Run with ``-rP`` to see the measured errors printed by each test.
"""

from __future__ import annotations

import numpy as np
import pytest

from avis.harness.measure import GroundNoise, MeasureOptions, measure_campaign
from avis.identification.campaign_io import load_campaign, save_campaign
from avis.identification.fit import identify
from avis.identification.table1 import IDENTIFIED_PARAMETERS
from avis.physics import reference_table

pytestmark = pytest.mark.slow

TRUE = reference_table().parameters()
START = {n: TRUE[n] * (1.3 if k % 2 == 0 else 0.7) for k, n in enumerate(IDENTIFIED_PARAMETERS)}
#: The joint fit's settings, the same for every campaign so round trips compare like with like.
JOINT = dict(method="joint", start=START, starts=4, seed=0)

NOISY_OPTIONS = MeasureOptions(duration_s=128.0, segment_s=32.0, sensor_noise=1e-3,
                               ground_noise=GroundNoise(rms_m=100e-6), keep_timeseries=True)


def _silent(line: str) -> None:
    pass


def _relative_errors(result) -> dict[str, float]:
    return {n: result.values[n] / TRUE[n] - 1.0 for n in result.parameter_names}


def _worst(errors: dict[str, float]) -> tuple[str, float]:
    name = max(errors, key=lambda n: abs(errors[n]))
    return name, errors[name]


def _summary(label: str, errors: dict[str, float]) -> str:
    name, worst = _worst(errors)
    return (f"{label}: worst {name} {100 * worst:+.3f} %; "
            + ", ".join(f"{n} {100 * e:+.3f}" for n, e in errors.items()))


@pytest.fixture(scope="module")
def clean_campaign(plant_fmu):
    return measure_campaign(plant_fmu, None, MeasureOptions(), progress=_silent)[0]


@pytest.fixture(scope="module")
def noisy_measurement(plant_fmu):
    return measure_campaign(plant_fmu, None, NOISY_OPTIONS, progress=_silent)


@pytest.fixture(scope="module")
def noisy_joint(noisy_measurement):
    return identify(noisy_measurement[0], **JOINT)


def test_noise_free_joint_recovers_every_parameter_within_half_a_percent(clean_campaign):
    result = identify(clean_campaign, **JOINT)
    errors = _relative_errors(result)
    print(_summary("noise-free, joint", errors), f"; reduced chi2 {result.reduced_chi2:.3f}")
    name, worst = _worst(errors)
    # Measured 0.22 % (d4): the dampings carry the 8 s segments' Hann bias, the rest < 0.06 %.
    assert abs(worst) < 5e-3, (name, worst)
    # the four starts reach the same minimum: the 30 % start is not in a local one
    costs = [s.cost for s in result.starts]
    assert max(costs) - min(costs) < 1e-6 * min(costs)


def test_noise_free_paper_method_within_one_percent(clean_campaign):
    """The paper's unweighted group-wise Eq. 4 does not reach 0.5 % on the same data
    (measured 0.74 %, d5): with every point weighted alike it leans on the leakage-
    scattered points the joint fit down-weights. 1 % is what it achieves."""
    result = identify(clean_campaign, method="paper", start=START, starts=1)
    errors = _relative_errors(result)
    print(_summary("noise-free, paper", errors), f"; notes {list(result.notes)}")
    name, worst = _worst(errors)
    assert abs(worst) < 1e-2, (name, worst)


def test_noisy_campaign_has_coherence_below_0p9_under_3_hz(noisy_measurement):
    campaign, _ = noisy_measurement
    highest = {t.id: float(t.coherence[t.frequency_hz < 3.0].max()) for t in campaign.tests}
    print("highest coherence under 3 Hz by test:", {k: round(v, 3) for k, v in highest.items()})
    assert len(highest) == 12 and max(highest.values()) < 0.9, highest
    # and the ground does reach the fitting band's lower edge (2.5-3 Hz)
    assert all(t.coherence[(t.frequency_hz >= 2.5) & (t.frequency_hz < 3.0)].min() < 0.9
               for t in campaign.tests)


def _assert_identifies_the_same(back, joint, label: str, *, values: float, errors: float):
    """The joint identification of the campaign read ``back`` equals ``joint``: every value
    to ``values`` and every standard error to ``errors`` (relative)."""
    again = identify(back, **JOINT)
    worst = max(abs(again.values[n] / joint.values[n] - 1) for n in IDENTIFIED_PARAMETERS)
    print(f"{label} round trip: largest relative change of a value {worst:.2e}")
    for n in IDENTIFIED_PARAMETERS:
        assert again.values[n] == pytest.approx(joint.values[n], rel=values, abs=0)
        assert again.standard_errors[n] == pytest.approx(joint.standard_errors[n], rel=errors)


def test_noisy_joint_within_3_percent_and_3_standard_errors(noisy_joint):
    errors = _relative_errors(noisy_joint)
    normalised = {n: (noisy_joint.values[n] - TRUE[n]) / noisy_joint.standard_errors[n]
                  for n in noisy_joint.parameter_names}
    print(_summary("noisy, joint", errors), f"; reduced chi2 {noisy_joint.reduced_chi2:.3f}")
    print("(estimate - truth) / standard error:",
          ", ".join(f"{n} {z:+.2f}" for n, z in normalised.items()))
    name, worst = _worst(errors)
    assert abs(worst) < 3e-2, (name, worst)
    name, z = _worst(normalised)
    assert abs(z) < 3.0, (name, z, noisy_joint.standard_errors[name])
    assert noisy_joint.covariance_kind == "absolute"


def test_uff_58_round_trip_gives_the_same_identification(noisy_measurement, noisy_joint, tmp_path):
    """UFF 58 binary holds float64 abscissa and ordinates, the coherence as a second set
    and the averages in an id line: the campaign read back is bit for bit the measured
    one, so the identification repeats the same arithmetic. rtol 1e-12 rather than
    equality only so that a threaded BLAS summing in another order cannot fail it."""
    campaign, _ = noisy_measurement
    save_campaign(campaign, tmp_path, data_format="uff")
    assert sorted(p.name for p in tmp_path.glob("*.uff")) == sorted(
        f"test_{t.id}.uff" for t in campaign.tests)
    back = load_campaign(tmp_path)
    for a, b in zip(campaign.tests, back.tests):
        assert np.array_equal(a.frequency_hz, b.frequency_hz) and np.array_equal(a.H, b.H)
        assert np.array_equal(a.coherence, b.coherence) and a.averages == b.averages
    _assert_identifies_the_same(back, noisy_joint, "UFF 58", values=1e-12, errors=1e-9)


def test_time_series_round_trip_gives_the_same_identification(noisy_measurement, noisy_joint,
                                                              tmp_path):
    """The records are written with 17 significant digits (exact), and load_campaign
    re-estimates H1 with the same Welch settings and hold correction: the FRFs agree to
    rounding (measured 1.3e-16; the drive signal is recovered from the weighted voltage
    columns by least squares). Such differences move a least-squares optimum by about
    cond(J) times as much, so the values are held to 1e-9 relative."""
    campaign, series = noisy_measurement
    assert set(series) == {t.id for t in campaign.tests}
    save_campaign(campaign, tmp_path, timeseries=series)
    back = load_campaign(tmp_path)
    for a, b in zip(campaign.tests, back.tests):
        assert np.array_equal(a.frequency_hz, b.frequency_hz) and a.averages == b.averages
        np.testing.assert_allclose(b.H, a.H, rtol=1e-13, atol=0)
        np.testing.assert_allclose(b.coherence, a.coherence, rtol=0, atol=1e-13)
    _assert_identifies_the_same(back, noisy_joint, "time-series", values=1e-9, errors=1e-6)
