"""Effects on the table's geometry: centre of mass off centre, a tilted actuator or sensor."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .base import Effect, OptionSpec, ParameterSpec, Stage, register_effect
from .system import SensorRotation, nominal_system

__all__ = ["CmOffset", "Misalignment", "tilt_rotation", "shifted_table"]


def shifted_table(table, offset):
    """A copy of ``table`` with every position (springs, actuators, accelerometers,
    measurement points) moved by ``offset`` (m), written as numbers."""
    d = np.asarray(offset, dtype=float)

    def move(pos):
        return tuple(float(v) for v in table.position(pos) + d)

    susp = replace(table.suspension,
                   spring_positions=tuple(move(p) for p in table.suspension.spring_positions))
    return replace(table, suspension=susp,
                   actuators=tuple(replace(a, position=move(a.position)) for a in table.actuators),
                   accelerometers=tuple(replace(s, position=move(s.position))
                                        for s in table.accelerometers),
                   points=tuple(replace(p, position=move(p.position)) for p in table.points))


@register_effect
class CmOffset(Effect):
    """Centre of mass of the upper plate away from where the table description puts it.

    The reference geometry puts the centre of mass G at the centre of the spring
    pattern, at the heights L3 and L6 above the springs and the measurement points. A
    load, an asymmetric plate or a heavier underside moves G by (dx, dy, dz): the
    coordinates are still taken at G, so every point of the table (springs,
    actuators, sensors, measurement points) sits at its nominal position minus
    (dx, dy, dz). The modes couple (z with rocking, x with rocking through the
    height), and drives that were pure now excite several modes. The moments of
    inertia about G are kept.

    Sign: dx > 0 means G lies at +x of the described centre, so the points move by
    -dx. Responses at explicit coordinates are taken as given in the G frame (not
    moved). With L6 fitted (it is one of the paper's unknowns) dz is seen only through
    the springs' and vertical actuators' height relative to the measurement points.
    """

    id = "cm_offset"
    title = "centre of mass off centre (x, y, z)"
    stage = Stage.TABLE
    parameters = (
        *(ParameterSpec(f"d{axis}", "m", 0.0, (-0.05, 0.05), f"offset of G along {axis}{note}",
                        typical=0.005) for axis, note in (("x", ""), ("y", ""), ("z", " (up)"))),
    )
    claim_groups = (("dx", "dy", "dz"),)

    def implausible(self, values, table):
        # G cannot lie outside the spring pattern's footprint: the table would tip.
        springs = np.array([table.position(p) for p in table.suspension.spring_positions])
        half = np.max(np.abs(springs[:, :2]), axis=0)
        out = []
        for k, name in enumerate(("dx", "dy")):
            if abs(values[name]) > half[k]:
                out.append(f"{name} = {values[name]:.3g} m puts G outside the springs "
                           f"(half-span {half[k]:.3g} m)")
        return out

    def apply(self, system, table, values):
        # Table stage: only other table-stage effects can precede, and their changes
        # live in the table or in sensor rotations, which carry over.
        moved = shifted_table(table, (-values["dx"], -values["dy"], -values["dz"]))
        return replace(nominal_system(moved), applied=system.applied,
                       sensor_rotations=system.sensor_rotations).marked(self.id)


def tilt_rotation(n: np.ndarray, tilt_a: float, tilt_b: float) -> np.ndarray:
    """Rotation that tilts the unit vector n by small angles about two axes normal to
    it: e_a = z x n / |z x n| (x when n is vertical) and e_b = n x e_a; R = R_a R_b
    (Rodrigues)."""
    n = np.asarray(n, dtype=float)
    ea = np.cross([0.0, 0.0, 1.0], n)
    if np.linalg.norm(ea) < 1e-9:
        ea = np.array([1.0, 0.0, 0.0])
    ea /= np.linalg.norm(ea)
    eb = np.cross(n, ea)

    def rot(axis, angle):
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k

    return rot(ea, tilt_a) @ rot(eb, tilt_b)


@register_effect
class Misalignment(Effect):
    """One actuator or one sensor tilted by small angles.

    An actuator mounted out of square pushes partly across its nominal axis, so a
    vertical drive also excites horizontal and rocking motion (and a horizontal one
    some z); a tilted accelerometer reads a mix of axes: cross-axis response appears
    where the nominal model predicts none.

    Parameters: ``target`` (option) names an actuator (its force direction tilts), a
    built-in accelerometer (the direction it reads tilts) or ``external`` (the
    external accelerometer: every response at a measurement point reads along the
    tilted direction; its mount turns rigidly by tilt_a about x, tilt_b about y and
    tilt_c about z, whatever axis it reads, so an x reading picks up y through tilt_c
    and z through tilt_b). For a named part ``tilt_a`` rotates its direction about
    e_a = z x n (x for a vertical n), ``tilt_b`` about e_b = n x e_a (a turn about n
    itself changes nothing, so tilt_c is not used).
    """

    id = "misalignment"
    title = "an actuator or sensor tilted"
    stage = Stage.TABLE
    parameters = (
        ParameterSpec("tilt_a", "rad", 0.0, (-0.2, 0.2), "tilt about e_a = z x n", typical=0.02),
        ParameterSpec("tilt_b", "rad", 0.0, (-0.2, 0.2), "tilt about e_b = n x e_a", typical=0.02),
        ParameterSpec("tilt_c", "rad", 0.0, (-0.2, 0.2), "turn of the external sensor's mount "
                      "about z (target external only)", typical=0.02),
    )
    claim_groups = (("tilt_a", "tilt_b", "tilt_c"),)

    def fitted_parameters(self, options=None):
        if (options or {}).get("target", "A1") == "external":
            return self.parameters
        return self.parameters[:2]
    options = (OptionSpec("target", "A1", "actuator name, built-in accelerometer name or "
                          "'external'"),)

    def check_table(self, table, values):
        t = values["target"]
        if t != "external" and values["tilt_c"] != 0.0:
            return [("tilt_c", "only the external sensor's mount turns about z (a turn of "
                               f"{t} about its own direction changes nothing)")]
        if t == "external" or t in table.actuator_names or t in table.accelerometer_names:
            return []
        return [("target", f"{t!r} is no actuator, accelerometer or 'external' (actuators: "
                 f"{', '.join(table.actuator_names)}; accelerometers: "
                 f"{', '.join(table.accelerometer_names)})")]

    def apply(self, system, table, values):
        target = values["target"]
        if target in table.actuator_names:
            acts = []
            for a in table.actuators:
                if a.name == target:
                    R = tilt_rotation(a.direction, values["tilt_a"], values["tilt_b"])
                    a = replace(a, direction=tuple(float(c) for c in R @ np.asarray(a.direction)))
                acts.append(a)
            new_table = replace(table, actuators=tuple(acts))
            rebuilt = nominal_system(new_table)
            return replace(rebuilt, applied=system.applied,
                           sensor_rotations=system.sensor_rotations).marked(self.id)
        if target == "external":
            # one rigid tilt of the sensor mount: about x (tilt_a) and y (tilt_b)
            n_ref = np.array([0.0, 0.0, 1.0])

            def applies(response, tbl):
                return not (isinstance(response.point, str) and response.point in tbl.accelerometer_names)
        else:
            sensor = {s.name: s for s in table.accelerometers}[target]
            n_ref = np.asarray(sensor.direction, dtype=float)

            def applies(response, tbl, name=target):
                return response.point == name
        R = tilt_rotation(n_ref, values["tilt_a"], values["tilt_b"])
        if target == "external" and values["tilt_c"]:
            c, s = np.cos(values["tilt_c"]), np.sin(values["tilt_c"])
            R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
        rot = SensorRotation(f"tilt_{target}", R, applies)
        return system.marked(self.id, sensor_rotations=system.sensor_rotations + (rot,))
