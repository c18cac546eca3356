"""Diagnose and --add on analytic campaigns (TableModel FRFs with H1-like random
error): fast checks of the ranking, verdicts, the refit flow, JSON and the CLI.

The campaigns are exact model FRFs at 120 frequencies in 0.5-100 Hz with a relative
error of 0.2 % (coherence 0.99992 with 5 averages: sigma = |H| sqrt((1-g2)/(2 n g2))),
so the true model has a chi-square per residual of 1.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from avis.diagnosis.diagnose import diagnose
from avis.diagnosis.effect_fit import FrfModel
from avis.diagnosis.refit import add_effects, parse_effect_spec
from avis.identification.campaign import Campaign, FrfTest
from avis.identification.table1 import IDENTIFIED_PARAMETERS, TABLE1_TESTS
from avis.physics import Response, load_table, reference_table
from avis.physics import TableModel

FREQS = np.geomspace(0.5, 100.0, 120)
AVERAGES = 5
COHERENCE = 1.0 / (1.0 + 2 * AVERAGES * 0.002 ** 2)  # eps = 0.2 %


def analytic_campaign(effects=(), seed=0, levels=(1.0,), table=None, tests=TABLE1_TESTS):
    table = reference_table() if table is None else table
    model = FrfModel(TableModel(table, list(effects)), (0.5, 100.0))
    rng = np.random.default_rng(seed)
    measured = []
    for level in levels:
        for t in tests:
            tid = t.id if level == levels[0] else f"{t.id}@{level:g}V"
            H = model.frequency_response(FREQS, dict(t.drive), Response(t.point, t.direction, "displacement"),
                                         level=level)
            g2 = np.full(FREQS.shape, COHERENCE)
            s = np.abs(H) * np.sqrt((1 - g2) / (2 * AVERAGES * g2))
            Hm = H + s * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape))
            measured.append(FrfTest(tid, dict(t.drive), t.point, t.direction, "displacement", FREQS, Hm,
                                 g2, AVERAGES, level))
    return Campaign("analytic", "TableModel FRFs with random error", table, tuple(measured), None,
                    {"measurement": {"band": [0.5, 100.0]}})


FEW = ["time_delay", "actuator_lag", "sensor_highpass", "cm_offset", "reaction_mass"]


def test_hidden_time_delay_is_found_with_its_value():
    tau = 1.7e-3
    d = diagnose(analytic_campaign([("time_delay", {"tau": tau})]), effects=FEW)
    assert d.verdict.kind == "missing_effect"
    assert d.best.label == "time_delay"
    p = d.best.parameters[0]
    # the estimate within 5 standard errors (random error only), and the error is small
    assert abs(p.value - tau) < 5 * p.standard_error and p.standard_error < 1e-5
    assert d.best.chi2_per_point < 1.3
    assert d.nominal.chi2_per_point > 100
    assert d.explained, "the nominal misfit regions that vanish should be listed"


def test_no_effect_gives_no_missing_effect():
    d = diagnose(analytic_campaign(seed=3), effects=FEW)
    assert d.verdict.kind == "no_missing_effect", d.summary()
    assert d.best is None and 0.8 < d.nominal.chi2_per_point < 1.2


def _table_off(**relative):
    """The reference table with parameters scaled by (1 + relative), d2 following d1."""
    t = reference_table()
    values = {k: t.parameters()[k] * (1 + r) for k, r in relative.items()}
    if "d1" in values:
        values["d2"] = values["d1"]
    return t.with_parameters(values)


def test_the_nominal_refit_ties_d2_to_d1_and_says_what_it_held():
    """A table whose d1 = d2 is 3 % above the paper's: with the tie the nominal refit
    reaches the noise and nothing is claimed; with d2 held at the table's 279 N s/m
    (ties={}) it cannot, which is how a held parameter that is off was misread as a
    physical effect (issue 8)."""
    signs = dict(zip(IDENTIFIED_PARAMETERS, [1, -1, -1, 1, 1, -1, 1, -1, 1, 1, -1, 1, -1, 1, -1,
                                             1, 1, -1, 1, -1]))
    truth = _table_off(**{k: 0.03 * v for k, v in signs.items()})
    campaign = analytic_campaign(table=truth, seed=4)
    campaign = Campaign(campaign.name, "", reference_table(), campaign.tests, None,
                        campaign.extra)
    d = diagnose(campaign, effects=["time_delay"], pairs=False, uncertain=False)
    assert d.fit_set.ties == {"d2": "d1"} and "d2" not in d.fit_set.fitted
    assert set(d.fit_set.fixed) == {"m", "L1", "L2", "L3", "L4", "L5"}
    assert d.verdict.kind == "no_missing_effect", d.summary()
    assert d.nominal.chi2_per_point < 1.2
    assert d.nominal.nominal_values["d2"] == d.nominal.nominal_values["d1"]
    assert d.nominal.nominal_values["d1"] == pytest.approx(279.0 * 1.03, rel=0.01)
    assert d.nominal.nominal_values["e5"] == pytest.approx(7.50 * (1 + 0.03 * signs["e5"]), rel=0.005)
    out = json.loads(d.to_json())
    assert out["fit_set"]["ties"] == {"d2": "d1"} and out["fit_set"]["fixed"]["m"] == 19.3
    held = diagnose(campaign, effects=["time_delay"], pairs=False, uncertain=False, ties={})
    assert held.fit_set.fixed["d2"] == 279.0
    assert held.nominal.chi2_per_point > 1.3 * d.nominal.chi2_per_point


def test_free_and_fix_change_the_fit_set_and_the_candidates():
    campaign = analytic_campaign(seed=6)
    d = diagnose(campaign, effects=["time_delay"], pairs=False, free=["m"], fix=["e1"])
    assert "m" in d.fit_set.fitted and "e1" in d.fit_set.fixed
    labels = {c.label for c in d.ranking}
    # m is fitted, so it is no candidate; the held lengths are
    assert "mass_change" not in labels and "length_error[target=L3]" in labels
    assert d.verdict.kind == "no_missing_effect", d.summary()


def test_a_first_order_highpass_is_named_and_a_springless_reaction_mass_is_not():
    """A one-stage conditioner s / (s + w) at 0.7 Hz: in these tests a reaction mass
    floating on a dashpot gives nearly the same FRFs (the independent truth's baseline
    named it, with k_a = 0.033 +- 0.039 N/m). Without a significant spring it may not
    be claimed; with one it pays five parameters for what one corner frequency does."""
    campaign = analytic_campaign([("sensor_highpass", {"f_hp": 0.7, "order": "1"})], seed=2)
    d = diagnose(campaign, effects=["sensor_highpass", "reaction_mass"], pairs=False,
                 uncertain=False)
    assert d.verdict.kind == "missing_effect", d.summary()
    assert d.best.label == "sensor_highpass[order=1]"
    assert d.best.parameters[0].value == pytest.approx(0.7, rel=0.01)
    # a reaction mass is either not claimable or clearly worse by the criterion (its
    # five parameters for what one corner frequency does)
    for c in d.ranking:
        if c.label == "reaction_mass" and c.claim is not None and c.claim.claimable:
            assert c.score - d.best.score > 10.0, (c.label, c.score - d.best.score)
    assert "reaction_mass" not in d.near_equivalent


def test_a_mass_off_is_named_when_the_gains_are_held_and_said_unidentifiable_when_not():
    """With every stiffness, damping and force constant fitted a change of the mass is
    a common scale of the model (no test can see it); with the force constants held at
    a calibration it is an answer: the mass 4 % high."""
    truth = reference_table().with_parameters(m=19.3 * 1.04)
    campaign = analytic_campaign(table=truth, seed=7)
    campaign = Campaign(campaign.name, "", reference_table(), campaign.tests, None,
                        campaign.extra)
    gains = [f"e{i}" for i in range(1, 9)]
    held = diagnose(campaign, effects=["time_delay"], pairs=False, fix=gains)
    assert held.verdict.kind == "parameter_off", held.summary()
    assert held.best.label == "mass_change"
    assert held.best.parameters[0].value == pytest.approx(0.04, abs=0.003)
    assert "the mass m is 4" in held.verdict.text
    free = diagnose(campaign, effects=["time_delay"], pairs=False)
    assert free.verdict.kind == "no_missing_effect", free.summary()
    mass = [c for c in free.ranking if c.label == "mass_change"]
    assert mass and (mass[0].claim is None or not mass[0].claim.claimable)


def test_friction_needs_levels_and_is_found_with_them():
    # a vertical, a rocking, a horizontal and the torsion test (friction is slow to
    # evaluate: one linearisation per test and level)
    few = [t for t in TABLE1_TESTS if t.id in ("1", "5", "8", "12")]
    truth = [("friction", {"F_c": 0.5})]
    d = diagnose(analytic_campaign(truth, levels=(1.0, 0.3), tests=few),
                 effects=["friction", "back_emf"], pairs=False)
    assert d.best is not None and d.best.label == "friction", d.summary()
    assert abs(d.best.parameters[0].value - 0.5) < 0.02
    one_level = diagnose(analytic_campaign(truth, levels=(1.0,), tests=few), effects=["friction"],
                         pairs=False)
    assert any("one level" in n for n in one_level.notes)


def test_add_effects_shows_the_error_falling_and_writes_the_table(tmp_path):
    campaign = analytic_campaign([("reaction_mass", {"m_a": 0.4, "k_a": 0.4 * (2 * np.pi * 35) ** 2,
                                                     "d_a": 8.0})])
    refit = add_effects(campaign, ["reaction_mass"])
    history = refit.history()
    assert len(history) == 2 and history[1]["chi2_per_point"] < history[0]["chi2_per_point"] / 100
    assert refit.final.chi2_per_point < 1.3
    rows = refit.per_test()
    assert all(r["chi2_after"] <= r["chi2_before"] for r in rows)
    path = refit.write_table(tmp_path / "t.toml")
    back = load_table(path)
    assert back.extra["effect"][0]["id"] == "reaction_mass"
    assert abs(back.extra["effect"][0]["m_a"] - 0.4) < 0.01
    # the model.with_effect(...) entry point: its effects and values start the refit
    model = TableModel(reference_table()).with_effect("reaction_mass", m_a=0.3, k_a=2e4, d_a=5.0)
    again = add_effects(campaign, model=model)
    assert again.final.chi2_per_point < 1.3


def test_effect_spec_with_options():
    assert parse_effect_spec("misalignment[target=external]") == ("misalignment", {"target": "external"})
    assert parse_effect_spec("time_delay") == ("time_delay", {})


def test_json_has_ranking_verdict_and_errors():
    d = diagnose(analytic_campaign([("sensor_highpass", {"f_hp": 1.2})]),
                 effects=["sensor_highpass", "time_delay"], pairs=False)
    out = json.loads(d.to_json())
    assert out["verdict"]["kind"] == "missing_effect" and out["verdict"]["label"] == "sensor_highpass"
    first = out["ranking"][0]
    assert {"label", "score", "delta", "parameters", "chi2_per_point"} <= set(first)
    assert out["error_before"]["chi2_per_point"] > out["error_after"]["chi2_per_point"]
    assert first["parameters"][0]["unit"] == "Hz"


def test_random_drive_linearisation_of_friction_is_its_fixed_point():
    """c = F_c E[|v| tanh(|v|/v_s)] / E|v|^2 at the solution: recompute it from the
    sliding velocity of the solved model by brute-force sampling of the Gaussian, for
    contacts sliding in a plane (the actuators') and in 3-D (the mounts')."""
    model = TableModel(reference_table(), [("friction", {"F_c": 0.5, "F_m": 0.3, "v_s": 1e-4})])
    band, level = (0.5, 100.0), 1.0
    f = np.geomspace(*band, 2000)
    model.frequency_response([10.0], {"A5": 1}, Response("M1", "x"), level=level,
                             excitation="random", drive_band_hz=band)
    c = model.last_contact_damping[0]
    X = model._random_describing_solve(2j * np.pi * f, model.B_voltage @ model.drive_vector({"A5": 1}),
                                       level, band, start=c)
    nq = model._nq
    psd = level ** 2 / (band[1] - band[0])
    rng = np.random.default_rng(0)
    for k, (contact, J, _) in enumerate(model._contacts):
        V = X[:, nq:2 * nq] @ J.T
        cov = psd * np.trapezoid(np.einsum("fi,fj->fij", V, V.conj()).real, f, axis=0)
        if np.trace(cov) <= 1e-30:  # a contact this drive does not move: stuck, F_c / v_s
            assert c[k] == pytest.approx(contact.force / 1e-4)
            continue
        v = rng.multivariate_normal(np.zeros(J.shape[0]), cov, size=200_000)
        speed = np.linalg.norm(v, axis=1)
        target = contact.force * np.mean(speed * np.tanh(speed / 1e-4)) / np.mean(speed ** 2)
        assert target == pytest.approx(c[k], rel=0.03)


def test_cli_add_writes_report_table_and_fmu(tmp_path):
    from avis.cli import main as avis_main
    from avis.identification.campaign_io import save_campaign

    folder = save_campaign(analytic_campaign([("time_delay", {"tau": 1e-3})]), tmp_path / "campaign")
    out = tmp_path / "out"
    assert avis_main(["diagnose", str(folder), "--add", "time_delay", "--out", str(out), "--json"]) == 0
    html = (out / "diagnose.html").read_text()
    assert "data:image/png;base64" in html and "Error history" in html
    assert (out / "IsolationTable_with_effects.fmu").is_file()
    assert load_table(out / "table_with_effects.toml").extra["effect"][0]["id"] == "time_delay"


USER_EFFECT = '''
import numpy as np
from avis.physics.effects import Effect, ParameterSpec, Stage


class PointMass(Effect):
    """A rigid point mass m_p fixed to the plate at M1 (a payload or a heavy sensor)."""

    id = "point_mass_m1"
    title = "point mass at M1"
    stage = Stage.STRUCTURE
    parameters = (ParameterSpec("m_p", "kg", 0.0, (0.01, 10.0), "added mass", typical=0.5),)

    def apply(self, system, table, values):
        J = system.point_jacobian(table.point_position("M1"))
        return system.marked(self.id, M=system.M + values["m_p"] * J.T @ J)
'''


def test_a_user_effect_loaded_by_path_is_a_candidate_and_found(tmp_path, capsys):
    """The user's own effect (a file of theirs, loaded by path) is ranked with the
    catalog; an added mass is no catalog effect, so only it explains the data."""
    from avis.cli import main as avis_main
    from avis.identification.campaign_io import save_campaign
    from avis.physics.effects import load_effect

    path = tmp_path / "my_effects.py"
    path.write_text(USER_EFFECT)
    effect = load_effect(f"{path}:PointMass")
    campaign = analytic_campaign([(effect, {"m_p": 0.8})], seed=5)
    folder = save_campaign(campaign, tmp_path / "campaign")
    assert avis_main(["diagnose", str(folder), "--effect", f"{path}:PointMass", "--json",
                          "--out", str(tmp_path / "out")]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["verdict"]["kind"] == "missing_effect"
    assert result["verdict"]["label"] == "point_mass_m1"
    best = result["ranking"][0]
    fitted = {p["name"]: p["value"] for p in best["parameters"]}
    assert fitted["m_p"] == pytest.approx(0.8, rel=0.02)


def test_a_start_is_moved_along_its_effects_directions_to_the_lowest_projected_misfit(monkeypatch):
    """engine.RefitEngine.refine on a made-up projected chi-square (a bowl in the log of
    the base frame's floor stiffness k_z and its mass, its minimum at 3.0 and 2.2 times
    the start's: within the search's reach, 1.4^3 x 1.15 = 3.2): the pattern search
    walks there along REFINE_DIRECTIONS only (the radii and the depth, in no direction,
    stay), skips moves past a bound, and leaves an entry before ``from_entry`` alone."""
    import math

    from avis.diagnosis.effect_fit import Candidate
    from avis.diagnosis.engine import RefitEngine, START_VALUES

    class Space:
        candidate = Candidate.of("time_delay", "base_compliance")

        @staticmethod
        def start(base, effects):
            return [dict(e) for e in effects]

    start = dict(START_VALUES["base_compliance"][40])
    k_z, m_b = 3.0 * start["k_z"], 2.2 * start["m_b"]

    def bowl(space, theta, projector):
        b = theta[1]
        return (math.log(b["k_z"] / k_z) ** 2 + math.log(b["m_b"] / m_b) ** 2
                + 10.0 * (theta[0]["tau"] - 1e-3) ** 2)

    engine = RefitEngine.__new__(RefitEngine)
    monkeypatch.setattr(engine, "_projected_chi2", bowl)
    first = {"tau": 2e-3}
    moved, value = engine.refine(Space, {}, [first, start], None, from_entry=1)
    assert moved[0] == first                                   # before from_entry: untouched
    b = moved[1]
    assert value < 0.1 * bowl(None, [first, start], None)
    step = math.log(1.15)  # the finest step: the search ends within one of the minimum
    assert abs(math.log(b["k_z"] / k_z)) < step and abs(math.log(b["m_b"] / m_b)) < step
    assert all(b[k] == start[k] for k in ("r_x", "r_y", "r_z", "depth", "h_e"))
    # at a bound the move past it is skipped: a frame at the lightest mass allowed
    light = {**start, "m_b": 0.5}
    moved, _ = engine.refine(Space, {}, [first, light], None, from_entry=1)
    assert moved[1]["m_b"] >= 0.5


def test_a_line_scan_crosses_the_ridge_small_steps_do_not(monkeypatch):
    """engine.RefitEngine.refine on a made-up projected chi-square in the base frame's
    bounce: a shallow well at the start and a deep narrow one at 0.6 times its frequency
    (the seed 26 frame, found at 58 Hz from a start at 100 Hz), with a ridge between them
    that every step of the pattern search (1.4 and 1.15) climbs. Without the line scans
    the start stays; with them it ends in the deep well."""
    import math

    from avis.diagnosis.effect_fit import Candidate
    from avis.diagnosis.engine import RefitEngine, SCAN_FACTORS, START_VALUES

    class Space:
        candidate = Candidate.of("base_compliance")

        @staticmethod
        def start(base, effects):
            return [dict(e) for e in effects]

    start = dict(START_VALUES["base_compliance"][40])
    deep = math.log(0.6)
    assert 0.6 in SCAN_FACTORS

    def wells(space, theta, projector):
        x = 0.5 * math.log(theta[0]["k_z"] / start["k_z"])  # log of the bounce's factor
        return 1.0 - 0.5 * math.exp(-(x / 0.1) ** 2) - math.exp(-((x - deep) / 0.05) ** 2)

    engine = RefitEngine.__new__(RefitEngine)
    monkeypatch.setattr(engine, "_projected_chi2", wells)
    stayed, value = engine.refine(Space, {}, [start], None, scan=())
    assert stayed[0]["k_z"] == start["k_z"] and value == wells(None, [start], None)
    moved, value = engine.refine(Space, {}, [start], None)
    assert value < 0.05
    assert abs(math.sqrt(moved[0]["k_z"] / start["k_z"]) - 0.6) < 0.01


def test_the_best_start_on_the_bent_values_is_fitted_from_the_tables_values_too(monkeypatch):
    """engine.RefitEngine._picked with two nominal bases (0: the nominal fit's values, 1:
    the table's) on a made-up projected chi-square for four starts of a reaction mass:
    the best three by one evaluation stand on base 0 (1, 2, 3), the best on base 1 is
    start D (4; swapped in for the worst pick, as before), and start A, the best of all,
    is fitted from base 1 too although it ranks last there (held-out seed 47's reaction
    masses: 182 per residual from the bent values, 5.9 from the table's). A moved effect
    (a base frame) is not given the extra fit."""
    from avis.diagnosis.engine import RefitEngine

    starts = [[{"m_a": m}] for m in (0.1, 0.2, 0.3, 0.4)]   # A, B, C, D
    value = {(0, 0.1): 1.0, (0, 0.2): 2.0, (0, 0.3): 3.0, (0, 0.4): 9.0,
             (1, 0.1): 99.0, (1, 0.2): 50.0, (1, 0.3): 60.0, (1, 0.4): 4.0}

    class Space:
        @staticmethod
        def start(base, effects):
            return base["id"], effects[0]["m_a"]

    def projected(space, theta, projector):
        return value[theta]

    engine = RefitEngine.__new__(RefitEngine)
    monkeypatch.setattr(engine, "_projected_chi2", projected)
    bases = [{"id": 0}, {"id": 1}]
    picked = engine._picked(Space, bases, starts, None, keep=3, refined=False, free_from_entry=0)
    assert sorted((b, st[0]["m_a"]) for b, st in picked) == [(0, 0.1), (0, 0.2), (1, 0.1),
                                                              (1, 0.4)]
    # one base: nothing added
    one = engine._picked(Space, bases[:1], starts, None, keep=3, refined=False, free_from_entry=0)
    assert sorted(st[0]["m_a"] for _, st in one) == [0.1, 0.2, 0.3]
    # a moved effect: its best 2 keep moved, then the best keep kept, no extra fit
    monkeypatch.setattr(engine, "refine", lambda space, base, st, *a: (st, value[(base["id"],
                                                                         st[0]["m_a"])]))
    moved = engine._picked(Space, bases, starts, None, keep=2, refined=True, free_from_entry=0)
    assert len(moved) == 2


def test_frames_bounce_at_one_misfit_peak_and_sway_at_another():
    """engine.frame_peak_starts: for every ordered pair of peaks whose second is 0.3 to 1
    times the first, frames of each listed mass bouncing at the first (sqrt(k_z / m_b))
    and swaying at the second (sqrt(k_h / m_b)), rocking at each listed ratio of the
    bounce (sqrt(k_ry / (m_b r_y^2))); a pair outside the ratios gives none. These
    starts are a second family of the frame's screening starts, ahead of the grid's, and
    the grid is a family alone too (engine.start_families)."""
    import math

    from avis.diagnosis.effect_fit import Candidate
    from avis.diagnosis.engine import (FRAME_PEAK_MASSES, FRAME_PEAK_ROCKING, candidate_starts,
                                       frame_peak_starts, start_families)

    def hz(k, m):
        return math.sqrt(k / m) / (2 * math.pi)

    peaks = [84.0, 39.5, 20.0]   # 39.5/84 = 0.47 and 20/39.5 = 0.51 pass; 20/84 = 0.24 not
    starts = frame_peak_starts(peaks)
    per_pair = len(FRAME_PEAK_MASSES) * len(FRAME_PEAK_ROCKING)
    assert len(starts) == 2 * per_pair
    modes = {(round(hz(s["k_z"], s["m_b"]), 6), round(hz(s["k_h"], s["m_b"]), 6)) for s in starts}
    assert modes == {(84.0, 39.5), (39.5, 20.0)}
    first = starts[:per_pair]
    assert sorted({s["m_b"] for s in first}) == sorted(FRAME_PEAK_MASSES)
    rocking = {round(hz(s["k_ry"], s["m_b"] * s["r_y"] ** 2) / 84.0, 6) for s in first}
    assert rocking == set(FRAME_PEAK_ROCKING)
    assert frame_peak_starts([84.0, 20.0]) == [] and frame_peak_starts([50.0]) == []
    # screened as a family of their own before the grid's starts, beside the grid alone
    grid, mixed, modes = start_families(Candidate.of("base_compliance"), None, peaks=peaks)
    assert grid == candidate_starts(Candidate.of("base_compliance"), None, peaks=peaks)
    assert mixed == [[s] for s in starts] + grid
    assert grid.moved and mixed.moved and not modes.moved
    assert not any([s] in grid for s in starts)
    assert start_families(Candidate.of("base_compliance"), None, peaks=[50.0]) == [
        candidate_starts(Candidate.of("base_compliance"), None, peaks=[50.0])]
    assert len(start_families(Candidate.of("reaction_mass"), None, peaks=peaks)) == 1


def test_a_frames_five_mode_families_each_start_at_a_misfit_peak():
    """engine.frame_mode_starts: the bounce sqrt(k_z / m_b) and the sway sqrt(k_h / m_b) at
    two peaks as in frame_peak_starts; the rockings sqrt(k_rx / (m_b r_x^2)) and
    sqrt(k_ry / (m_b r_y^2)) each at one of the other peaks from 0.8 times the bounce up,
    the torsion sqrt(k_rz / (m_b r_z^2)) at one from the sway up. Counted by hand for
    three peaks: (bounce 84, sway 39.5) leaves 20 Hz, below both; (39.5, 20) leaves 84
    Hz for all three rotations: one start. Fitted unmoved, a family of their own."""
    import math

    from avis.diagnosis.effect_fit import Candidate
    from avis.diagnosis.engine import FRAME_MODE_MASS, frame_mode_starts, start_families

    def hz(k, inertia):
        return math.sqrt(k / inertia) / (2 * math.pi)

    (only,) = frame_mode_starts([84.0, 39.5, 20.0])
    m = only["m_b"]
    assert m == FRAME_MODE_MASS
    got = (hz(only["k_z"], m), hz(only["k_h"], m), hz(only["k_rx"], m * only["r_x"] ** 2),
           hz(only["k_ry"], m * only["r_y"] ** 2), hz(only["k_rz"], m * only["r_z"] ** 2))
    assert got == pytest.approx((39.5, 20.0, 84.0, 84.0, 84.0), rel=1e-12)
    # four peaks, (bounce, sway) with the sway 0.3-1 times the bounce: (60, 40) leaves 70
    # and 90, both above 0.8 x 60 and above 40 (2 x 2 x 2 starts); (70, 40) leaves 60 and
    # 90, both above 56 and 40 (8); (70, 60) leaves 40 and 90: 90 only (1); (90, 40),
    # (90, 60) and (90, 70) leave nothing above 72 (none); 40 bounces over no sway
    starts = frame_mode_starts([40.0, 60.0, 70.0, 90.0])
    assert len(starts) == 8 + 8 + 1
    for s in starts:
        m = s["m_b"]
        bounce = hz(s["k_z"], m)
        for key, r in (("k_rx", "r_x"), ("k_ry", "r_y")):
            assert hz(s[key], m * s[r] ** 2) >= 0.8 * bounce - 1e-9
        assert hz(s["k_rz"], m * s["r_z"] ** 2) >= hz(s["k_h"], m) - 1e-9
    assert frame_mode_starts([50.0]) == []
    *_, modes = start_families(Candidate.of("base_compliance"), None, peaks=[40.0, 60.0, 70.0, 90.0])
    assert [m[0]["k_rx"] for m in modes] == [s["k_rx"] for s in starts] and not modes.moved


def test_a_first_members_damping_is_cut_for_the_pair_screen_beside_a_dissipation():
    """diagnose._relaxed_damping: every parameter the catalog marks dissipative (a plate
    mode's damping ratio, a reaction mass's dashpots) times 0.3 and 0.1, kept within its
    bounds, the others as fitted; nothing for an effect without a damping of its own.
    The effects that are themselves a dissipation are the dashpots, the back-EMF and
    friction."""
    from avis.diagnosis.diagnose import RELAXED_DAMPING, _relaxed_damping
    from avis.diagnosis.effect_fit import Candidate
    from avis.physics.effects import available_effects, get_effect

    assert RELAXED_DAMPING == (0.3, 0.1)
    mode = {"f_p": 83.0, "zeta_p": 0.296, "phi_pp": 0.7, "phi_mp": -0.7, "phi_mm": 0.7,
            "phi_pm": -0.7, "phi_x0": 0.0, "phi_0y": 0.0}
    cut = _relaxed_damping(Candidate.of("plate_mode"), [mode])
    assert [c[0]["zeta_p"] for c in cut] == pytest.approx([0.0888, 0.0296])
    assert all({k: v for k, v in c[0].items() if k != "zeta_p"}
               == {k: v for k, v in mode.items() if k != "zeta_p"} for c in cut)
    light = _relaxed_damping(Candidate.of("plate_mode"), [dict(mode, zeta_p=0.005)])
    assert [c[0]["zeta_p"] for c in light] == pytest.approx([0.0015, 0.001])  # its bound
    mass = {"m_a": 0.24, "k_a": 9052.0, "d_a": 35.2, "k_c": 6608.0, "d_c": 0.0}
    cut = _relaxed_damping(Candidate.of("reaction_mass"), [mass])
    assert [c[0]["d_a"] for c in cut] == pytest.approx([10.56, 3.52])
    assert all(c[0]["d_c"] == 0.0 and c[0]["k_a"] == 9052.0 for c in cut)
    assert _relaxed_damping(Candidate.of("time_delay"), [{"tau": 1e-3}]) == []
    # the values of a candidate with options carry them (a lag per coil): left alone
    lag = {"coils": "each", **{f"tau_{i}": 1e-4 for i in range(1, 9)}}
    assert _relaxed_damping(Candidate.of("actuator_lag"), [lag]) == []
    pair = _relaxed_damping(Candidate.of("actuator_lag", "plate_mode"), [lag, mode])
    assert [(c[0], c[1]["zeta_p"]) for c in pair] == [(lag, pytest.approx(0.0888)),
                                                      (lag, pytest.approx(0.0296))]
    assert {e for e in available_effects() if get_effect(e).adds_damping} == {
        "mount_damping", "back_emf", "friction"}
