"""Effects that add bodies or coordinates: the plate's first elastic mode, reaction masses."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..rigid_body import point_jacobian
from .base import Effect, OptionSpec, ParameterSpec, Stage, register_effect
from .system import FlexibleShape

__all__ = ["PlateMode", "ReactionMass", "twist_shape", "selected_actuators", "check_actuator_spec"]


def twist_shape(table):
    """The twist shape u_z(r) = kappa r_x r_y of a uniform rectangular plate spanning the
    spring pattern (a x b), mass-normalised: kappa = 12 / (a b sqrt(m)), so the modal
    mass is 1 (coordinate unit: m sqrt(kg)). Orthogonal to z, phi_x and phi_y for any
    mass distribution symmetric about the x and y axes."""
    springs = np.array([table.position(p) for p in table.suspension.spring_positions])
    a = 2 * float(np.max(np.abs(springs[:, 0])))
    b = 2 * float(np.max(np.abs(springs[:, 1])))
    kappa = 12.0 / (a * b * np.sqrt(table.inertia.m))

    def shape(r):
        return np.array([0.0, 0.0, kappa * r[0] * r[1]])
    return shape


@register_effect
class PlateMode(Effect):
    """First elastic mode of the upper plate.

    The paper's plate is rigid. A real plate has elastic modes; the first one of a
    free rectangular plate is its twist (opposite corners up, the other two down),
    which the vertical actuators at the corners drive and a sensor at a corner (M1)
    sees, while sensors on the axes (M2, M3) sit on its nodal lines. Above the six
    suspension modes it appears as an extra resonance and antiresonance.

    Shape assumption: u_z = kappa x y over the plate (uniform rectangle spanning the
    spring pattern, mass-normalised; see :func:`twist_shape`); no in-plane motion. The
    modal coordinate has unit mass, stiffness (2 pi f_p)^2 and damping 2 zeta_p 2 pi f_p;
    the springs and actuators couple to it through the shape at their points, so
    ``f_p`` is the free plate's frequency (the suspension stiffens it slightly).
    """

    id = "plate_mode"
    title = "first elastic (twist) mode of the upper plate"
    explanation = __doc__
    stage = Stage.FLEXIBLE
    parameters = (
        ParameterSpec("f_p", "Hz", 0.0, (20.0, 2000.0), "free-plate frequency of the twist "
                      "mode (0: rigid plate)", typical=150.0),
        ParameterSpec("zeta_p", "1", 0.02, (0.001, 0.2), "modal damping ratio", typical=0.02),
    )

    def is_off(self, values):
        return values["f_p"] == 0.0

    def apply(self, system, table, values):
        w = 2 * np.pi * values["f_p"]
        shape = twist_shape(table)
        s = system.with_coordinates(["plate_twist"], ["m kg^0.5"], np.array([[1.0]]))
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


@register_effect
class ReactionMass(Effect):
    """The full actuator of the paper's Fig. 2: a reaction mass on a spring and damper.

    The coil-wrapped reaction mass m_a moves along the actuator axis, held to the
    plate by k_a and d_a; the electromagnetic force e v acts between plate and mass.
    The paper drops the mass because its motion is constrained. If it is not, the
    force reaching the plate is e v m_a s^2 / (m_a s^2 + d_a s + k_a): it rolls off
    below the actuator's own resonance sqrt(k_a / m_a), and the plate carries m_a as a
    moving mass. Limits: k_a = d_a = 0 gives the nominal force on the plate (the mass
    floats); a very stiff k_a locks the mass to the plate, adding m_a along the axis at
    the actuator point, and the actuator then pushes only itself (no net force).

    Model change: one coordinate per actuator (absolute displacement of its reaction
    mass along n_r, two states); the actuator's reaction moves from the lower plate to
    the mass (so ``back_emf`` then acts on the relative velocity plate - mass).
    """

    id = "reaction_mass"
    title = "actuator reaction mass on a spring and damper (paper Fig. 2)"
    explanation = __doc__
    stage = Stage.STRUCTURE
    parameters = (
        ParameterSpec("m_a", "kg", 0.0, (0.005, 5.0), "reaction mass of each actuator (0: none)",
                      typical=0.3),
        ParameterSpec("k_a", "N/m", 0.0, (0.0, 1e10), "stiffness between plate and reaction mass",
                      typical=2000.0),
        ParameterSpec("d_a", "N s/m", 0.0, (0.0, 1e4), "damping between plate and reaction mass",
                      typical=5.0),
    )
    options = (OptionSpec("actuators", "all", "which actuators: all, vertical, horizontal "
                          "or names separated by commas"),)

    def is_off(self, values):
        return values["m_a"] == 0.0

    def check_table(self, table, values):
        return check_actuator_spec(table, values["actuators"])

    def apply(self, system, table, values):
        idx = selected_actuators(table, values["actuators"])
        m_a, k_a, d_a = values["m_a"], values["k_a"], values["d_a"]
        names = [f"reaction_{table.actuator_names[i]}" for i in idx]
        s = system.with_coordinates(names, ["m"] * len(idx), m_a * np.eye(len(idx)))
        K, D = s.K.copy(), s.D.copy()
        P, R = s.actuator_plate.copy(), s.actuator_ground.copy()
        nq0 = system.n_coordinates
        for j, i in enumerate(idx):
            link = P[:, i].copy()        # plate side: n_r . u(p_r) per coordinate
            link[nq0 + j] = -1.0         # minus the reaction mass
            K += k_a * np.outer(link, link)
            D += d_a * np.outer(link, link)
            P[:, i] = link               # force e v on the plate, -e v on the mass
            R[:, i] = 0.0                # the lower plate no longer takes the reaction
        return s.marked(self.id, K=K, D=D, actuator_plate=P, actuator_ground=R)
