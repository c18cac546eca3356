"""The pair rule (avis.diagnosis.pair_rule): a second effect is judged against the
misfit its first member leaves.

Constructed least-squares cases on the shape of a campaign (12 tests, each a real and an
imaginary segment of 120 points along log-frequency): a first member g with a
second candidate h (a time delay with a back-EMF on top, linearised: residual Jacobian
columns a g and kappa h over the log parameters). In the *model-error* case the data are
the first member plus a smooth misfit it cannot reproduce (a Gaussian-smoothed random
curve, the kind an approximate first member leaves) plus white noise: h fits part of
that misfit. In the *real* case the data hold h itself, with white noise only or with
the same smooth misfit on top. The usual (independent-residual) standard errors put the
spurious h several standard errors from off; the robust ones must not, and a real h
larger than the misfit must pass either way. (A real h smaller than the misfit beside
it, amplitude 0.4 against rms 0.6, is claimed in only some draws: 2.4-7.7 robust
standard errors; the rule then says the data cannot tell it from model error.)
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from avis.diagnosis.claims import SIGMA_TAIL, group_wald
from avis.diagnosis.effect_fit import Candidate, FitOutcome, ParameterSpace
from avis.diagnosis.pair_rule import check_second_member, corrected_tail, robust_covariance
from avis.physics import reference_table

N_SEG, N_PTS = 24, 120
TESTS = [2 * N_PTS] * (N_SEG // 2)  # rows per test: its real and its imaginary segment
X = np.linspace(0.0, 1.0, N_PTS)


def smooth_misfit(rng, size, width=8.0):
    """A random curve along each segment, correlated over ``width`` points (std ``size``)."""
    kernel = np.exp(-0.5 * (np.arange(-4 * width, 4 * width + 1) / width) ** 2)
    out = []
    for _ in range(N_SEG):
        c = np.convolve(rng.standard_normal(N_PTS + len(kernel) - 1), kernel, mode="valid")
        out.append(size * c / c.std())
    return np.concatenate(out)


def constructed_pair(rng, kappa_true=0.0, misfit=0.6):
    """A refitted linearised pair (time_delay + back_emf) on constructed data; returns the
    FitOutcome and its residuals on the grid."""
    amp = rng.uniform(0.5, 2.0, N_SEG)
    g = np.concatenate([a * (1.0 + X) for a in amp])                     # first member
    phase = rng.uniform(0, 2 * np.pi, N_SEG)
    h = np.concatenate([np.cos(2.5 * X + p) for p in phase])             # second member
    y = 3.0 * g + kappa_true * h + rng.standard_normal(N_SEG * N_PTS)
    if misfit:
        y = y + smooth_misfit(rng, misfit)
    coef, *_ = np.linalg.lstsq(np.column_stack([g, h]), y, rcond=None)
    a_hat, k_hat = coef[0], abs(coef[1])    # the effect's sign is the model's: kappa > 0
    h = h * np.sign(coef[1])
    residuals = a_hat * g + k_hat * h - y
    table = reference_table()
    space = ParameterSpace(table, (), Candidate.of("time_delay", "back_emf"), {})
    theta = np.array([space.theta_of(0, 1e-3 * a_hat), space.theta_of(1, k_hat)])
    J = np.column_stack([a_hat * g, k_hat * h])        # d residual / d ln(parameter)
    chi2 = float(residuals @ residuals)
    out = FitOutcome(space, theta, chi2, 2, J, 0, None, "refit")
    return out, residuals


def usual_sigma(out):
    w, _ = group_wald(out.space, out.theta, out.covariance(len(out.jacobian)), 1, ("kappa",))
    return math.sqrt(w)


def test_robust_covariance_is_the_usual_one_for_independent_residuals_and_larger_for_correlated():
    rng = np.random.default_rng(3)
    J = np.ones((N_SEG * N_PTS, 1))
    ratios = []
    for _ in range(20):
        white = rng.standard_normal(N_SEG * N_PTS)
        rc = robust_covariance(J, white - white.mean(), TESTS)
        ratios.append(rc.covariance[0, 0] / (white.var() / len(white)))
        assert abs(rc.rho) < 0.1 and rc.clusters == 12
    # unbiased for independent residuals (one draw is noisy: 12 clusters)
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.2)
    smooth = smooth_misfit(rng, 1.0)
    rc = robust_covariance(J, smooth - smooth.mean(), TESTS)
    assert rc.rho > 0.9
    # the mean of a curve correlated over ~8 points (Gaussian kernel of width 8): its
    # variance is about 2 sqrt(pi) 8 = 28 times the independent one's
    assert rc.covariance[0, 0] > 8.0 * smooth.var() / len(smooth)
    with pytest.raises(ValueError, match="must agree"):
        robust_covariance(J, smooth, TESTS[:-1])


def test_the_look_elsewhere_tail_is_sidaks():
    assert corrected_tail(1) == pytest.approx(SIGMA_TAIL)
    assert corrected_tail(20) == pytest.approx(1 - (1 - SIGMA_TAIL) ** (1 / 20))


def test_a_second_effect_fitting_only_the_first_ones_model_error_is_not_claimed():
    usual_passes = robust_claims = 0
    for seed in range(30):
        out, r = constructed_pair(np.random.default_rng(seed), kappa_true=0.0, misfit=1.0)
        check = check_second_member(out, r, TESTS, len(r), tried=20)
        usual_passes += usual_sigma(out) >= 3.0
        robust_claims += not check.objections
        if usual_sigma(out) >= 4.0:  # where the usual errors make it sure, the rule objects
            assert check.objections, (seed, check.evidence)
            assert "model error" in check.objections[0]
    # the usual rule would claim the spurious back-EMF often; the pair rule almost never
    assert usual_passes >= 8
    assert robust_claims <= 1


@pytest.mark.parametrize("misfit", [0.0, 0.6])
def test_a_real_second_effect_is_claimed_with_or_without_the_first_ones_model_error(misfit):
    # h's amplitude 1 (a cosine: rms 0.7 per point) against a smooth misfit of rms 0.6
    for seed in range(10):
        out, r = constructed_pair(np.random.default_rng(100 + seed), kappa_true=1.0,
                                  misfit=misfit)
        check = check_second_member(out, r, TESTS, len(r), tried=20)
        assert not check.objections, (seed, check.evidence)
        assert check.needed_sigma == pytest.approx(3.9, abs=0.1)


def test_a_pair_without_a_jacobian_is_refused():
    out, r = constructed_pair(np.random.default_rng(0))
    out.jacobian = None
    with pytest.raises(ValueError, match="refitted"):
        check_second_member(out, r, TESTS, len(r), tried=20)


@pytest.mark.slow
def test_a_reaction_mass_is_named_alone_not_with_a_back_emf_taking_credit_for_its_refit(tmp_path):
    """Held-out seed 8, reaction_mass case 0 of the independent truth model (a reaction
    mass on all eight actuators, no back-EMF): before the first member was refitted from
    the pair's values, its own refit stopped at 1021 per residual and
    ``reaction_mass + back_emf`` (1.10, kappa 0.016 V s/m) was claimed. A regression
    test of that miss (this campaign was seen; it is not part of any measured rate).
    Since the screening fits the best start on the table's own values too, the single
    reaches 1.10 per residual on its own and no pair is searched by default; the pairs
    are searched here from any single above the noise floor (``pair_above`` = 1.0), so
    that the refit of the first member from the pair's values is still what is tested."""
    from dataclasses import replace

    from truth.campaigns import draw_truth, measure, write_campaign

    from avis.diagnosis.diagnose import DiagnoseOptions, diagnose
    from avis.identification.campaign_io import load_campaign

    truth = draw_truth("reaction_mass", 8, 0)
    assert [e.id for e in truth.effects] == ["reaction_mass"]
    tests, info = measure(truth)
    campaign = load_campaign(write_campaign(tmp_path / "rm", truth, tests, info))
    assert diagnose(campaign).best.label == "reaction_mass"      # the default options
    result = diagnose(campaign, options=replace(DiagnoseOptions(), pair_above=1.0))
    assert result.verdict.kind == "missing_effect", result.verdict.text
    assert result.best.label == "reaction_mass"
    pairs = [r for r in result.ranking if r.label.startswith("reaction_mass + ")]
    assert pairs and all(r.claim is not None for r in pairs[:2])  # pairs were refitted
    # the single, refitted from the best pair's values, fits as well as the pair
    assert result.best.chi2_per_point < 1.15
    assert result.best.chi2 <= min(r.chi2 for r in pairs) * 1.01


def test_evidence_of_a_pair_of_one_kind_is_told_apart_by_position():
    """Two time delays as a pair: check_claim's evidence lines carry their entry, so the
    report's "how sure each member is" gives each delay its own line (the lines start
    with the same effect id, so the name alone cannot tell them apart)."""
    from avis.diagnosis.claims import check_claim

    rng = np.random.default_rng(5)
    g = rng.standard_normal(N_SEG * N_PTS)
    h = rng.standard_normal(N_SEG * N_PTS)
    space = ParameterSpace(reference_table(), (), Candidate.of("time_delay", "time_delay"), {})
    theta = np.array([space.theta_of(0, 2e-3), space.theta_of(1, 5e-4)])
    # the first delay well determined (small errors), the second barely
    J = np.column_stack([40.0 * g, 0.5 * h])
    residuals = rng.standard_normal(N_SEG * N_PTS)
    out = FitOutcome(space, theta, float(residuals @ residuals), 2, J, 0, None, "refit")
    check = check_claim(out, len(J), space.table)
    assert check.evidence_entries == (0, 1)
    first, second = check.evidence_of(range(0, 1)), check.evidence_of(range(1, 2))
    assert len(first) == len(second) == 1 and first != second
    assert first[0].startswith("time_delay:") and second[0].startswith("time_delay:")
    z = [float(text.split(": ")[2].split(" ")[0]) for text in (first[0], second[0])]
    assert z[0] > 10 * z[1]  # each line is its own delay's distance from off


def test_a_plate_mode_first_restarts_from_its_textbook_shapes_at_its_own_frequency():
    """diagnose._reshaped_modes: beside a dashpot second member, a single plate mode
    restarts lightly damped at its fitted frequency with the twist and the two
    bendings, each normalised to a modal mass of 1 kg over a uniform plate spanning the
    springs (by hand: bending about y, w = c (xi^2 - 1/3) with c = 1 / sqrt(m 4/45),
    the mean of (xi^2 - 1/3)^2 over the square being 4/45); any other first member
    restarts from nothing."""
    from avis.diagnosis.diagnose import _reshaped_modes
    from avis.physics.effects import resolve_effect

    table = reference_table()
    mode = Candidate(((resolve_effect("plate_mode"), {}),))
    fitted = [{"f_p": 55.1, "zeta_p": 0.24, "phi_pp": 0.55, "phi_mp": 0.39, "phi_mm": 0.47,
               "phi_pm": 0.58, "phi_x0": -0.15, "phi_0y": 0.65}]
    starts = _reshaped_modes(mode, fitted, table)
    assert len(starts) == 6 and all(len(s) == 1 for s in starts)
    assert {s[0]["f_p"] for s in starts} == {55.1}
    assert sorted({s[0]["zeta_p"] for s in starts}) == [0.01, 0.04]
    c = 1.0 / math.sqrt(table.inertia.m * 4.0 / 45.0)
    bend_y = {"phi_pp": 2 * c / 3, "phi_mp": 2 * c / 3, "phi_mm": 2 * c / 3,
              "phi_pm": 2 * c / 3, "phi_x0": 2 * c / 3, "phi_0y": -c / 3}
    assert any(all(math.isclose(s[0][k], v) for k, v in bend_y.items()) for s in starts)
    # the twist: opposite corners alike, the edge midpoints on its nodal lines
    assert any(s[0]["phi_pp"] == s[0]["phi_mm"] == -s[0]["phi_mp"] > 0 and s[0]["phi_x0"] == 0
               for s in starts)
    damping = Candidate(((resolve_effect("mount_damping"), {}),))
    assert _reshaped_modes(damping, [{}], table) == []
    two = mode.combined(mode)
    assert _reshaped_modes(two, fitted * 2, table) == []


#: Held-out misses, seen: (class, seed, case, the effects to name, and the chi-square
#: per residual the finding must fall below, 1.5 unless given).
SEEN_MISSES = [
    ("reaction_mass", 9, 1, {"reaction_mass"}),
    ("pair", 9, 0, {"mount_damping", "back_emf"}),
    ("plate_mode_above_band", 9, 0, {"plate_mode"}),
    ("pair", 12, 1, {"sensor_highpass", "reaction_mass"}),
    ("compliant_base", 16, 1, {"base_compliance"}),
    ("compliant_base", 17, 0, {"base_compliance"}),
    ("pair", 11, 0, {"sensor_highpass", "misalignment"}),
    ("pair", 15, 1, {"mount_damping", "misalignment"}),
    ("compliant_base", 26, 1, {"base_compliance"}),
    ("reaction_mass", 26, 1, {"reaction_mass"}),
    ("reaction_mass", 30, 0, {"reaction_mass"}),
    ("reaction_mass", 29, 1, {"reaction_mass"}),
    ("pair", 31, 1, {"plate_mode", "mount_damping"}),
    ("pair", 30, 1, {"sensor_highpass", "base_compliance"}),
    ("compliant_base", 37, 1, {"base_compliance"}),
    ("compliant_base", 39, 0, {"base_compliance"}),
    ("compliant_base", 39, 1, {"base_compliance"}),
    ("compliant_base", 47, 0, {"base_compliance"}),
    ("reaction_mass", 47, 1, {"reaction_mass"}),
    ("pair", 48, 0, {"base_compliance", "actuator_lag"}),
    # the second plate mode (245 Hz, above the band) is not found: a third effect is
    # not searched, so the pair leaves 5.6 per residual (the single mode: 80.8)
    ("pair", 42, 1, {"plate_mode", "mount_damping"}, 8.0),
]


@pytest.mark.slow
@pytest.mark.parametrize("klass, seed, case, named, below",
                         [(*c, 1.5) if len(c) == 4 else c for c in SEEN_MISSES])
def test_misses_of_held_out_seeds_are_named(tmp_path, klass, seed, case, named, below):
    """Held-out misses (seen campaigns: regression tests, not part of any measured rate).
    Seed 9's three: reaction_mass 1: an inertial mass of 0.11 kg at 1.8 Hz on every
    actuator, refused while its claim groups were the mass and the springs apart (1.5
    and 0.96 standard errors), named by its resonance. pair 0: a back-EMF beside mount
    damping, never refitted while five reaction masses beside the damping took the
    refits. plate_mode_above_band 0: modes at 198 and 231 Hz, fitted as one mode at
    515 Hz whose shape failed the effective-mass rule; the second mode screened with
    the first held fitted nothing (1449 per residual). And held-out seed 12's pair 1 (a
    reaction mass on A8 beside a sensor high-pass): the pairs were searched from a
    reaction mass on every actuator only, claimable when they began. Seeds 16 and 17's
    base frames (2.6 kg swaying at 15 Hz; 16.7 kg rocking below its bounce), left at
    48-575 per residual: no start of the grid lay in their basins (the grid began at
    5 kg), found by the lighter grid and the starts moved along the frame's mode
    families (engine.REFINE_DIRECTIONS). Seeds 11 and 15's pairs with a sensor tilt of a
    degree beside a first member that left 1.18 and 1.26 per residual: no pair was
    searched below 1.5 (now ``pair_above`` = 1.15). Seed 26's base frame (9.6 kg,
    bouncing at 58 Hz, swaying at 45 Hz): the best starts swayed right and bounced at
    100 Hz, and the pattern search's steps climbed away from 58 Hz (851 per residual);
    the line scans of ``refine`` cross to it. Seed 26's reaction mass on A8 (0.36 kg,
    26.5 Hz, 84 % of its suspension on the lower plate): the half-and-half starts
    screened to 50 per residual (a plate mode was named); engine.RM_CONTACT. Seed 30's
    reaction masses at 43 Hz on every actuator (1.2e4 per residual): the three starts
    fitted all stood on the nominal fit's values, bent far to mimic them; the best start
    on the table's own values is now fitted too. Seed 29's inertial masses of 0.19 kg at
    2.28 Hz on every actuator (damping ratio 0.24): named as a sensor roll-off with that
    damping, 0.002 per residual apart; a roll-off that peaks is no accelerometer chain's
    (SensorHighpass.LEAST_DAMPING). Seed 31's pair 1 (a plate mode at 83 Hz beside mount
    dashpots): the mode fitted alone took the dashpots' damping (0.30 for 0.045), and
    the dashpots beside it held there fitted nothing; the pair is screened again with
    the mode's damping cut. Seed 30's pair 1 (a Butterworth high-pass beside a 2.6 kg
    base frame): a high-pass with a lag per coil, claimable but removing a quarter of
    what the high-pass left, ended the pair refits before the frame's pair was refitted
    (screened sixth at 131 per residual, it refits to 1.09). Seeds 37 and 39's base
    frames (26.6 and 33 kg, swaying at 0.80 and 0.48 times their bounce of 44 and 81
    Hz): from the grid's fixed sway ratios they ended at 79 and 46 per residual;
    engine.frame_peak_starts bounces a frame at one misfit peak and sways it at another.
    Seed 39's other frame (13.5 kg, right before) is the check that those starts do not
    crowd out the grid's: ranked with them, its best start was not fitted (54 per
    residual for 1.07); the grid's starts are now also a family of their own. Seed 42's
    pair 1 (mount dashpots beside plate modes at 54 and 245 Hz): the mode fitted alone
    took the dashpots' damping (0.24 for 0.014) and bent its shape with it; with only
    its damping cut and from the single's nominal values, the pair screened at 236 per
    residual (the single: 80.8). The mode restarts from its textbook shapes at its
    frequency, from the table's values too, and the pair refits to 5.6 (the second
    mode, above the band, is left). Seed 47's base frame (24 kg, bouncing at 37 Hz,
    rocking at 66 and 78 Hz): from starts rocking at one ratio of the bounce it fitted
    to 153 per residual; engine.frame_mode_starts puts each rotation at a peak. Seed 47's
    reaction masses (0.14 kg at 19 Hz on every actuator, 46 % on the lower plate): the
    best start fitted to 182 per residual on the nominal fit's bent values and to 5.9
    on the table's, where it ranked below twenty others; it is fitted from both now.
    Seed 48's pair 0 (a 4.8 kg frame beside a lag per coil at 181-217 Hz): beside the
    frame a delay screened best and refitted to 11.3 per residual; the lag per coil,
    screened seventh, was never refitted (1.07 when it is); diagnose.DRIVE_LAGS."""
    from truth.campaigns import draw_truth, measure, write_campaign

    from avis.diagnosis.diagnose import diagnose
    from avis.identification.campaign_io import load_campaign

    truth = draw_truth(klass, seed, case)
    tests, info = measure(truth)
    result = diagnose(load_campaign(write_campaign(tmp_path / klass, truth, tests, info)))
    assert result.verdict.kind in ("missing_effect", "missing_effects"), result.verdict.text
    assert set(e for e in result.best.effects) == named, result.verdict.text
    assert result.best.chi2_per_point < below


@pytest.mark.slow
def test_other_physics_that_also_fits_within_the_noise_is_listed(tmp_path):
    """Held-out seed 11, pair 0 (a second-order sensor high-pass at 2.27 Hz and a 1
    degree tilt of the external sensor; seen, a regression test), single effects only
    (``pairs=False``): inertial reaction masses on every actuator are named (1.18 per
    residual) and the high-pass fits to 1.19, 15 worse in BIC, outside the
    near-equivalence margin of 10. The two tend to each other on the Table 1 tests
    (tests/test_effects.py), so the diagnosis must say that the high-pass also explains
    the data within the noise."""
    from truth.campaigns import draw_truth, measure, write_campaign

    from avis.diagnosis.diagnose import diagnose
    from avis.identification.campaign_io import load_campaign

    truth = draw_truth("pair", 11, 0)
    assert {e.id for e in truth.effects} == {"sensor_highpass", "misalignment"}
    tests, info = measure(truth)
    result = diagnose(load_campaign(write_campaign(tmp_path / "pair", truth, tests, info)),
                      pairs=False)
    assert result.best is not None and result.best.chi2_per_point < 1.5
    named = {result.best.label} | {w.split(" (")[0] for w in result.within_noise}
    assert {"reaction_mass", "sensor_highpass"} <= named, (result.best.label, result.within_noise)
    assert "also explains the data within the noise" in result.summary()
    assert result.to_dict()["within_noise"] == result.within_noise
