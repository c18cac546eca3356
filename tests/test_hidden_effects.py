"""Diagnose co-simulated campaigns with a hidden effect (issue 5): one seed per catalog
effect, no effect, and ground noise only.

Each case builds the plant FMU with the hidden effect at a magnitude drawn from its
realistic range (avis.harness.hidden_effect.REALISTIC_RANGES), measures the twelve
Table 1 tests at 1 V plus tests 1, 8 and 12 at 0.3 V (24 s records, 8 s segments,
accelerometer noise), and diagnoses with the full catalog. The seed is 1 unless the
environment variable AVIS_HIDDEN_SEED names another. The cases run once, in two
worker processes (the machine has two cores), in a module fixture; the tests assert
on the collected results. About 7 minutes.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor

import pytest

pytestmark = pytest.mark.slow

# CI runs seed 1; AVIS_HIDDEN_SEED=2 (etc.) runs the same checks on other magnitudes.
SEED = int(os.environ.get("AVIS_HIDDEN_SEED", "1"))
EFFECTS = ("sensor_highpass", "reaction_mass", "actuator_lag", "time_delay", "cm_offset",
           "mount_damping", "friction", "base_compliance", "plate_mode", "misalignment",
           "back_emf")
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
    # friction first: its FMU sub-steps the Coulomb law and takes longest
    order = sorted(CASES, key=lambda c: c[0] != "friction")
    with ProcessPoolExecutor(max_workers=2) as pool:
        out = {r["case"]: r for r in pool.map(_run, order)}
    for r in out.values():
        print(f"{r['case']:<20} verdict {r['verdict']:<18} {r['verdict_label']!s:<32} "
              f"first {r['ranked_first']!s:<5} set {r['in_near_equivalent_set']!s:<5} "
              f"chi2 nominal {r['chi2_nominal']:.4g} after {r['chi2_after_add']} "
              f"floor {r['noise_floor']:.3g}  {r['seconds']}")
    return out


def test_hidden_effect_named_in_at_least_90_percent_of_cases(results):
    cases = [results[f"{e}-{SEED}"] for e in EFFECTS]
    named = [r for r in cases if r["ranked_first"] or r["in_near_equivalent_set"]]
    missed = [(r["case"], r["top"]) for r in cases if r not in named]
    assert len(named) >= 0.9 * len(cases), f"missed: {missed}"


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
