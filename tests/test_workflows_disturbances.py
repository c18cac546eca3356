"""VC floors on their own curve, the excited band, PSD files and the transmissibility cut.

Ground truth: the VC curve values themselves (IEST-RP-CC012 levels in VC_CURVES), the
band edges of IEC 61260-1, and the plant model's transmissibility.
"""

from __future__ import annotations

import numpy as np
import pytest

from avis.errors import DisturbanceError
from avis.harness.disturbances import (VC_CURVES, band_limited_random, excited_band, floor_motion,
                                       read_psd_csv, sine, swept_sine, third_octave_bands)

STEP = 1e-3


@pytest.mark.parametrize("curve", list(VC_CURVES))
def test_vc_floor_meets_its_own_curve_with_every_seed(curve):
    for seed in range(12):
        for duration in (4.5, 20.0):
            motion = floor_motion(curve, duration, STEP, axes=("x", "z"), seed=seed)
            for axis in ("x", "z"):
                spectrum = motion.third_octave(axis)
                # deterministic band levels: on the curve to rounding in all 20 bands
                assert spectrum.centre_hz.size == 20
                np.testing.assert_allclose(spectrum.rms_velocity, VC_CURVES[curve], rtol=1e-9)
                assert motion.meets(curve, axis=axis)
                assert spectrum.best_class() == curve
    stricter = {"VC-A": "VC-B", "VC-B": "VC-C", "VC-C": "VC-D", "VC-D": "VC-E"}.get(curve)
    if stricter:
        assert not motion.meets(stricter)


def test_vc_floor_velocity_is_the_derivative_and_stays_in_the_vc_range():
    motion = floor_motion("VC-C", 10.0, STEP, seed=3)
    position, rate = motion.axis("z")
    spectrum = np.fft.rfft(position[:-1])
    f = np.fft.rfftfreq(position.size - 1, STEP)
    lines = f[np.abs(spectrum) > 1e-9 * np.abs(spectrum).max()]
    _, lower, upper = third_octave_bands(1.0, 80.0)
    assert lines.min() >= lower[0] and lines.max() < upper[-1]
    # rate against a centred difference of the position (second order in the step)
    centred = (position[2:] - position[:-2]) / (2 * STEP)
    assert np.max(np.abs(centred - rate[1:-1])) < 0.02 * np.max(np.abs(rate))
    assert excited_band(motion) == pytest.approx((lower[0], upper[-1]))


def test_excited_band_of_each_generator():
    assert excited_band(sine(1e-6, 12.0, 1.0, STEP)) == (12.0, 12.0)
    assert excited_band(swept_sine(1e-6, 40.0, 3.0, 2.0, STEP)) == (3.0, 40.0)
    random = band_limited_random(lambda f: np.ones_like(f), 4.0, STEP, f_lo=2.0, f_hi=30.0, seed=1)
    assert excited_band(random) == (2.0, 30.0)
    assert excited_band(random + sine(1e-6, 60.0, 4.0, STEP)) == (2.0, 60.0)


def test_psd_file_reader(tmp_path):
    good = tmp_path / "psd.csv"
    good.write_text("frequency_hz,acceleration_psd_m2_per_s4_per_hz\n1,1e-8\n50,1e-8\n")
    table, quantity = read_psd_csv(good)
    assert quantity == "acceleration" and table.shape == (2, 2)
    bad = tmp_path / "bad.csv"
    bad.write_text("frequency_hz,psd\n1,1e-8\n")
    with pytest.raises(DisturbanceError, match="velocity_psd_m2_per_s2_per_hz"):
        read_psd_csv(bad)
    bad.write_text("frequency_hz,velocity_psd_m2_per_s2_per_hz\n5,1e-8\n2,-1\n")
    with pytest.raises(DisturbanceError) as info:
        read_psd_csv(bad)
    assert "must be positive" in str(info.value) and "does not exceed" in str(info.value)
    assert str(bad) in str(info.value)


def test_cosimulated_transmissibility_stops_at_the_floor_spectrum_s_last_band(plant_fmu):
    """Above 89.1 Hz a VC floor has no power: the H1 there divided leakage by leakage (the
    'rise' of the issue). The estimate ends at the band; inside it, it is the model."""
    from avis.controllers.design import passive_design
    from avis.controllers.sampled_loop import sampled_transmissibility
    from avis.harness.transmissibility import closed_loop_system, cosimulate_transmissibility
    from avis.physics import TableModel, reference_table

    motion = floor_motion("VC-C", 12.0, STEP, seed=2)
    run = cosimulate_transmissibility(closed_loop_system(plant_fmu), motion, segment_s=2.0,
                                      progress=False)
    f = run.estimate.frequency_hz
    assert f.max() <= 10 ** 1.95 and f.min() >= 10 ** -0.05
    model = TableModel(reference_table())
    want = sampled_transmissibility(model, passive_design(model), STEP, f, base_rate="secant")
    # 2 s segments leak at the lightly damped passive modes (6-9 Hz: coherence 0.94-0.99,
    # errors to 1.3 dB there); elsewhere the H1 is the sampled model within 0.5 dB (measured
    # 0.33 dB at 13.5 Hz: leakage of 5 averages of 2 s)
    keep = run.estimate.coherence > 0.99
    assert keep.sum() > 0.8 * keep.size
    error = np.abs(20 * np.log10(np.abs(run.estimate.H[keep]) / np.abs(want[keep])))
    assert error.max() < 0.5
    everything = cosimulate_transmissibility(closed_loop_system(plant_fmu), motion, segment_s=2.0,
                                             progress=False, band_hz=(0.0, 499.0))
    assert everything.estimate.frequency_hz.max() > 400.0   # the cut is the only difference
