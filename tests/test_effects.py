"""The effect catalog against independent ground truth, in the core and in the plant FMU.

Ground truth is never the effect's own code path: hand-derived single-degree-of-freedom
formulas, analytic factors (high-pass, lag, delay), the nominal TableModel of a table
edited by hand, closed-form limits (rigid or free reaction mass, stiff floor), the
describing-function equation of a sliding mass solved as a quadratic, and for the FMU
the continuous TableModel frequency response seen through the zero-order hold.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from avis.physics import Response, TableModel, reference_table, table_from_dict, table_to_toml
from avis.physics.effects import (Effect, EffectError, available_effects, effects_to_table, load_effect)
from avis.physics.rigid_body import point_jacobian

FREQS = np.array([0.5, 2.5, 5.0, 7.0, 10.0, 14.0, 20.0, 50.0, 100.0])  # Hz
RESPONSES = [Response("M1", "z"), Response("M3", "x", "velocity"),
             Response("acc5", None, "acceleration"), Response("M2", "y", "acceleration")]
DRIVES = [{"A1": 1.0}, {"A5": 1.0, "A7": 1.0}, {"A1": 1, "A4": 1, "A2": -1, "A3": -1}]
# Realistic "on" values per effect, used by several tests and for the FMUs.
TWIST = {"phi_pp": 0.68, "phi_mp": -0.68, "phi_mm": 0.68, "phi_pm": -0.68, "phi_x0": 0.0,
         "phi_0y": 0.0}  # the twist of the reference plate (at the nodes, modal mass 1 kg)
ON_VALUES = {
    "sensor_highpass": {"f_hp": 2.0, "zeta_hp": 0.7},
    "actuator_lag": {"tau": 2e-3},
    "time_delay": {"tau": 2.5e-3},  # 2.5 steps of 1 ms: the FMU's split step is exact
    "cm_offset": {"dx": 0.01, "dy": -0.02, "dz": 0.006},
    "misalignment": {"target": "A5", "tilt_a": 0.05, "tilt_b": -0.03},
    "plate_mode": {"f_p": 60.0, "zeta_p": 0.05, **TWIST, "phi_x0": 0.1},
    "reaction_mass": {"m_a": 0.3, "k_a": 2000.0, "d_a": 5.0, "k_c": 800.0, "d_c": 2.0},
    "mount_damping": {"c_x1": 60.0, "c_y1": 80.0, "c_z1": 70.0, "c_x2": 75.0, "c_y2": 65.0,
                      "c_z2": 60.0, "c_x3": 70.0, "c_y3": 70.0, "c_z3": 80.0, "c_x4": 65.0,
                      "c_y4": 75.0, "c_z4": 65.0},
    "back_emf": {"kappa": 4.0},
    "friction": {"F_c": 0.5, "actuators": "vertical"},
    "base_compliance": {"m_b": 40.0, "r_x": 0.11, "r_y": 0.13, "r_z": 0.16, "depth": 0.02,
                        "k_h": 6e5, "k_z": 1e6, "k_rx": 2e4, "k_ry": 3e4, "k_rz": 4e4,
                        "h_e": 0.03, "beta_h": 5e-4, "beta_v": 3e-4},
}


@pytest.fixture(scope="module")
def table():
    return reference_table()


@pytest.fixture(scope="module")
def nominal(table):
    return TableModel(table)


def symmetric_table(horizontal_at_g: bool = True):
    """Springs and vertical actuators in the plane of G at (+-a, +-b, 0), equal gains,
    and (optionally) one x actuator through G: z, x and each rotation decouple."""
    data = reference_table().to_dict()
    data["inertia"] = {"m": 20.0, "Ixx": 0.3, "Iyy": 0.25, "Izz": 0.5}
    data["lengths"] = {"a": 0.2, "b": 0.15}
    corners = [("a", "b"), ("-a", "b"), ("-a", "-b"), ("a", "-b")]
    data["suspension"] = {"ks": 10000.0, "kt": 30000.0, "kr": 1000.0, "springs": [
        {"name": f"S{i + 1}", "position": [x, y, 0.0]} for i, (x, y) in enumerate(corners)]}
    data["damping"] = {"d1": 100.0, "d2": 100.0, "d3": 200.0, "d4": 5.0, "d5": 4.0, "d6": 6.0}
    acts = [{"name": f"A{i + 1}", "position": [x, y, 0.0], "direction": [0, 0, 1], "e": 5.0}
            for i, (x, y) in enumerate(corners)]
    if horizontal_at_g:
        acts.append({"name": "A5", "position": [0.0, 0.0, 0.0], "direction": [1, 0, 0], "e": 5.0})
    data["actuator"] = acts
    data["accelerometer"] = [{"name": f"acc{i + 1}", "at_actuator": f"A{i + 1}"} for i in range(4)]
    data["point"] = [{"name": "G", "position": [0.0, 0.0, 0.0]}]
    return table_from_dict(data, source="symmetric")


# --------------------------------------------------------------------------- registry, API
def test_catalog_has_the_issue_ids_with_documented_parameters():
    ids = set(available_effects())
    assert {"sensor_highpass", "reaction_mass", "actuator_lag", "time_delay", "cm_offset",
            "mount_damping", "friction", "base_compliance", "plate_mode", "misalignment",
            "back_emf"} <= ids
    for eff in available_effects().values():
        assert eff.explanation.strip() and eff.title
        for p in eff.parameters:
            assert p.unit and p.description and p.bounds[0] <= p.bounds[1]
            assert eff.resolve({})[p.name] == p.default


@pytest.mark.parametrize("effect_id", sorted(ON_VALUES))
def test_off_values_equal_the_nominal_model_exactly(effect_id, table, nominal):
    model = TableModel(table, [(effect_id, {})])
    np.testing.assert_array_equal(model.A, nominal.A)
    np.testing.assert_array_equal(model.B, nominal.B)
    # Same matrices bit for bit; the responses differ only by the order of the
    # solves (one stacked solve for all actuators against one per frequency): 1e-12
    # of the largest value (cross-axis responses are tiny at some frequencies).
    level = {"level": 1.0}
    for drive in DRIVES:
        for r in RESPONSES:
            h0 = nominal.frequency_response(FREQS, drive, r)
            np.testing.assert_allclose(model.frequency_response(FREQS, drive, r, **level), h0,
                                       rtol=1e-12, atol=1e-12 * np.max(np.abs(h0)))
    np.testing.assert_allclose(model.transmissibility(FREQS, "M1", "z"),
                               nominal.transmissibility(FREQS, "M1", "z"), rtol=1e-12)


def test_values_are_checked_and_every_problem_listed(table):
    with pytest.raises(EffectError) as err:
        TableModel(table, [("time_delay", {"tau": -1.0, "tua": 1.0}),
                              ("misalignment", {"target": "A9"}), ("no_such_effect", {})])
    text = str(err.value)
    for needle in ("tau", "tua", "no_such_effect"):
        assert needle in text
    with pytest.raises(EffectError, match="A9"):
        TableModel(table, [("misalignment", {"target": "A9", "tilt_a": 0.01})])


def test_with_effect_and_table_round_trip(table, tmp_path):
    model = TableModel(table).with_effect("reaction_mass", m_a=0.3, k_a=2000.0) \
        .with_effect("time_delay", tau=1e-3)
    described = effects_to_table(table, model.effects)
    path = tmp_path / "t.toml"
    path.write_text(table_to_toml(described), encoding="utf-8")
    from avis.physics import load_table
    back = TableModel(load_table(path))
    assert [e.id for e, _ in back.effects] == ["reaction_mass", "time_delay"]
    r = Response("M1", "z")
    np.testing.assert_array_equal(back.frequency_response(FREQS, {"A1": 1}, r),
                                  model.frequency_response(FREQS, {"A1": 1}, r))
    # TableModel.with_effect gives the same model
    via_table_model = TableModel(table).with_effect("reaction_mass", m_a=0.3, k_a=2000.0)
    np.testing.assert_array_equal(via_table_model.A, TableModel(
        table, [("reaction_mass", {"m_a": 0.3, "k_a": 2000.0})]).A)


# --------------------------------------------------------------------------- analytic factors
def test_sensor_highpass_is_the_analytic_factor(table, nominal):
    f_hp, zeta = 1.5, 0.6
    model = TableModel(table, [("sensor_highpass", {"f_hp": f_hp, "zeta_hp": zeta})])
    s, w = 2j * np.pi * FREQS, 2 * np.pi * f_hp
    factor = s ** 2 / (s ** 2 + 2 * zeta * w * s + w ** 2)
    for r in RESPONSES:
        np.testing.assert_allclose(model.frequency_response(FREQS, {"A2": 1}, r),
                                   nominal.frequency_response(FREQS, {"A2": 1}, r) * factor,
                                   rtol=1e-12)
    only_built_in = TableModel(table, [("sensor_highpass", {"f_hp": f_hp, "sensors": "built_in"})])
    np.testing.assert_array_equal(only_built_in.frequency_response(FREQS, {"A2": 1}, RESPONSES[0]),
                                  nominal.frequency_response(FREQS, {"A2": 1}, RESPONSES[0]))
    # first order (one RC stage): s / (s + w), the damping ratio unused
    first = TableModel(table, [("sensor_highpass", {"f_hp": f_hp, "order": "1", "zeta_hp": 1.3})])
    for r in RESPONSES:
        np.testing.assert_allclose(first.frequency_response(FREQS, {"A2": 1}, r),
                                   nominal.frequency_response(FREQS, {"A2": 1}, r) * s / (s + w),
                                   rtol=1e-12)


def test_time_delay_and_actuator_lag_are_analytic_factors(table, nominal):
    s = 2j * np.pi * FREQS
    delayed = TableModel(table, [("time_delay", {"tau": 1.3e-3})])
    lagged = TableModel(table, [("actuator_lag", {"tau": 2e-3})])
    for r in RESPONSES:
        h0 = nominal.frequency_response(FREQS, {"A6": 1}, r)
        np.testing.assert_allclose(delayed.frequency_response(FREQS, {"A6": 1}, r),
                                   h0 * np.exp(-s * 1.3e-3), rtol=1e-12)
        np.testing.assert_allclose(lagged.frequency_response(FREQS, {"A6": 1}, r),
                                   h0 / (1 + s * 2e-3), rtol=1e-9)
    # base motion does not pass through the drive path
    np.testing.assert_allclose(delayed.transmissibility(FREQS), nominal.transmissibility(FREQS),
                               rtol=1e-12)


def test_a_lag_per_coil_is_each_coils_own_factor_and_zero_is_no_lag(table, nominal):
    """coils = each: a drive of two actuators is the sum of each one's response times its
    own 1 / (1 + s tau_k); tau = 0 on a coil leaves it unlagged (no state)."""
    s = 2j * np.pi * FREQS
    names = list(table.actuator_names)
    taus = {f"tau_{k + 1}": 1e-4 * (k + 1) for k in range(len(names))}
    taus[f"tau_{names.index('A7') + 1}"] = 0.0
    lagged = TableModel(table, [("actuator_lag", {"coils": "each", **taus})])
    tau_a5 = taus[f"tau_{names.index('A5') + 1}"]
    for r in RESPONSES:
        h5 = nominal.frequency_response(FREQS, {"A5": 1}, r)
        h7 = nominal.frequency_response(FREQS, {"A7": 1}, r)
        np.testing.assert_allclose(lagged.frequency_response(FREQS, {"A5": 1, "A7": 1}, r),
                                   h5 / (1 + s * tau_a5) + h7, rtol=1e-9, atol=1e-15)
    # one value on every coil is the shared lag
    same = TableModel(table, [("actuator_lag", {"coils": "each", **{k: 2e-3 for k in taus}})])
    shared = TableModel(table, [("actuator_lag", {"tau": 2e-3})])
    np.testing.assert_allclose(same.frequency_response(FREQS, {"A6": 1}, RESPONSES[0]),
                               shared.frequency_response(FREQS, {"A6": 1}, RESPONSES[0]),
                               rtol=1e-12)


def test_inertial_reaction_masses_on_every_actuator_tend_to_a_sensor_highpass_on_the_table1_tests():
    """An inertial reaction mass (the coil on a spring k_a, dashpot d_a, hanging on the
    plate) puts F m_a s^2 / (m_a s^2 + d_a s + k_a) on the plate: the drive through a
    second-order high-pass at f_a = sqrt(k_a / m_a) / 2 pi. On every actuator, every
    Table 1 test (actuators in, the external sensor out) is then the sensor high-pass's
    response but for the masses' own inertia on the plate: the difference falls in
    proportion to m_a. Floor motion does not pass through the actuators, so the
    transmissibility tells them apart at any mass."""
    from avis.identification.table1 import TABLE1_TESTS

    table = reference_table()
    freqs = np.linspace(0.5, 100.0, 200)
    f_a, zeta = 2.0, 0.3
    highpass = TableModel(table, [("sensor_highpass", {"f_hp": f_a, "zeta_hp": zeta})])
    table1, floor = [], []
    for m in (0.05, 0.005):
        k = m * (2 * np.pi * f_a) ** 2
        masses = TableModel(table, [("reaction_mass", {"m_a": m, "k_a": k, "k_c": 0.0,
                                                        "d_a": 2 * zeta * np.sqrt(k * m)})])
        table1.append(max(np.max(np.abs(
            masses.frequency_response(freqs, dict(t.drive), Response(t.point, t.direction))
            / highpass.frequency_response(freqs, dict(t.drive), Response(t.point, t.direction))
            - 1.0)) for t in TABLE1_TESTS))
        floor.append(np.max(np.abs(masses.transmissibility(freqs)
                                   / highpass.transmissibility(freqs) - 1.0)))
    assert table1[0] < 0.2 and 8.0 < table1[0] / table1[1] < 12.0   # in proportion to m_a
    assert min(floor) > 5.0                                          # the floor tells


# --------------------------------------------------------------------------- geometry
def test_cm_offset_equals_the_table_with_every_point_moved(table):
    dx, dy, dz = 0.012, -0.007, 0.009
    data = table.to_dict()
    lengths = table.lengths

    def moved(pos):
        p = table.position(pos)
        return [float(p[0] - dx), float(p[1] - dy), float(p[2] - dz)]

    for sp in data["suspension"]["springs"]:
        sp["position"] = moved(sp["position"])
    for group in ("actuator", "point"):
        for item in data[group]:
            item["position"] = moved(item["position"])
    hand = TableModel(table_from_dict(data))
    assert lengths  # positions above were expressions of the lengths
    model = TableModel(table, [("cm_offset", {"dx": dx, "dy": dy, "dz": dz})])
    for drive in DRIVES:
        for r in RESPONSES:
            h = hand.frequency_response(FREQS, drive, r)
            np.testing.assert_allclose(model.frequency_response(FREQS, drive, r), h,
                                       rtol=1e-12, atol=1e-12 * np.max(np.abs(h)))


def test_misalignment_tilts_an_actuator_or_a_sensor(table, nominal):
    theta = 0.04
    # A5 points along x; tilt_a turns it about e_a = z x x = y: n' = (cos t, 0, -sin t).
    data = table.to_dict()
    data["actuator"][4]["direction"] = [math.cos(theta), 0.0, -math.sin(theta)]
    # the built-in accelerometer at A5 is a separate part: it keeps reading along x
    data["accelerometer"][4] = {"name": "acc5", "position": data["actuator"][4]["position"],
                                "direction": [1.0, 0.0, 0.0]}
    hand = TableModel(table_from_dict(data))
    model = TableModel(table, [("misalignment", {"target": "A5", "tilt_a": theta})])
    for r in RESPONSES:
        np.testing.assert_allclose(model.frequency_response(FREQS, {"A5": 1}, r),
                                   hand.frequency_response(FREQS, {"A5": 1}, r), rtol=1e-12)
    # acc1 reads z; tilt_a turns it about x: it reads along (0, -sin t, cos t).
    sensor = TableModel(table, [("misalignment", {"target": "acc1", "tilt_a": theta})])
    tilted = Response("acc1", (0.0, -math.sin(theta), math.cos(theta)), "acceleration")
    np.testing.assert_allclose(
        sensor.frequency_response(FREQS, {"A5": 1}, Response("acc1", None, "acceleration")),
        nominal.frequency_response(FREQS, {"A5": 1}, tilted), rtol=1e-12)
    # the external sensor's mount turned about z by tilt_c: an x reading at M1 reads along
    # (cos t, sin t, 0); a z reading is unchanged
    ext = TableModel(table, [("misalignment", {"target": "external", "tilt_c": theta})])
    turned = Response("M1", (math.cos(theta), math.sin(theta), 0.0), "displacement")
    np.testing.assert_allclose(ext.frequency_response(FREQS, {"A6": 1}, Response("M1", "x")),
                               nominal.frequency_response(FREQS, {"A6": 1}, turned), rtol=1e-12)
    np.testing.assert_allclose(ext.frequency_response(FREQS, {"A6": 1}, Response("M1", "z")),
                               nominal.frequency_response(FREQS, {"A6": 1}, Response("M1", "z")),
                               rtol=1e-12)
    with pytest.raises(EffectError, match="tilt_c"):
        TableModel(table, [("misalignment", {"target": "A5", "tilt_c": 0.01})])


# --------------------------------------------------------------------------- damping
def _uniform_mounts(c_z, c_x, c_y):
    return {f"c_{axis}{i}": {"x": c_x, "y": c_y, "z": c_z}[axis]
            for i in range(1, 5) for axis in "xyz"}


def test_mount_damping_single_dof_in_a_symmetric_table():
    t = symmetric_table()
    c_z, c_x = 50.0, 30.0
    model = TableModel(t, [("mount_damping", _uniform_mounts(c_z, c_x, 40.0))])
    s = 2j * np.pi * FREQS
    m, ks, kt, e = 20.0, 10000.0, 30000.0, 5.0
    four = {"A1": 1, "A2": 1, "A3": 1, "A4": 1}
    # z: all four vertical actuators, m z'' + 4 c_z z' + 4 ks z = 4 e v
    np.testing.assert_allclose(model.frequency_response(FREQS, four, Response("G", "z")),
                               4 * e / (m * s ** 2 + 4 * c_z * s + 4 * ks), rtol=1e-10)
    # x through G: m x'' + 4 c_x x' + kt x = e v
    np.testing.assert_allclose(model.frequency_response(FREQS, {"A5": 1}, Response("G", "x")),
                               e / (m * s ** 2 + 4 * c_x * s + kt), rtol=1e-10)
    # rocking about x: Ixx phi'' + 4 c_z b^2 phi' + 4 ks b^2 phi = 4 e b v; point at y = b
    b, Ixx = 0.15, 0.3
    rock = {"A1": 1, "A2": 1, "A3": -1, "A4": -1}
    np.testing.assert_allclose(
        model.frequency_response(FREQS, rock, Response((0.0, b, 0.0), "z")),
        b * 4 * e * b / (Ixx * s ** 2 + 4 * c_z * b * b * s + 4 * ks * b * b), rtol=1e-10)


def test_mount_dashpots_couple_the_coordinates_through_their_positions(table):
    """One dashpot along z at mount 1 and one along x at mount 3 (reference table):
    u_z = z + phi_x y - phi_y x and u_x = x + phi_y z - phi_z y at the mount, so the
    damping matrix is c n n^T with n = (0, 0, 1, y, -x, 0) and (1, 0, 0, 0, z, -y),
    replacing the diagonal one."""
    values = {k: 0.0 for k in _uniform_mounts(0, 0, 0)}
    values.update(c_z1=90.0, c_x3=40.0)
    model = TableModel(table, [("mount_damping", values)])
    x1, y1, z1 = table.position(table.suspension.spring_positions[0])
    x3, y3, z3 = table.position(table.suspension.spring_positions[2])
    nz = np.array([0, 0, 1, y1, -x1, 0])
    nx = np.array([1, 0, 0, 0, z3, -y3])
    np.testing.assert_allclose(model.D, 90.0 * np.outer(nz, nz) + 40.0 * np.outer(nx, nx),
                               rtol=1e-12, atol=1e-12)
    three = symmetric_table().to_dict()
    three["suspension"]["springs"] = three["suspension"]["springs"][:3]
    with pytest.raises(EffectError, match="only 3 springs"):
        TableModel(table_from_dict(three), [("mount_damping", {"c_z4": 1.0})])


def test_back_emf_adds_a_dashpot_e_kappa_per_actuator():
    t = symmetric_table()
    kappa = 3.0
    model = TableModel(t, [("back_emf", {"kappa": kappa})])
    s = 2j * np.pi * FREQS
    m, ks, d3, e = 20.0, 10000.0, 200.0, 5.0
    four = {"A1": 1, "A2": 1, "A3": 1, "A4": 1}
    np.testing.assert_allclose(model.frequency_response(FREQS, four, Response("G", "z")),
                               4 * e / (m * s ** 2 + (d3 + 4 * e * kappa) * s + 4 * ks), rtol=1e-10)


def test_friction_describing_function_of_a_sliding_mass():
    """x drive through G of the symmetric table: the plate slides as one mass on four
    Coulomb contacts. The first harmonic of 4 F_c sign(x') is (16 F_c / pi) in phase
    with the velocity, so |F|^2 = ((kt - m w^2) X)^2 + (d1 w X + 16 F_c / pi)^2, a
    quadratic in the amplitude X."""
    t = symmetric_table()
    F_c, level = 0.8, 1.0
    model = TableModel(t, [("friction", {"F_c": F_c, "actuators": "vertical"})])
    # the same four corners as mounts that slide in 3-D: the same first harmonic
    mounts = TableModel(t, [("friction", {"F_m": F_c})])
    assert [c.directions.shape for c in mounts.system.friction] == [(3, 3)] * 4
    f = np.array([2.0, 5.0, 6.1, 8.0, 15.0])
    w = 2 * np.pi * f
    m, kt, d1, e = 20.0, 30000.0, 100.0, 5.0
    F = e * math.sqrt(2) * level
    a = (kt - m * w ** 2) ** 2 + (d1 * w) ** 2
    bq = 2 * d1 * w * 16 * F_c / math.pi
    cq = (16 * F_c / math.pi) ** 2 - F ** 2
    X = (-bq + np.sqrt(bq ** 2 - 4 * a * cq)) / (2 * a)
    h = model.frequency_response(f, {"A5": 1}, Response("G", "x"), level=level)
    np.testing.assert_allclose(np.abs(h) * math.sqrt(2) * level, X, rtol=1e-6)
    h = mounts.frequency_response(f, {"A5": 1}, Response("G", "x"), level=level)
    np.testing.assert_allclose(np.abs(h) * math.sqrt(2) * level, X, rtol=1e-6)


def test_friction_matters_less_at_higher_drive_level(table, nominal):
    model = TableModel(table, [("friction", {"F_c": 0.5})])
    r = Response("M1", "x")
    h0 = nominal.frequency_response(FREQS, {"A5": 1}, r)
    errors = [np.max(np.abs(model.frequency_response(FREQS, {"A5": 1}, r, level=lv) / h0 - 1))
              for lv in (0.05, 0.2, 1.0, 5.0, 50.0)]
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.01 < errors[0]
    with pytest.raises(ValueError, match="level"):
        model.frequency_response(FREQS, {"A5": 1}, r)


# --------------------------------------------------------------------------- structure
def test_plate_mode_shape_takes_the_node_values_and_bends_in_plane(table):
    """The quadratic through the six nodes, and Kirchhoff's in-plane motion -z grad w."""
    from avis.physics.effects import plate_shape

    a, b = 0.174, 0.150
    values = {"phi_pp": 0.3, "phi_mp": -0.1, "phi_mm": 0.25, "phi_pm": 0.05, "phi_x0": -0.2,
              "phi_0y": 0.4}
    shape = plate_shape(table, values)
    nodes = {"phi_pp": (a, b), "phi_mp": (-a, b), "phi_mm": (-a, -b), "phi_pm": (a, -b),
             "phi_x0": (a, 0.0), "phi_0y": (0.0, b)}
    for k, (x, y) in nodes.items():
        assert shape(np.array([x, y, 0.0]))[2] == pytest.approx(values[k], abs=1e-12)
    # a bending about x, w = c (eta^2 - 1/3): in-plane motion -z dw/dy = -z 2 c eta / b
    c = 0.6
    bend = {k: c * ((y / b) ** 2 - 1 / 3) for k, (x, y) in nodes.items()}
    shape = plate_shape(table, bend)
    r = np.array([0.05, 0.08, -0.054])
    eta = r[1] / b
    np.testing.assert_allclose(shape(r), [0.0, -r[2] * 2 * c * eta / b, c * (eta ** 2 - 1 / 3)],
                               atol=1e-12)


def test_plate_mode_against_a_hand_assembled_seven_coordinate_model():
    """Symmetric table (springs and vertical actuators at the corners, in the plate's
    mid-plane, so no in-plane motion at them): one mode of shape values psi_i at the
    corners adds a coordinate q with unit mass, stiffness w_p^2 + ks sum psi_i^2,
    damping 2 zeta w_p, coupling ks psi_i through each spring's z and force e psi_i
    from each corner actuator. Built here by hand, compared with the effect."""
    t = symmetric_table(horizontal_at_g=False)
    a, b, ks, e = 0.2, 0.15, 10000.0, 5.0
    psi = {"phi_pp": 0.4, "phi_mp": -0.3, "phi_mm": 0.5, "phi_pm": -0.2, "phi_x0": 0.1,
           "phi_0y": -0.25}
    f_p, zeta = 45.0, 0.03
    model = TableModel(t, [("plate_mode", {"f_p": f_p, "zeta_p": zeta, **psi})])
    nominal = TableModel(t)
    corners = [(a, b), (-a, b), (-a, -b), (a, -b)]  # springs S1..S4 = actuators A1..A4
    pc = [psi["phi_pp"], psi["phi_mp"], psi["phi_mm"], psi["phi_pm"]]
    wp = 2 * np.pi * f_p
    M = np.zeros((7, 7))
    M[:6, :6] = nominal.M
    M[6, 6] = 1.0
    K = np.zeros((7, 7))
    K[:6, :6] = nominal.K
    D = np.zeros((7, 7))
    D[:6, :6] = nominal.D
    D[6, 6] = 2 * zeta * wp
    K[6, 6] = wp ** 2
    E = np.zeros((7, 4))
    E[:6] = nominal.E
    for i, ((x, y), p) in enumerate(zip(corners, pc)):
        nz = np.array([0, 0, 1, y, -x, 0.0])   # rigid z displacement of corner i
        K[:6, 6] += ks * p * nz
        K[6, :6] += ks * p * nz
        K[6, 6] += ks * p * p
        E[6, i] = e * p
    w = 2 * np.pi * FREQS
    Z = K[None] - w[:, None, None] ** 2 * M[None] + 1j * w[:, None, None] * D[None]
    q = np.linalg.solve(Z, np.broadcast_to(E, (len(w), 7, 4)))
    # the sensor G = (0, 0, 0): z plus the quadratic's centre value p0; with the corner
    # means S = p0 + p4 + p5 and slopes p1, p2, the edge nodes give p0 + p1 + p4 and
    # p0 + p2 + p5, so p0 = (phi_x0 - p1) + (phi_0y - p2) - S
    p1 = (pc[0] - pc[1] - pc[2] + pc[3]) / 4
    p2 = (pc[0] + pc[1] - pc[2] - pc[3]) / 4
    p0 = (psi["phi_x0"] - p1) + (psi["phi_0y"] - p2) - sum(pc) / 4
    for drive in ({"A1": 1}, {"A1": 1, "A2": -1, "A3": 1, "A4": -1}):
        wv = np.array([drive.get(n, 0.0) for n in ("A1", "A2", "A3", "A4")])
        want = (q[:, 2] + p0 * q[:, 6]) @ wv
        np.testing.assert_allclose(model.frequency_response(FREQS, drive, Response("G", "z")),
                                   want, rtol=1e-9)


def test_reaction_mass_tied_to_the_lower_plate_two_dof_formula():
    """Symmetric table, a reaction mass on each corner actuator, held by k_a, d_a to the
    plate and k_c, d_c to the (fixed) lower plate; the four equal drives move plate (z)
    and masses (y) in z only:
      m z'' + d3 z' + 4 ks z + 4 k_a (z - y) + 4 d_a (z' - y') = 4 e v
      m_a y'' + k_a (y - z) + d_a (y' - z') + k_c y + d_c y' = -e v."""
    t = symmetric_table(horizontal_at_g=False)
    m, ks, d3, e = 20.0, 10000.0, 200.0, 5.0
    m_a, k_a, d_a, k_c, d_c = 0.3, 3000.0, 4.0, 1500.0, 2.0
    model = TableModel(t, [("reaction_mass", {"m_a": m_a, "k_a": k_a, "d_a": d_a, "k_c": k_c,
                                               "d_c": d_c})])
    s = 2j * np.pi * FREQS
    a11 = m * s ** 2 + d3 * s + 4 * ks + 4 * (k_a + d_a * s)
    a12 = -4 * (k_a + d_a * s)
    a21 = -(k_a + d_a * s)
    a22 = m_a * s ** 2 + k_a + d_a * s + k_c + d_c * s
    z = (4 * e * a22 - a12 * (-e)) / (a11 * a22 - a12 * a21)
    four = {"A1": 1, "A2": 1, "A3": 1, "A4": 1}
    np.testing.assert_allclose(model.frequency_response(FREQS, four, Response("G", "z")), z,
                               rtol=1e-9)


def test_reaction_mass_free_and_rigid_limits(table, nominal):
    m_a = 0.4
    free = TableModel(table, [("reaction_mass", {"m_a": m_a, "k_a": 0.0, "d_a": 0.0})])
    for drive in DRIVES:
        for r in RESPONSES:
            np.testing.assert_allclose(free.frequency_response(FREQS, drive, r),
                                       nominal.frequency_response(FREQS, drive, r), rtol=1e-9)
    # A stiff k_a locks each mass to the plate: M' = M + m_a sum T^T n n^T T, and the
    # actuator pushes only itself (the force e v m_a s^2 / (m_a s^2 + k_a) -> 0).
    # k_a = 1e10 N/m: the mass lags the plate by m_a w^2 / k_a = 1.6e-5 at 100 Hz.
    rigid = TableModel(table, [("reaction_mass", {"m_a": m_a, "k_a": 1e10, "d_a": 0.0})])
    Mp = nominal.M.copy()
    for a in table.actuators:
        c = point_jacobian(table.position(a.position)).T @ np.asarray(a.direction)
        Mp += m_a * np.outer(c, c)
    w = 2 * np.pi * FREQS
    Z = nominal.K[None] - w[:, None, None] ** 2 * Mp[None] + 1j * w[:, None, None] * nominal.D[None]
    rhs = (nominal.K + 1j * w[:, None, None] * nominal.D) @ np.eye(6)[2]
    q = np.linalg.solve(Z, rhs[..., None])[..., 0]
    row = np.array([0, 0, 1.0]) @ point_jacobian(table.point_position("M1"))
    np.testing.assert_allclose(rigid.transmissibility(FREQS, "M1", "z"), q @ row, rtol=1e-4)
    h = rigid.frequency_response(FREQS, {"A1": 1}, Response("M1", "z"))
    h0 = nominal.frequency_response(FREQS, {"A1": 1}, Response("M1", "z"))
    assert np.max(np.abs(h / h0)) < 1e-4


def _floor(k_h, k_z, k_r, beta=0.0):
    return {"k_h": k_h, "k_z": k_z, "k_rx": k_r, "k_ry": k_r, "k_rz": k_r, "beta_h": beta,
            "beta_v": beta}


def test_base_compliance_with_a_stiff_floor_is_nominal(table, nominal):
    stiff = TableModel(table, [("base_compliance", {"m_b": 50.0, **_floor(1e11, 1e11, 1e10)})])
    # The frame follows the floor to m_b w^2 / k = 2e-4 at 100 Hz: rtol 5e-4.
    for r in RESPONSES:
        h0 = nominal.frequency_response(FREQS, {"A3": 1}, r)
        np.testing.assert_allclose(stiff.frequency_response(FREQS, {"A3": 1}, r), h0,
                                   rtol=5e-4, atol=1e-6 * np.max(np.abs(h0)))
    np.testing.assert_allclose(stiff.transmissibility(FREQS), nominal.transmissibility(FREQS),
                               rtol=5e-4)
    soft = TableModel(table, [("base_compliance", ON_VALUES["base_compliance"])])
    h = soft.frequency_response(FREQS, {"A3": 1}, RESPONSES[0])
    assert np.max(np.abs(h / nominal.frequency_response(FREQS, {"A3": 1}, RESPONSES[0]) - 1)) > 0.01


def test_base_compliance_floating_base_two_body_formulas():
    """The four corner actuators of the symmetric table push plate (m) and base frame
    (m_b) apart; on a floor much softer than the springs momentum is conserved, so the
    relative motion r obeys mu r'' + d3 r' + 4 ks r = 4 e v (mu = m m_b / (m + m_b)) and
    the plate moves z = r m_b / (m + m_b). In rocking about x the same with the
    inertias: the plate's Ixx and the frame's I_b = m_b r_x^2 about its centre of mass,
    which lies in the springs' plane (depth 0), d4 and 4 ks b^2, torque 4 e b."""
    t = symmetric_table(horizontal_at_g=False)
    m, m_b, ks, d3, d4, e, b, Ixx, r_x = 20.0, 60.0, 10000.0, 200.0, 5.0, 5.0, 0.15, 0.3, 0.1
    model = TableModel(t, [("base_compliance", {"m_b": m_b, "r_x": r_x, "depth": 0.0,
                                                 **_floor(1e3, 1e3, 10.0)})])
    # The floor modes lie near 0.6 Hz; at 10 Hz and above its stiffness changes the
    # answer by k / (m_b w^2) < 0.5 %.
    f = np.array([10.0, 20.0, 50.0, 100.0])
    s = 2j * np.pi * f
    mu = m * m_b / (m + m_b)
    z_plate = 4 * e / (mu * s ** 2 + d3 * s + 4 * ks) * m_b / (m + m_b)
    four = {"A1": 1, "A2": 1, "A3": 1, "A4": 1}
    np.testing.assert_allclose(model.frequency_response(f, four, Response("G", "z")), z_plate,
                               rtol=0.01)
    Ib = m_b * r_x ** 2
    mu_r = Ixx * Ib / (Ixx + Ib)
    phi = 4 * e * b / (mu_r * s ** 2 + d4 * s + 4 * ks * b * b) * Ib / (Ixx + Ib)
    rock = {"A1": 1, "A2": 1, "A3": -1, "A4": -1}
    np.testing.assert_allclose(model.frequency_response(f, rock, Response((0.0, b, 0.0), "z")),
                               b * phi, rtol=0.01)


# --------------------------------------------------------------------------- combinations
def test_effects_combine_in_either_order(table):
    r = Response("M1", "z")
    s = 2j * np.pi * FREQS
    rm = TableModel(table, [("reaction_mass", ON_VALUES["reaction_mass"])])
    pair = TableModel(table, [("time_delay", {"tau": 1e-3}),
                                 ("reaction_mass", ON_VALUES["reaction_mass"])])
    np.testing.assert_allclose(pair.frequency_response(FREQS, {"A1": 1}, r),
                               rm.frequency_response(FREQS, {"A1": 1}, r) * np.exp(-s * 1e-3),
                               rtol=1e-12)
    a = TableModel(table, [("base_compliance", ON_VALUES["base_compliance"]),
                              ("back_emf", ON_VALUES["back_emf"]),
                              ("reaction_mass", ON_VALUES["reaction_mass"])])
    b = TableModel(table, [("reaction_mass", ON_VALUES["reaction_mass"]),
                              ("back_emf", ON_VALUES["back_emf"]),
                              ("base_compliance", ON_VALUES["base_compliance"])])
    np.testing.assert_array_equal(a.A, b.A)
    hp = TableModel(table, [("sensor_highpass", ON_VALUES["sensor_highpass"]),
                               ("base_compliance", ON_VALUES["base_compliance"])])
    base = TableModel(table, [("base_compliance", ON_VALUES["base_compliance"])])
    w = 2 * np.pi * 2.0
    factor = s ** 2 / (s ** 2 + 2 * 0.7 * w * s + w ** 2)
    np.testing.assert_allclose(hp.transmissibility(FREQS), base.transmissibility(FREQS) * factor,
                               rtol=1e-12)


# --------------------------------------------------------------------------- user effects
USER_EFFECT = '''
import numpy as np
from avis.physics.effects import Effect, ParameterSpec, Stage


class GainError(Effect):
    """Every actuator's force constant is off by the same relative error g."""

    id = "gain_error"
    title = "common error of the force constants"
    stage = Stage.DRIVE
    parameters = (ParameterSpec("g", "1", 0.0, (-0.5, 0.5), "relative gain error"),)

    def apply(self, system, table, values):
        return system.marked(self.id, actuator_gain=system.actuator_gain * (1 + values["g"]))
'''


def test_user_effect_loaded_by_path(tmp_path, table, nominal):
    path = tmp_path / "my_effects.py"
    path.write_text(USER_EFFECT, encoding="utf-8")
    eff = load_effect(f"{path}:GainError")
    assert isinstance(eff, Effect) and eff.id == "gain_error"
    model = TableModel(table, [(eff, {"g": 0.1})])
    for r in RESPONSES:
        h = 1.1 * nominal.frequency_response(FREQS, {"A1": 1}, r)
        np.testing.assert_allclose(model.frequency_response(FREQS, {"A1": 1}, r), h,
                                   rtol=1e-12, atol=1e-12 * np.max(np.abs(h)))
    via_spec = TableModel(table, [(f"{path}:GainError", {"g": 0.1})])
    np.testing.assert_array_equal(via_spec.A, model.A)
    with pytest.raises(EffectError, match="NoSuchClass"):
        load_effect(f"{path}:NoSuchClass")
    with pytest.raises(EffectError, match="no such file"):
        load_effect(f"{tmp_path / 'missing.py'}:GainError")


# --------------------------------------------------------------------------- plant FMU
H = 1e-3  # s, communication step
WINDOW = 1.0  # s: whole periods at integer frequencies
# effect -> (drive, FMU output, response, frequencies in Hz): the effect alone, at ON_VALUES
ONE_EFFECT_CASES = {
    "sensor_highpass": ({"A1": 1}, "disp_M1_z", Response("M1", "z"), (3.0, 10.0)),
    "actuator_lag": ({"A1": 1}, "disp_M1_z", Response("M1", "z"), (5.0, 40.0)),
    "time_delay": ({"A5": 1}, "disp_M1_x", Response("M1", "x"), (8.0, 30.0)),
    "cm_offset": ({"A1": 1}, "disp_M1_z", Response("M1", "z"), (7.0, 12.0)),
    "misalignment": ({"A5": 1}, "disp_M1_z", Response("M1", "z"), (8.0, 13.0)),
    "plate_mode": ({"A1": 1}, "acc_M1_z", Response("M1", "z", "acceleration"), (10.0, 60.0)),
    "reaction_mass": ({"A1": 1}, "acc1", Response("acc1", None, "acceleration"), (5.0, 20.0)),
    "mount_damping": ({"A5": 1}, "disp_M1_x", Response("M1", "x"), (7.0, 12.0)),
    "back_emf": ({"A1": 1}, "disp_M1_z", Response("M1", "z"), (6.0, 10.0)),
    "friction": ({"A5": 1}, "disp_M1_x", Response("M1", "x"), (5.0, 10.0)),
    "base_compliance": ({"A1": 1}, "disp_M1_z", Response("M1", "z"), (8.0, 25.0)),
}
# case -> (effects, drive, FMU output, response, frequencies in Hz)
FMU_CASES = {
    **{effect: ([(effect, ON_VALUES[effect])], *case) for effect, case in ONE_EFFECT_CASES.items()},
    "pair": ([("reaction_mass", ON_VALUES["reaction_mass"]), ("time_delay", ON_VALUES["time_delay"])],
             {"A1": 1}, "disp_M1_z", Response("M1", "z"), (6.0, 20.0)),
    # a lag per coil, two coils driven: tau_1 and tau_3 differ, A2's coil is unlagged
    "actuator_lag_each": ([("actuator_lag", {"coils": "each", **{f"tau_{k}": 1e-3 for k in range(1, 9)},
                                             "tau_1": 2e-3, "tau_2": 0.0, "tau_3": 5e-4})],
                          {"A1": 1, "A2": 1, "A3": 1}, "disp_M1_z", Response("M1", "z"), (5.0, 40.0)),
}
FRICTION_LEVEL = 1.0  # V rms of the dwell in the friction case


@pytest.fixture(scope="module")
def effect_fmus(tmp_path_factory):
    """One plant FMU per case, built lazily from a table file with [[effect]] entries."""
    from avis.build_scripts.build_plant import build_plant_fmu

    root = tmp_path_factory.mktemp("effect_fmus")
    built: dict[str, Path] = {}

    def get(case: str) -> Path:
        if case not in built:
            effects = FMU_CASES[case][0]
            table = effects_to_table(reference_table(), effects)
            path = root / f"{case}.toml"
            path.write_text(table_to_toml(table), encoding="utf-8")
            built[case] = build_plant_fmu(path, root / f"{case}.fmu")
        return built[case]
    return get


def _dwell(fmu: Path, drive, output: str, f: float, amplitude: float, settle: float,
           parameters=None) -> complex:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="dwell")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    if parameters:
        slave.setReal([vr[k] for k in parameters], list(parameters.values()))
    slave.exitInitializationMode()
    vrs = [vr[f"v_{a}"] for a in drive]
    weights = np.array(list(drive.values()), dtype=float) * amplitude
    out = [vr[output]]
    n_settle, n_window = round(settle / H), round(WINDOW / H)
    w = 2 * np.pi * f
    y = np.empty(n_window)
    for k in range(n_settle + n_window):
        slave.setReal(vrs, (weights * math.cos(w * k * H)).tolist())
        slave.doStep(k * H, H)
        if k >= n_settle:
            y[k - n_settle] = slave.getReal(out)[0]
    slave.terminate()
    slave.freeInstance()
    t = (np.arange(n_settle, n_settle + n_window) + 1) * H
    return complex(2.0 / n_window * np.sum(y * np.exp(-1j * w * t))) / amplitude


def _held(model: TableModel, drive, response, f: float, level=None, images: int = 20) -> complex:
    """The continuous response seen through the zero-order hold and sampling:
    sum_n H(j w_n) (1 - e^{-j w_n h}) / (j w_n h), w_n = w + 2 pi n / h (exact for a
    linear model; for friction only n = 0, the describing function).

    A direct feedthrough D (acceleration per volt) is taken out of the sum: the FMU
    reports it with the voltage held over the step just taken (the left limit at
    t_{k+1}, e^{-j w h} per unit), where the Fourier sum of the staircase would give
    the midpoint of the jump. (No case here has both a feedthrough and a delay.)
    """
    n = np.arange(-images, images + 1) if level is None else np.array([0])
    fn = f + n / H
    wn = 2 * np.pi * fn
    Z = (1 - np.exp(-1j * wn * H)) / (1j * wn * H)
    feedthrough = complex(model.response_row(response)[1][:model.n_actuators]
                          @ model.drive_vector(drive))
    h = model.frequency_response(fn, drive, response, level=level) - feedthrough
    return complex(np.sum(h * Z)) + feedthrough * np.exp(-2j * np.pi * f * H)


def _settle_time(model: TableModel) -> float:
    decay = -np.real(model.poles())
    decay = decay[decay > 1e-6]
    return float(min(8.0, max(2.0, 14.0 / decay.min())))


@pytest.mark.parametrize("case", sorted(FMU_CASES))
def test_plant_fmu_with_effect_matches_the_model(case, effect_fmus):
    effects, drive, output, response, freqs = FMU_CASES[case]
    model = TableModel(reference_table(), effects)
    fmu = effect_fmus(case)
    friction = case == "friction"
    level = FRICTION_LEVEL if friction else None
    settle = _settle_time(model)
    for f in freqs:
        measured = _dwell(fmu, drive, output, f, math.sqrt(2) * (level or 1.0), settle)
        expected = _held(model, drive, response, f, level)
        # Linear effects: exact discretisation, so only the start transient (< 1e-6
        # after the settle time) and rounding remain: 1e-4. Friction: the smoothed
        # Coulomb law in the time domain against the describing function: 10 %.
        tol = 0.10 if friction else 1e-4
        assert abs(measured / expected - 1) < tol, (case, f, measured, expected)


def test_plant_fmu_exposes_effect_parameters(effect_fmus):
    from fmpy import read_model_description

    md = read_model_description(str(effect_fmus("pair")))
    params = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    assert float(params["reaction_mass_m_a"].start) == 0.3
    assert params["reaction_mass_k_a"].unit == "N/m"
    assert params["time_delay_tau"].unit == "s"
    # Setting an effect parameter changes the model the FMU runs.
    model = TableModel(reference_table(), [("reaction_mass", dict(ON_VALUES["reaction_mass"],
                                                                     k_a=4000.0)),
                                              ("time_delay", ON_VALUES["time_delay"])])
    f = 10.0
    measured = _dwell(effect_fmus("pair"), {"A1": 1}, "disp_M1_z", f, 1.0, _settle_time(model),
                      parameters={"reaction_mass_k_a": 4000.0})
    expected = _held(model, {"A1": 1}, Response("M1", "z"), f)
    assert abs(measured / expected - 1) < 1e-4


def test_docstring_examples_run():
    import doctest

    import avis.physics.effects as package
    from avis.physics import model as model_module
    from avis.physics import stepper as stepper_module

    for module in (package, model_module, stepper_module):
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.failed == 0 and result.attempted > 0, module.__name__


def test_time_delay_of_exactly_one_step_is_the_nominal_response_one_step_later(tmp_path):
    """tau equal to the communication step: the switching instants t_k + tau fall on the
    step ends up to rounding (a former fmi2Fatal); the delayed output must be the
    nominal output shifted by one step, exactly."""
    from avis.build_scripts.build_plant import build_plant_fmu
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    def run(effects, name):
        path = tmp_path / f"{name}.toml"
        path.write_text(table_to_toml(effects_to_table(reference_table(), effects)), encoding="utf-8")
        fmu = build_plant_fmu(path, tmp_path / f"{name}.fmu")
        md = read_model_description(str(fmu))
        vr = {v.name: v.valueReference for v in md.modelVariables}
        s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
        rng = np.random.default_rng(4)
        y = []
        for k in range(300):
            s.setReal([vr["v_A1"]], [float(rng.normal())])
            s.doStep(k * H, H)
            y.append(s.getReal([vr["disp_M1_z"]])[0])
        s.terminate()
        s.freeInstance()
        return np.array(y)

    nominal = run([], "nominal_1step")
    delayed = run([("time_delay", {"tau": H})], "delay_1step")
    assert delayed[0] == 0.0
    np.testing.assert_allclose(delayed[1:], nominal[:-1], rtol=1e-9, atol=1e-12 * np.abs(nominal).max())
