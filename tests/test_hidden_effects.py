"""Diagnose co-simulated campaigns with a hidden catalog effect: the plant FMU's path.

These campaigns are made with avis's OWN effect code (the plant FMU built from a table
carrying the hidden ``[[effect]]``), so they prove self-consistency only: that the
time-domain plant (descriptor, delay line, extra coordinates), the measurement chain
(``avis measure``: random drive, H1 from time records, accelerometer noise) and the
frequency-domain model the diagnosis fits agree. Whether the diagnosis names physics
it did not generate is tested on the independent truth model
(tests/test_diagnosis_independent.py), which covers every class; this module keeps
what that one cannot: the FMU path for a signal-path effect (a time delay) and for an
effect that adds coordinates (a plate mode), a clean co-simulated campaign (no false
positive) and ground noise reported as data quality.

Each case builds the plant FMU with the hidden effect at a magnitude drawn from its
realistic range (avis.harness.hidden_effect.REALISTIC_RANGES), measures the twelve
Table 1 tests at 1 V plus tests 1, 8 and 12 at 0.3 V (24 s records, 8 s segments,
accelerometer noise), and diagnoses with the full catalog. The seed is 1 unless the
environment variable AVIS_HIDDEN_SEED names another. The four cases run once, in two
worker processes, in a module fixture; the tests assert on the collected results.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor

import pytest

pytestmark = pytest.mark.slow

# CI runs seed 1; AVIS_HIDDEN_SEED=2 (etc.) runs the same checks on other magnitudes.
SEED = int(os.environ.get("AVIS_HIDDEN_SEED", "1"))
EFFECTS = ("time_delay", "plate_mode")
CASES = [(e, SEED) for e in EFFECTS] + [(None, SEED), ("ground", SEED)]


def _run(case):
    from avis.harness.hidden_effect import HiddenEffectOptions, run_case
    from avis.harness.measure import GroundNoise

    effect, seed = case
    if effect == "ground":
        return run_case(None, seed, HiddenEffectOptions(ground_noise=GroundNoise()), label="ground")
    return run_case(effect, seed)


@pytest.fixture(scope="module")
def results():
    with ProcessPoolExecutor(max_workers=2) as pool:
        out = {r["case"]: r for r in pool.map(_run, CASES)}
    for r in out.values():
        print(f"{r['case']:<20} verdict {r['verdict']:<18} {r['verdict_label']!s:<32} "
              f"first {r['ranked_first']!s:<5} set {r['in_near_equivalent_set']!s:<5} "
              f"chi2 nominal {r['chi2_nominal']:.4g} after {r['chi2_after_add']} "
              f"floor {r['noise_floor']:.3g}  {r['seconds']}")
    return out


@pytest.mark.parametrize("effect", EFFECTS)
def test_the_hidden_effect_is_named(results, effect):
    r = results[f"{effect}-{SEED}"]
    assert r["ranked_first"] or r["in_near_equivalent_set"], r["summary"]
    assert r["verdict"] == "missing_effect", r["summary"]


@pytest.mark.parametrize("effect", EFFECTS)
def test_adding_the_hidden_effect_makes_the_error_fall(results, effect):
    r = results[f"{effect}-{SEED}"]
    fall = r["chi2_nominal"] / r["chi2_after_add"]
    # 10x, or to within 1.5x the noise floor (the truth model's own chi-square)
    assert fall >= 10 or r["chi2_after_add"] <= 1.5 * r["noise_floor"], r["summary"]


def test_no_hidden_effect_gives_no_false_positive(results):
    r = results[f"none-{SEED}"]
    assert r["verdict"] == "no_missing_effect", r["summary"]


def test_ground_noise_is_reported_as_data_quality_not_as_an_effect(results):
    r = results["ground"]
    assert r["verdict"] == "no_missing_effect", r["summary"]
    assert r["data_quality"], "low coherence below 3 Hz should be reported"
    assert "data quality" in r["summary"].lower()
