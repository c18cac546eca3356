"""Effects that add bodies or coordinates: the plate's first elastic mode, reaction masses."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..rigid_body import point_jacobian
from .base import ClaimQuantity, Effect, OptionSpec, ParameterSpec, Stage, register_effect
from .system import FlexibleShape

__all__ = ["PlateMode", "ReactionMass", "twist_shape", "twist_values", "plate_shape",
           "SHAPE_NODES", "selected_actuators", "check_actuator_spec"]


def _plate_spans(table) -> tuple[float, float]:
    springs = np.array([table.position(p) for p in table.suspension.spring_positions])
    return float(np.max(np.abs(springs[:, 0]))), float(np.max(np.abs(springs[:, 1])))


def twist_shape(table):
    """The twist shape u_z(r) = kappa r_x r_y of a uniform rectangular plate spanning the
    spring pattern (a x b), normalised to a modal mass of 1 kg: kappa = 12 / (a b
    sqrt(m / 1 kg)) per m^2 (the modal coordinate in m). Orthogonal to z, phi_x and phi_y for any
    mass distribution symmetric about the x and y axes."""
    a, b = _plate_spans(table)
    kappa = 12.0 / (4 * a * b * np.sqrt(table.inertia.m))

    def shape(r):
        return np.array([0.0, 0.0, kappa * r[0] * r[1]])
    return shape


#: The six nodes of a plate mode's shape, in units of the spring pattern's half-spans
#: (a, b): the four corners (the springs and the corner actuators of the reference
#: table, and M1 above corner pp) and the midpoints of the +x and +y edges (M2 and M3).
SHAPE_NODES = {"phi_pp": (1.0, 1.0), "phi_mp": (-1.0, 1.0), "phi_mm": (-1.0, -1.0),
               "phi_pm": (1.0, -1.0), "phi_x0": (1.0, 0.0), "phi_0y": (0.0, 1.0)}


def twist_values(table) -> dict[str, float]:
    """The node values of :func:`twist_shape` (a start, or an example)."""
    a, b = _plate_spans(table)
    shape = twist_shape(table)
    return {k: float(shape(np.array([x * a, y * b, 0.0]))[2]) for k, (x, y) in SHAPE_NODES.items()}


def plate_shape(table, values):
    """The mode shape through the six node values (m per m of the modal coordinate, the
    mode normalised to a modal mass of 1 kg): the quadratic w = p0 + p1 xi + p2 eta + p3 xi eta + p4 xi^2 + p5 eta^2
    (xi = x / a, eta = y / b) that takes them, and the Kirchhoff in-plane motion of a
    point at height z above the mid-plane (taken through G), u = -z grad w."""
    a, b = _plate_spans(table)
    pp, mp, mm, pm = (values[k] for k in ("phi_pp", "phi_mp", "phi_mm", "phi_pm"))
    p1 = (pp - mp - mm + pm) / 4
    p2 = (pp + mp - mm - pm) / 4
    p3 = (pp - mp + mm - pm) / 4
    corners = (pp + mp + mm + pm) / 4          # p0 + p4 + p5
    ex, ey = values["phi_x0"] - p1, values["phi_0y"] - p2   # p0 + p4, p0 + p5
    p0 = ex + ey - corners
    p4, p5 = ex - p0, ey - p0

    def shape(r):
        xi, eta, z = r[0] / a, r[1] / b, r[2]
        w = p0 + p1 * xi + p2 * eta + p3 * xi * eta + p4 * xi * xi + p5 * eta * eta
        dw_dx = (p1 + p3 * eta + 2 * p4 * xi) / a
        dw_dy = (p2 + p3 * xi + 2 * p5 * eta) / b
        return np.array([-z * dw_dx, -z * dw_dy, w])
    return shape


@register_effect
class PlateMode(Effect):
    """An elastic mode of the upper plate, of any shape, inside or above the band.

    The paper's plate is rigid. A real plate has elastic modes: for a free rectangular
    plate the first ones are the twist (opposite corners up, the other two down) and
    the bendings about x and about y. The actuators drive a mode through its shape at
    their points, the springs couple it to the rigid body, the sensors see it through
    its shape at theirs. Inside the band it is an extra resonance and antiresonance;
    above the band its quasi-static share (shape^2 / w_p^2) bends the responses near the
    top of the band.

    Shape: its values at six nodes of the spring pattern (a x b half-spans), the four
    corners ``phi_pp`` (+a, +b), ``phi_mp``, ``phi_mm``, ``phi_pm`` and the edge
    midpoints ``phi_x0`` (+a, 0) and ``phi_0y`` (0, +b) -- for the reference table the
    corner actuators and springs, M1 (above corner pp), M2 and M3 -- fitted from the
    data, not assumed. Between the nodes the shape is the quadratic through them (a
    twist is xi eta, a bending about x is a function of eta^2), and a point at height z
    above the mid-plane (taken through G) moves in-plane by -z grad w (Kirchhoff plate).
    Units: the displacement (m) per metre of the modal coordinate, the mode normalised
    to a modal mass of 1 kg (a value phi at a point means an effective mass 1 kg/phi^2
    there; the twist of this uniform plate has 0.68 at the corners). The modal
    coordinate has mass 1 kg, stiffness (2 pi f_p)^2 kg and damping 2 zeta_p 2 pi f_p kg; ``f_p`` is the free plate's
    frequency (the suspension stiffens it slightly). A second mode is a second entry.
    """

    id = "plate_mode"
    title = "an elastic mode of the upper plate (shape fitted)"
    stage = Stage.FLEXIBLE
    parameters = (
        # 20 Hz is a floor: a rigid plate is a mode far above the band, not at 0 Hz
        ParameterSpec("f_p", "Hz", 0.0, (20.0, 3000.0), "free-plate frequency of the mode "
                      "(0: rigid plate)", typical=150.0, floor=True),
        ParameterSpec("zeta_p", "1", 0.02, (0.001, 0.3), "modal damping ratio", typical=0.02,
                      dissipative=True),
        *(ParameterSpec(name, "1", 0.0, (-4.0, 4.0),
                        f"mode shape at the node ({x:+g} a, {y:+g} b)", typical=0.3)
          for name, (x, y) in SHAPE_NODES.items()),
    )
    claim_groups = (tuple(SHAPE_NODES),)

    def is_off(self, values):
        return values["f_p"] == 0.0 or not any(values[k] for k in SHAPE_NODES)

    def implausible(self, values, table):
        # An effective mass 1 kg / phi^2 below 2 % of the plate's at a node is no plate mode
        # of this plate (a loose part, a sensor's own resonance).
        limit = 1.0 / np.sqrt(0.02 * table.inertia.m)
        big = [k for k in SHAPE_NODES if abs(values[k]) > limit]
        return ([f"mode shape {', '.join(big)} above {limit:.2g} (1 kg modal mass): an effective mass "
                 "below 2 % of the plate's"] if big else [])

    def apply(self, system, table, values):
        w = 2 * np.pi * values["f_p"]
        shape = plate_shape(table, values)
        k = sum(1 for c in system.coordinates if c.startswith("plate_mode"))
        s = system.with_coordinates([f"plate_mode_{k + 1}"], ["m"], np.array([[1.0]]))
        m = s.n_coordinates - 1
        s = replace(s, flexible=s.flexible + (FlexibleShape(m, shape),))
        K, D, Kg = s.K.copy(), s.D.copy(), s.K_ground.copy()
        K[m, m] += w * w
        D[m, m] += 2 * values["zeta_p"] * w
        susp = table.suspension
        n = len(susp.spring_positions)
        local = np.diag([susp.kt / n, susp.kt / n, susp.ks])
        for pos in susp.spring_positions:
            r = table.position(pos)
            J = s.point_jacobian(r)
            J0 = J.copy()
            J0[:, m] = 0.0
            K += J.T @ local @ J - J0.T @ local @ J0
            Kg += (J - J0).T @ local @ point_jacobian(r)
        P = s.actuator_plate.copy()
        for i, a in enumerate(table.actuators):
            P[m, i] = np.asarray(a.direction, float) @ shape(table.position(a.position))
        return s.marked(self.id, K=K, D=D, K_ground=Kg, actuator_plate=P)


def selected_actuators(table, spec: str) -> list[int]:
    """Indices of the actuators named by ``spec``: ``all``, ``vertical`` (direction
    along z), ``horizontal`` or comma-separated names."""
    if spec == "all":
        return list(range(len(table.actuators)))
    if spec in ("vertical", "horizontal"):
        vertical = [abs(a.direction[2]) > 0.9 for a in table.actuators]
        return [i for i, v in enumerate(vertical) if v == (spec == "vertical")]
    names = [n.strip() for n in spec.split(",")]
    return [table.actuator_names.index(n) for n in names]


def check_actuator_spec(table, spec: str):
    if spec in ("all", "vertical", "horizontal"):
        return []
    unknown = [n.strip() for n in spec.split(",") if n.strip() not in table.actuator_names]
    if unknown:
        return [("actuators", f"unknown actuator(s) {', '.join(unknown)} (known: "
                 f"{', '.join(table.actuator_names)}, or all, vertical, horizontal)")]
    return []


def actuator_resonance_hz(values) -> float:
    """A reaction mass's own resonance on its springs, sqrt((k_a + k_c) / m_a) / 2 pi."""
    return float(np.sqrt((values["k_a"] + values["k_c"]) / values["m_a"]) / (2 * np.pi))


@register_effect
class ReactionMass(Effect):
    """The full actuator of the paper's Fig. 2: a reaction mass on a spring and damper.

    The coil-wrapped reaction mass m_a moves along the actuator axis, held to the
    plate by k_a and d_a and, in a contact-type actuator whose housing stands on the
    lower plate, to the lower plate by k_c and d_c; the electromagnetic force e v acts
    between plate and mass.
    The paper drops the mass because its motion is constrained. If it is not, the
    force reaching the plate is e v m_a s^2 / (m_a s^2 + d_a s + k_a): it rolls off
    below the actuator's own resonance sqrt(k_a / m_a), and the plate carries m_a as a
    moving mass. Limits: k_a = d_a = 0 gives the nominal force on the plate (the mass
    floats); a very stiff k_a locks the mass to the plate, adding m_a along the axis at
    the actuator point, and the actuator then pushes only itself (no net force).

    With k_c the mass also carries part of the plate's weight path: below the
    actuator resonance the plate sees k_a k_c / (k_a + k_c) more stiffness along the
    actuator's line at its point, and the force reaching it is shared with the lower
    plate.

    Model change: one coordinate per actuator (absolute displacement of its reaction
    mass along n_r, two states); the actuator's reaction moves from the lower plate to
    the mass (so ``back_emf`` then acts on the relative velocity plate - mass); k_c and
    d_c tie the mass to the lower plate's point along n_r (a finite lower plate, with
    ``base_compliance``, then takes their force).
    """

    id = "reaction_mass"
    title = "actuator reaction mass on a spring and damper (paper Fig. 2)"
    stage = Stage.STRUCTURE
    parameters = (
        # 5 g is a floor: a massless reaction on k_a shunts the actuator's force (not off)
        ParameterSpec("m_a", "kg", 0.0, (0.005, 5.0), "reaction mass of each actuator (0: none)",
                      typical=0.3, floor=True),
        ParameterSpec("k_a", "N/m", 0.0, (0.0, 1e10), "stiffness between plate and reaction mass",
                      typical=2000.0),
        ParameterSpec("d_a", "N s/m", 0.0, (0.0, 1e4), "damping between plate and reaction mass",
                      typical=5.0, dissipative=True),
        ParameterSpec("k_c", "N/m", 0.0, (0.0, 1e10), "stiffness between reaction mass and "
                      "lower plate (contact-type actuator; 0: none)", typical=1000.0),
        ParameterSpec("d_c", "N s/m", 0.0, (0.0, 1e4), "damping between reaction mass and "
                      "lower plate", typical=2.0, dissipative=True),
    )
    # Present when a spring holds the mass (to the plate or to the lower plate): the
    # actuator's own resonance sqrt((k_a + k_c) / m_a) away from zero, its off value (no
    # spring: the mass floats and the plate takes the nominal force). A mass on a dashpot
    # alone high-passes every drive at first order, which these tests cannot tell from a
    # first-order sensor high-pass. The resonance, not the mass and the spring apart: a
    # light inertial mass (0.1 kg at 1.8 Hz on a 19 kg plate) adds too little mass for
    # the data to fix m_a, while the force's roll-off fixes the resonance to 0.1 %.
    claim_groups = (ClaimQuantity("f_a", "Hz", ("m_a", "k_a", "k_c"), actuator_resonance_hz),)
    options = (OptionSpec("actuators", "all", "which actuators: all, vertical, horizontal "
                          "or names separated by commas"),)

    def is_off(self, values):
        return values["m_a"] == 0.0

    def check_table(self, table, values):
        return check_actuator_spec(table, values["actuators"])

    def apply(self, system, table, values):
        idx = selected_actuators(table, values["actuators"])
        m_a, k_a, d_a = values["m_a"], values["k_a"], values["d_a"]
        k_c, d_c = values["k_c"], values["d_c"]
        names = [f"reaction_{table.actuator_names[i]}" for i in idx]
        s = system.with_coordinates(names, ["m"] * len(idx), m_a * np.eye(len(idx)))
        K, D = s.K.copy(), s.D.copy()
        Kg, Dg = s.K_ground.copy(), s.D_ground.copy()
        Kgg, Dgg = s.K_ground_self.copy(), s.D_ground_self.copy()
        P, R = s.actuator_plate.copy(), s.actuator_ground.copy()
        nq0 = system.n_coordinates
        for j, i in enumerate(idx):
            link = P[:, i].copy()        # plate side: n_r . u(p_r) per coordinate
            link[nq0 + j] = -1.0         # minus the reaction mass
            K += k_a * np.outer(link, link)
            D += d_a * np.outer(link, link)
            g = -R[:, i]                 # the lower plate's point along n_r (6,)
            mass = nq0 + j
            K[mass, mass] += k_c
            D[mass, mass] += d_c
            Kg[mass] += k_c * g
            Dg[mass] += d_c * g
            Kgg += k_c * np.outer(g, g)
            Dgg += d_c * np.outer(g, g)
            P[:, i] = link               # force e v on the plate, -e v on the mass
            R[:, i] = 0.0                # the lower plate no longer takes the reaction
        return s.marked(self.id, K=K, D=D, K_ground=Kg, D_ground=Dg, K_ground_self=Kgg,
                        D_ground_self=Dgg, actuator_plate=P, actuator_ground=R)
