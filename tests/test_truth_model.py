"""Tests of the independent truth model (tests/truth): hand formulas and the limits of
every effect. Only test_cross_check_against_avis touches avis (two independent
implementations of the paper's Eq. 3 must agree)."""

from __future__ import annotations

import numpy as np
import pytest

from avis.identification.campaign_io import load_campaign
from avis.identification.fit import identify

from truth import effects as fx
from truth.campaigns import (CLASSES, LOW_LEVEL_V, draw_truth, frequency_grid, measure,
                             nominal_table_toml, write_campaign)
from truth.measurement import NoiseSpec, h1_from_spectra
from truth.model import PLATE_SHAPE_MEAN_SQUARE, TruthModel
from truth.table import NOMINAL, TABLE1_TESTS, UNKNOWNS
from truth.timedomain import TimeDomainSpec, TimeTest, simulate, welch_h1

F = np.linspace(0.5, 100.0, 200)
NOMINAL_MODEL = TruthModel()


def _all_tests(model):
    return np.array([model.frequency_response(F, d, p, a) for _, d, p, a in TABLE1_TESTS])


NOMINAL_FRFS = _all_tests(NOMINAL_MODEL)


def _rel(a, b):
    return np.max(np.abs(a - b) / np.abs(b))


def test_rigid_body_modes_are_the_reference_tables():
    # shared/reference-table.md states them to 3 decimals.
    np.testing.assert_allclose(NOMINAL_MODEL.undamped_modes_hz(),
                               [6.318, 6.627, 7.702, 9.679, 12.264, 13.457], atol=6e-4)


def test_single_dof_limits_by_hand():
    """Equal e1..e4 driven together is pure heave; A5 + A7 with e5 = e7 and L4 = L5 is a
    pure torque -2 L4 e about z. Each is a one-degree-of-freedom system."""
    p = dict(NOMINAL, e1=7.0, e2=7.0, e3=7.0, e4=7.0, e5=7.0, e7=7.0)
    model = TruthModel(p)
    w = 2 * np.pi * F
    heave = model.frequency_response(F, {"A1": 1, "A2": 1, "A3": 1, "A4": 1}, [0, 0, 0], "z")
    hand = 4 * 7.0 / (4 * p["ks"] - w**2 * p["m"] + 1j * w * p["d3"])
    np.testing.assert_allclose(heave, hand, rtol=1e-12)
    k_phi = p["kr"] + p["kt"] * (p["L1"] ** 2 + p["L2"] ** 2) / 4
    yaw = model.frequency_response(F, {"A5": 1, "A7": 1}, "M3", "x")
    hand = (p["L2"] / 2) * 2 * p["L4"] * 7.0 / (k_phi - w**2 * p["Izz"] + 1j * w * p["d6"])
    np.testing.assert_allclose(yaw, hand, rtol=1e-12)


def test_cross_check_against_avis():
    """Two independent implementations of the paper's model: the truth model and
    avis.physics.TableModel agree on every Table 1 test (clean, nominal)."""
    pytest.importorskip("avis")
    from avis import Response, TableModel, reference_table

    theirs = TableModel(reference_table())
    for (tid, d, p, a), mine in zip(TABLE1_TESTS, NOMINAL_FRFS):
        ref = theirs.frequency_response(F, d, Response(p, a))
        assert _rel(mine, ref) < 1e-9, f"test {tid}"


def test_delay_is_a_pure_phase():
    tau = 1.3e-3
    H = _all_tests(TruthModel(effects=[fx.TimeDelay(tau)]))
    np.testing.assert_allclose(H / NOMINAL_FRFS,
                               np.broadcast_to(np.exp(-2j * np.pi * F * tau), H.shape), rtol=1e-12)


def test_actuator_lag_is_a_first_order_lag_per_coil():
    fc = (50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0, 120.0)
    model = TruthModel(effects=[fx.ActuatorLag(fc)])
    H = model.frequency_response(F, {"A3": 1.0}, "M1", "z")
    np.testing.assert_allclose(H / NOMINAL_FRFS[2], 1 / (1 + 1j * F / fc[2]), rtol=1e-12)


def test_sensor_highpass_corner_and_limit():
    H = TruthModel(effects=[fx.SensorHighPass(2.0, order=2)]).frequency_response(
        [2.0], {"A1": 1}, "M1", "z")
    H0 = NOMINAL_MODEL.frequency_response([2.0], {"A1": 1}, "M1", "z")
    assert abs(H[0] / H0[0]) == pytest.approx(1 / np.sqrt(2), rel=1e-12)
    assert np.angle(H[0] / H0[0]) == pytest.approx(np.pi / 2, rel=1e-12)
    tiny = _all_tests(TruthModel(effects=[fx.SensorHighPass(1e-9, order=1)]))
    assert _rel(tiny, NOMINAL_FRFS) < 1e-6


def test_plate_mode_far_above_the_band_is_rigid():
    # far above the band a mode leaves only its quasi-static flexibility ~ 1/f_mode^2
    errors = [_rel(_all_tests(TruthModel(effects=[fx.PlateModes(
        (("twist", f, 0.02), ("bending_about_x", f, 0.02)))])), NOMINAL_FRFS) for f in (1e5, 1e6)]
    assert errors[1] < 1e-5
    assert errors[0] / errors[1] == pytest.approx(100, rel=0.05)
    near = TruthModel(effects=[fx.PlateModes((("twist", 60.0, 0.02),))])
    assert _rel(_all_tests(near), NOMINAL_FRFS) > 0.1


def test_twist_mode_frequency_by_hand():
    """On a square plate the twist shape is orthogonal to every rigid motion at the
    springs (on a rectangle its in-plane part couples to yaw by L1/L2 - L2/L1), so
    the coupled mode has modal stiffness mu w0^2 + 4 ks + kt L3^2 ((2/L1)^2 + (2/L2)^2)."""
    p, f0 = dict(NOMINAL, L1=0.3, L2=0.3), 60.0
    model = TruthModel(p, effects=[fx.PlateModes((("twist", f0, 0.01),))])
    mu = p["m"] * PLATE_SHAPE_MEAN_SQUARE["twist"]
    k = mu * (2 * np.pi * f0) ** 2 + 4 * p["ks"] \
        + p["kt"] * p["L3"] ** 2 * ((2 / p["L1"]) ** 2 + (2 / p["L2"]) ** 2)
    f_hand = np.sqrt(k / mu) / (2 * np.pi)
    modes = model.undamped_modes_hz()
    assert np.min(np.abs(modes - f_hand)) < 1e-9 * f_hand
    # and the six rigid modes are untouched by it
    np.testing.assert_allclose(np.sort(modes)[:6], TruthModel(p).undamped_modes_hz(), rtol=1e-9)


def _base(k_foot, mass=20.0, c_foot=100.0):
    feet = tuple((sx * 0.19, sy * 0.165, -0.095) for sx, sy in [(1, 1), (-1, 1), (-1, -1), (1, -1)])
    return fx.CompliantBase(mass, (0.2, 0.25, 0.4), (0.0, 0.0, -0.075), feet,
                            (k_foot, k_foot, k_foot), (c_foot, c_foot, c_foot))


def test_compliant_base_on_a_rigid_floor_is_the_rigid_base():
    stiff = _all_tests(TruthModel(effects=[_base(1e13)]))
    assert _rel(stiff, NOMINAL_FRFS) < 1e-5
    soft = _all_tests(TruthModel(effects=[_base(2e5)]))
    assert _rel(soft, NOMINAL_FRFS) > 0.05


def test_compliant_base_carries_the_actuator_reaction():
    """A free base (no floor) and a heavy plate: driving A1 + ... + A4 pushes plate and
    base apart; momentum is conserved, so the two bodies' heave ratio is -m_b/m."""
    p = dict(NOMINAL, e1=7.0, e2=7.0, e3=7.0, e4=7.0, d3=0.0)
    model = TruthModel(p, effects=[_base(1e-6, mass=10.0, c_foot=0.0)])
    # far above every suspension mode the springs do not matter: pure inertia
    f = np.array([2000.0])
    a = model.assembly
    rhs = (a.B[:a.n] @ np.array([1, 1, 1, 1, 0, 0, 0, 0.0]))[None]
    q = np.linalg.solve(model.dynamic_stiffness(f), rhs[..., None])[0, :, 0]
    ratio = q[a.index("base_z")] / q[a.index("z")]
    assert abs(ratio - (-p["m"] / 10.0)) < 1e-4 * p["m"] / 10.0


def test_back_emf_zero_is_nominal_and_adds_line_dashpots():
    zero = _all_tests(TruthModel(effects=[fx.BackEmf((0.0,) * 8)]))
    np.testing.assert_allclose(zero, NOMINAL_FRFS, rtol=1e-13)
    # heave with equal e: the four vertical coils add 4 e k_b to the z damping
    p = dict(NOMINAL, e1=7.0, e2=7.0, e3=7.0, e4=7.0)
    kb = 5.0
    w = 2 * np.pi * F
    H = TruthModel(p, effects=[fx.BackEmf((kb,) * 8)]).frequency_response(
        F, {"A1": 1, "A2": 1, "A3": 1, "A4": 1}, [0, 0, 0], "z")
    hand = 28.0 / (4 * p["ks"] - w**2 * p["m"] + 1j * w * (p["d3"] + 4 * 7.0 * kb))
    np.testing.assert_allclose(H, hand, rtol=1e-12)


def test_mount_damping_equal_vertical_dashpots_equal_a_diagonal_damping():
    c = 60.0
    p = dict(NOMINAL)
    md = TruthModel(p, effects=[fx.MountDamping(((0.0, 0.0, c),) * 4)])
    diag = dict(p, d1=0.0, d2=0.0, d3=4 * c, d4=4 * c * (p["L2"] / 2) ** 2,
                d5=4 * c * (p["L1"] / 2) ** 2, d6=0.0)
    np.testing.assert_allclose(_all_tests(md), _all_tests(TruthModel(diag)), rtol=1e-11)
    # horizontal dashpots below G couple x with phi_y: no diagonal matrix holds them
    C = TruthModel(p, effects=[fx.MountDamping(((50.0, 50.0, 0.0),) * 4)]).assembly.C
    assert C[0, 4] == pytest.approx(-4 * 50.0 * p["L3"], rel=1e-12)


def test_reaction_mass_limits():
    # inertial actuator with a very soft suspension: the plate gets the full force
    soft = _all_tests(TruthModel(effects=[fx.ReactionMass(tuple(range(8)), 0.2, 1e-4, 1e-6, 0.0)]))
    assert _rel(soft, NOMINAL_FRFS) < 1e-6
    # mass locked to the lower frame by a rigid contact: nominal again
    locked = _all_tests(TruthModel(effects=[fx.ReactionMass(tuple(range(8)), 0.2, 1e6, 0.1, 1.0)]))
    assert _rel(locked, NOMINAL_FRFS) < 1e-6
    # inertial with a 5 Hz suspension: the transmitted force is e m_a s^2 / (m_a s^2 + d s + k)
    # at the plate (checked against a blocked plate at very high impedance is not
    # possible here), so check the low-frequency collapse instead: far below 5 Hz
    # the force is (f / f_a)^2 of e v
    H = TruthModel(effects=[fx.ReactionMass((0,), 0.2, 5.0, 0.1, 0.0)]).frequency_response(
        [0.05], {"A1": 1}, "M1", "z")
    H0 = NOMINAL_MODEL.frequency_response([0.05], {"A1": 1}, "M1", "z")
    assert abs(H[0] / H0[0]) == pytest.approx((0.05 / 5.0) ** 2, rel=0.01)


def test_cm_offset_along_z_is_a_shift_of_every_height():
    dz = 0.012
    off = TruthModel(effects=[fx.CentreOfMassOffset((0.0, 0.0, dz))])
    shifted = TruthModel(dict(NOMINAL, L3=NOMINAL["L3"] + dz, L6=NOMINAL["L6"] + dz))
    np.testing.assert_allclose(_all_tests(off), _all_tests(shifted), rtol=1e-12)
    zero = TruthModel(effects=[fx.CentreOfMassOffset((0.0, 0.0, 0.0))])
    np.testing.assert_allclose(_all_tests(zero), NOMINAL_FRFS, rtol=1e-14)


def test_misalignment_mixes_axes():
    th = np.radians(3.0)
    H = TruthModel(effects=[fx.Misalignment(3.0, (0.0, 1.0, 0.0))]).frequency_response(
        F, {"A1": 1}, "M1", "z")
    Hz = NOMINAL_MODEL.frequency_response(F, {"A1": 1}, "M1", "z")
    Hx = NOMINAL_MODEL.frequency_response(F, {"A1": 1}, "M1", "x")
    np.testing.assert_allclose(H, np.cos(th) * Hz + np.sin(th) * Hx, rtol=1e-12)


def test_hysteretic_mounts_limit_and_loss_factor():
    zero = _all_tests(TruthModel(effects=[fx.HystereticMounts(0.0, 0.0)]))
    np.testing.assert_allclose(zero, NOMINAL_FRFS, rtol=1e-14)
    p = dict(NOMINAL, e1=7.0, e2=7.0, e3=7.0, e4=7.0)
    w = 2 * np.pi * F
    H = TruthModel(p, effects=[fx.HystereticMounts(0.1, 0.5)]).frequency_response(
        F, {"A1": 1, "A2": 1, "A3": 1, "A4": 1}, [0, 0, 0], "z")
    hand = 28.0 / (4 * p["ks"] * (1 + 0.1j) - w**2 * p["m"] + 1j * w * 0.5 * p["d3"])
    np.testing.assert_allclose(H, hand, rtol=1e-12)


def test_h1_scatter_matches_its_coherence_and_averages():
    """The drawn H1's error has the variance B&P give for its coherence and averages."""
    rng = np.random.default_rng(5)
    f = np.linspace(1, 100, 2000)
    H = np.full(f.shape, 1e-4 + 0j)
    # floor noise flat at the sensor, from 0.3 to 3 times the signal: coherence 0.1-0.9
    T = [np.sqrt(1 + (f / 3) ** 4) * np.geomspace(0.3, 3, f.size) + 0j]
    noise = NoiseSpec(ground_rms_m=2e-5, sensor_noise_ms2=0.0, amplifier_noise_ratio=0.0, averages=30)
    H1, coh = h1_from_spectra(rng, f, H, T, np.ones(f.shape), 1.0, noise)
    sigma = np.abs(H1) * np.sqrt((1 - coh) / (2 * 30 * coh))
    z = (H1 - H) / sigma
    assert np.mean(z.real**2 + z.imag**2) / 2 == pytest.approx(1.0, abs=0.1)
    assert 0.2 < np.median(coh) < 0.99     # the case tests something


SHORT = TimeDomainSpec(record_s=16.0)


def test_time_domain_without_friction_is_the_linear_frf():
    tests = [TimeTest(d, p, a, 1.0) for _, d, p, a in (TABLE1_TESTS[0], TABLE1_TESTS[7], TABLE1_TESTS[11])]
    noise = NoiseSpec(ground_rms_m=5e-6)
    u, y, _ = simulate(TruthModel(), tests, SHORT, noise, np.random.default_rng(3))
    f, H, coh, n = welch_h1(u, y, SHORT)
    inner = (f > 1.0) & (f < 99.0)      # the Hann window's edge bins leak
    for t, Hi, ci in zip(tests, H, coh):
        Ht = NOMINAL_MODEL.frequency_response(f, t.drive, t.point, t.direction)
        sigma = np.abs(Hi) * np.sqrt((1 - ci) / (2 * n * ci))
        z = np.abs(Hi - Ht)[inner] / sigma[inner]
        assert np.median(z) < 1.5, t.drive          # Rayleigh median is 1.18
        assert np.percentile(z, 95) < 3.5, t.drive


def test_friction_is_amplitude_dependent():
    tests = [TimeTest({"A5": 1.0}, "M1", "x", lv) for lv in (1.0, LOW_LEVEL_V)]
    model = TruthModel(effects=[fx.Friction(0.2, 0.0)])
    u, y, info = simulate(model, tests, SHORT, NoiseSpec(), np.random.default_rng(4))
    f, H, coh, n = welch_h1(u, y, SHORT)
    band = (f > 5) & (f < 15)        # the horizontal resonances
    H0 = NOMINAL_MODEL.frequency_response(f, {"A5": 1.0}, "M1", "x")
    ratio = [np.mean(np.abs(Hi[band]) / np.abs(H0[band])) for Hi in H]
    assert ratio[1] < ratio[0] < 0.98           # more friction damping at low level
    assert info["regularisation_v_s"] > 0


def test_campaigns_perturb_every_unknown_and_are_deterministic(tmp_path):
    truth = draw_truth("clean", 7, 0)
    for name in UNKNOWNS:
        assert abs(truth.params[name] / NOMINAL[name] - 1) == pytest.approx(0.03, rel=1e-12)
    assert truth.params["d2"] == truth.params["d1"]
    assert truth.params["m"] == NOMINAL["m"]
    a = write_campaign(tmp_path / "a", truth, *measure(truth))
    b = write_campaign(tmp_path / "b", draw_truth("clean", 7, 0), *measure(draw_truth("clean", 7, 0)))
    assert (a / "test_5.csv").read_bytes() == (b / "test_5.csv").read_bytes()
    c = write_campaign(tmp_path / "c", draw_truth("clean", 8, 0), *measure(draw_truth("clean", 8, 0)))
    assert (a / "test_5.csv").read_bytes() != (c / "test_5.csv").read_bytes()
    assert len(frequency_grid()) == 399
    assert '"-L6"' in nominal_table_toml()      # L6 stays a length the fit can move


def test_every_class_draws():
    for cls in CLASSES:
        truth = draw_truth(cls, 1, 0)
        assert (cls == "clean") == (not truth.effects)
        truth.model()          # assembles


@pytest.mark.parametrize("seed", [1, 7])
def test_identify_recovers_the_independent_truths_table(seed, tmp_path):
    """Issue 8's identification claim against data avis did not make: a clean campaign of
    the independent truth model (its table 3 % off Table 1 in every unknown, d2 = d1,
    with its noise), identified from Table 1, gives every parameter within 0.5 % and 3
    standard errors of the truth (measured: worst kr +0.36 % / +1.8 SE at seed 1, e8
    +0.25 % / +1.2 SE at seed 7)."""
    truth = draw_truth("clean", seed, 0)
    tests, info = measure(truth)
    result = identify(load_campaign(write_campaign(tmp_path / "c", truth, tests, info)),
                      method="joint")
    errors = {n: result.values[n] / truth.params[n] - 1 for n in result.parameter_names}
    assert max(abs(e) for e in errors.values()) < 5e-3, errors
    z = {n: (result.values[n] - truth.params[n]) / result.standard_errors[n]
         for n in result.parameter_names}
    assert max(abs(v) for v in z.values()) < 3.0, z


def test_combined_seeds_count_each_class_and_list_each_miss(tmp_path):
    """tests.truth.combine: the per-class table over seeds the docs' held-out figures come
    from (two made-up score files, counted by hand)."""
    import json

    from truth.combine import load, table

    rows_a = [{"class": "clean", "case": 0, "effects": [], "outcome": "right", "said": "no"},
              {"class": "pair", "case": 0, "effects": ["back_emf", "mount_damping"],
               "outcome": "partial", "said": "mount_damping"}]
    rows_b = [{"class": "clean", "case": 0, "effects": [], "outcome": "wrong", "said": "cm_offset"},
              {"class": "pair", "case": 0, "effects": ["time_delay", "plate_modes"],
               "outcome": "right", "said": "plate_mode + time_delay"}]
    for name, rows in (("s10", rows_a), ("s11", rows_b)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "score.json").write_text(json.dumps(rows))
    text = table(load([tmp_path / "s10", tmp_path / "s11"]))
    assert "| clean | 1 of 2 (50 %) | s11 0: clean -> cm_offset (wrong) |" in text
    assert "| pair | 1 of 2 (50 %) | s10 0: back_emf+mount_damping -> mount_damping (partial) |" in text
    assert "| **all** | **2 of 4** | |" in text


def test_combined_times_per_size_and_class(tmp_path):
    """tests.truth.combine --times: medians, largest and the count over 60 s per campaign
    size (tests counted in campaign.toml) and class (made-up times, counted by hand)."""
    import json

    from truth.combine import load, times_table

    rows = [{"campaign": "clean_0", "class": "clean", "case": 0, "diagnose_s": 20.0},
            {"campaign": "clean_1", "class": "clean", "case": 1, "diagnose_s": 70.0},
            {"campaign": "pair_0", "class": "pair", "case": 0, "diagnose_s": 40.0},
            {"campaign": "friction_0", "class": "friction", "case": 0, "diagnose_s": 150.0},
            {"campaign": "pair_1", "class": "pair", "case": 1, "outcome": "error"}]
    folder = tmp_path / "s10"
    for r, n in zip(rows, (12, 12, 12, 15, 12)):
        (folder / "campaigns" / r["campaign"]).mkdir(parents=True)
        (folder / "campaigns" / r["campaign"] / "campaign.toml").write_text("[[test]]\n" * n)
    (folder / "score.json").write_text(json.dumps(rows))
    text = times_table(load([folder]))
    assert "| 12 | clean | 2 | 45.0 | 70.0 | 1 |" in text
    assert "| 12 | pair | 1 | 40.0 | 40.0 | 0 |" in text
    assert "| 12 | **all** | 3 | 40.0 | 70.0 | 1 |" in text
    assert "| 15 | friction | 1 | 150.0 | 150.0 | 1 |" in text
    assert "| 15 | **all** | 1 | 150.0 | 150.0 | 1 |" in text
