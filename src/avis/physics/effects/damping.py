"""Effects on the energy losses: dashpots at the springs, back-EMF, Coulomb friction."""

from __future__ import annotations

import numpy as np

from ..rigid_body import damping_matrix, point_jacobian
from .base import Effect, OptionSpec, ParameterSpec, Stage, register_effect
from .structure import check_actuator_spec, selected_actuators
from .system import FrictionContact

__all__ = ["MountDamping", "BackEmf", "Friction", "spring_damping_matrix"]


def spring_damping_matrix(table, c_s: float, c_t: float, c_r: float) -> np.ndarray:
    """D = sum_i T_i^T diag(c_t/n, c_t/n, c_s) T_i + diag(0, .., c_r): dashpots placed
    like the springs (c_s each axially, c_t and c_r totals shared equally), the same
    layout as :func:`avis.physics.stiffness_matrix`."""
    susp = table.suspension
    n = len(susp.spring_positions)
    local = np.diag([c_t / n, c_t / n, c_s])
    D = np.zeros((6, 6))
    for pos in susp.spring_positions:
        T = point_jacobian(table.position(pos))
        D += T.T @ local @ T
    D[5, 5] += c_r
    return D


@register_effect
class MountDamping(Effect):
    """Damping at the springs instead of the diagonal damping matrix.

    The paper fits a diagonal damping matrix in the coordinates at the centre of mass,
    which damps each coordinate separately. Physical losses sit in the mounts: a
    dashpot beside each spring damps the relative motion there, which couples the
    coordinates exactly as the stiffness does (a rocking mode then gets damping
    c_s (L/2)^2 per spring, not an independent d4).

    Model change: the diagonal matrix is replaced (not added to) by
    D = sum_i T_i^T diag(c_t/n, c_t/n, c_s) T_i + diag(0, 0, 0, 0, 0, c_r), between the
    upper plate and the lower plate, with the plate's deformation if ``plate_mode`` is
    present. All three zero (the defaults) leaves the diagonal matrix in place.
    """

    id = "mount_damping"
    title = "dashpots at the springs instead of the diagonal damping matrix"
    explanation = __doc__
    stage = Stage.DAMPING
    parameters = (
        ParameterSpec("c_s", "N s/m", 0.0, (0.0, 1e4), "axial (z) dashpot at each spring",
                      typical=70.0),
        ParameterSpec("c_t", "N s/m", 0.0, (0.0, 1e4), "total transverse damping (x and y each), "
                      "shared equally by the springs", typical=280.0),
        ParameterSpec("c_r", "N m s/rad", 0.0, (0.0, 1e3), "total torsional damping about z",
                      typical=5.0),
    )

    def apply(self, system, table, values):
        susp = table.suspension
        n = len(susp.spring_positions)
        local = np.diag([values["c_t"] / n, values["c_t"] / n, values["c_s"]])
        Dd = damping_matrix(table)
        D, Dg, Dgg = system.D.copy(), system.D_ground.copy(), system.D_ground_self.copy()
        D[:6, :6] -= Dd
        Dg[:6] -= Dd
        Dgg -= Dd
        for pos in susp.spring_positions:
            r = table.position(pos)
            J, T = system.point_jacobian(r), point_jacobian(r)
            D += J.T @ local @ J
            Dg += J.T @ local @ T
            Dgg += T.T @ local @ T
        D[5, 5] += values["c_r"]
        Dg[5, 5] += values["c_r"]
        Dgg[5, 5] += values["c_r"]
        return system.marked(self.id, D=D, D_ground=Dg, D_ground_self=Dgg)


@register_effect
class BackEmf(Effect):
    """Velocity-dependent actuator force under voltage drive (back-EMF).

    A coil moving in the magnet's field induces kappa u' (u' the relative velocity of
    coil and magnet), so with voltage drive the current is (v - kappa u') / R and the
    force kappa I = e v - (kappa^2 / R) u', with e = kappa / R: each actuator is also a
    dashpot c_r = e_r^2 R along its axis. It adds damping that a current-driven
    actuator would not have, proportional to e_r^2.

    Model change: D += c_r a_r a_r^T for each actuator, a_r its axis at its point
    (relative to the lower plate, or to its reaction mass with ``reaction_mass``).
    """

    id = "back_emf"
    title = "back-EMF damping of voltage-driven actuators"
    explanation = __doc__
    stage = Stage.DAMPING
    parameters = (ParameterSpec("resistance", "V/A", 0.0, (0.05, 50.0),
                                "coil circuit resistance R (ohm = V/A): dashpot e_r^2 R per actuator "
                                "(0: none)", typical=4.0),)
    options = (OptionSpec("actuators", "all", "which actuators: all, vertical, horizontal "
                          "or names separated by commas"),)

    def check_table(self, table, values):
        return check_actuator_spec(table, values["actuators"])

    def apply(self, system, table, values):
        D, Dg, Dgg = system.D.copy(), system.D_ground.copy(), system.D_ground_self.copy()
        for i in selected_actuators(table, values["actuators"]):
            c = system.actuator_gain[i] ** 2 * values["resistance"]
            a = system.actuator_plate[:, i]
            g = -system.actuator_ground[:, i]  # the reaction side on the lower plate
            D += c * np.outer(a, a)
            Dg += c * np.outer(a, g)
            Dgg += c * np.outer(g, g)
        return system.marked(self.id, D=D, D_ground=Dg, D_ground_self=Dgg)


@register_effect
class Friction(Effect):
    """Coulomb friction at the vertical actuators' contacts (paper, section 2.2).

    The vertical actuators bear on the lower plate at the corners; when the upper plate
    moves horizontally (x, y, rotation about z, rocking that sweeps the contact point)
    their contacts slide and a force of constant magnitude F_c opposes the sliding
    velocity. Its effect is amplitude dependent: at small drive levels it adds much
    damping (or locks the contacts), at large levels the response approaches the
    nominal one. This is what tells it from a linear damping: tests repeated at
    several drive levels.

    Frequency domain: the describing function, an equivalent viscous damping per
    contact that dissipates the same power over a period, c_eq = 2 F_c mean|v| / |V|^2
    (= 4 F_c / (pi w X) for straight-line sliding of amplitude X), iterated to a fixed
    point at each frequency for the given drive level. Time domain (FMU): the force
    -F_c tanh(|v| / v_s) v / |v| with a small velocity scale v_s, integrated with
    sub-steps inside each communication step.
    """

    id = "friction"
    title = "Coulomb friction at the vertical actuators' contacts"
    explanation = __doc__
    stage = Stage.CONTACT
    amplitude_dependent = True
    parameters = (
        ParameterSpec("F_c", "N", 0.0, (0.0, 20.0), "Coulomb force at each contact (0: none)",
                      typical=0.5),
        ParameterSpec("v_s", "m/s", 1e-4, (1e-7, 1e-2), "velocity scale of the smoothed "
                      "Coulomb law in the FMU (not fitted)", fitted=False),
    )
    options = (OptionSpec("actuators", "vertical", "contacts at which actuators: vertical "
                          "(default), all, horizontal or names separated by commas"),)
    time_domain = ("smoothed Coulomb force F_c tanh(|v|/v_s), explicit sub-steps of the exact "
                   "step inside doStep (sub-step chosen for stability of the tanh slope)")

    def check_table(self, table, values):
        return check_actuator_spec(table, values["actuators"])

    def apply(self, system, table, values):
        plane = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        contacts = tuple(
            FrictionContact(table.actuators[i].name, table.position(table.actuators[i].position),
                            plane, values["F_c"], values["v_s"])
            for i in selected_actuators(table, values["actuators"]))
        return system.marked(self.id, friction=system.friction + contacts)
