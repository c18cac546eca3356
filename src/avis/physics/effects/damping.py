"""Effects on the energy losses: dashpots at the springs, back-EMF, Coulomb friction."""

from __future__ import annotations

import numpy as np

from ..rigid_body import damping_matrix, point_jacobian
from .base import Effect, OptionSpec, ParameterSpec, Stage, register_effect
from .structure import check_actuator_spec, selected_actuators
from .system import FrictionContact

__all__ = ["MountDamping", "BackEmf", "Friction", "spring_damping_matrix",
           "mount_parameter_names"]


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


#: Mount dashpot parameters: c_x1, c_y1, c_z1, ..., c_z4 for the table's springs in order.
MOUNT_AXES = ("x", "y", "z")
MAX_MOUNTS = 4


def mount_parameter_names() -> tuple[str, ...]:
    return tuple(f"c_{axis}{i + 1}" for i in range(MAX_MOUNTS) for axis in MOUNT_AXES)


@register_effect
class MountDamping(Effect):
    """Damping at the mounts instead of the diagonal damping matrix.

    The paper fits a diagonal damping matrix in the coordinates at the centre of mass,
    which damps each coordinate separately. Physical losses sit in the mounts (an
    elastomer, an air spring's orifice, a dashpot beside each spring): a dashpot at a
    mount damps the relative motion of the plate and the lower plate there, in each
    direction, and acts through the mount's position, so it couples the coordinates as
    the stiffness does (a rocking mode then gets damping c_z (L/2)^2 per mount, and a
    horizontal dashpot below G couples x with rocking), instead of an independent d4.

    Model change: the diagonal matrix is replaced (not added to) by
    D = sum_i T_i^T diag(c_xi, c_yi, c_zi) T_i, one 3-D dashpot per mount (spring) i, its
    three coefficients fitted separately (12 for four mounts), between the upper plate
    and the lower plate, with the plate's deformation if ``plate_mode`` is present.
    All zero (the defaults) leaves the diagonal matrix in place.
    """

    id = "mount_damping"
    adds_damping = True
    title = "3-D dashpots at the mounts instead of the diagonal damping matrix"
    stage = Stage.DAMPING
    parameters = tuple(
        ParameterSpec(name, "N s/m", 0.0, (0.0, 1e4),
                      f"dashpot along {name[2]} at mount {name[3]} (spring {name[3]} in file order)",
                      typical=70.0)
        for name in mount_parameter_names())

    def check_table(self, table, values):
        n = len(table.suspension.spring_positions)
        if n > MAX_MOUNTS:
            return [("mount_damping", f"the table has {n} springs; mount_damping models at "
                                      f"most {MAX_MOUNTS} mounts")]
        unused = [k for k in mount_parameter_names()[3 * n:] if values[k]]
        return [(k, f"the table has only {n} springs") for k in unused]

    def fitted_parameters(self, options=None):
        return self.parameters

    def apply(self, system, table, values):
        susp = table.suspension
        Dd = damping_matrix(table)
        D, Dg, Dgg = system.D.copy(), system.D_ground.copy(), system.D_ground_self.copy()
        D[:6, :6] -= Dd
        Dg[:6] -= Dd
        Dgg -= Dd
        for i, pos in enumerate(susp.spring_positions):
            local = np.diag([values[f"c_{axis}{i + 1}"] for axis in MOUNT_AXES])
            r = table.position(pos)
            J, T = system.point_jacobian(r), point_jacobian(r)
            D += J.T @ local @ J
            Dg += J.T @ local @ T
            Dgg += T.T @ local @ T
        return system.marked(self.id, D=D, D_ground=Dg, D_ground_self=Dgg)


@register_effect
class BackEmf(Effect):
    """Velocity-dependent actuator force under voltage drive (back-EMF).

    A coil of transduction constant kappa (B l: N/A, equal to its back-EMF constant in
    V s/m) moving in the magnet's field induces kappa u' (u' the relative velocity of
    coil and magnet along the line), so under voltage drive through the coil circuit's
    resistance R the current is (v - kappa u') / R and the force kappa I = e v - e kappa
    u', with e = kappa / R: each actuator is also a dashpot c_r = e_r kappa along its
    line, between the plate and the actuator's other end. Actuators of one type share
    kappa; their force constants e_r differ by their circuits' resistance, so the
    dashpots scale with e_r. A current-driven actuator has none of it.

    Model change: D += c_r a_r a_r^T for each selected actuator, a_r its line at its
    point (relative to the lower plate, or to its reaction mass with ``reaction_mass``).
    """

    id = "back_emf"
    adds_damping = True
    title = "back-EMF damping of voltage-driven actuators"
    stage = Stage.DAMPING
    parameters = (ParameterSpec("kappa", "V s/m", 0.0, (0.01, 100.0),
                                "back-EMF constant of each coil (= its force per ampere, N/A): "
                                "dashpot e_r kappa along actuator r (0: none)", typical=4.0),)
    options = (OptionSpec("actuators", "all", "which actuators: all, vertical, horizontal "
                          "or names separated by commas"),)

    def check_table(self, table, values):
        return check_actuator_spec(table, values["actuators"])

    def apply(self, system, table, values):
        D, Dg, Dgg = system.D.copy(), system.D_ground.copy(), system.D_ground_self.copy()
        for i in selected_actuators(table, values["actuators"]):
            c = system.actuator_gain[i] * values["kappa"]
            a = system.actuator_plate[:, i]
            g = -system.actuator_ground[:, i]  # the reaction side on the lower plate
            D += c * np.outer(a, a)
            Dg += c * np.outer(a, g)
            Dgg += c * np.outer(g, g)
        return system.marked(self.id, D=D, D_ground=Dg, D_ground_self=Dgg)


def _normal_plane(n: np.ndarray) -> np.ndarray:
    """Two unit rows spanning the plane normal to n."""
    n = np.asarray(n, dtype=float) / np.linalg.norm(n)
    helper = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1)
    return np.array([e1, np.cross(n, e1)])


@register_effect
class Friction(Effect):
    """Coulomb friction at the mounts and at the actuators' contacts (paper, section 2.2).

    Where the upper plate touches the lower one through something that can slide -- a
    mount's guide or seat, an actuator's coil in its gap or its push rod on the lower
    plate -- a force of constant magnitude opposes the sliding velocity: F_m at each
    mount, in any direction of its 3-D relative velocity, and F_c at each selected
    actuator's contact, sliding across the actuator's line (the plane normal to it).
    Its effect is amplitude dependent: at small drive levels it adds much damping (or
    locks the contacts), at large levels the response approaches the nominal one. This
    is what tells it from a linear damping: tests repeated at several drive levels.

    Frequency domain: for a sine drive the describing function, an equivalent viscous
    damping per contact that dissipates the same power over a period, c_eq = 2 F mean|v|
    / |V|^2, iterated to a fixed point at each frequency; for a random drive (what a
    spectrum analyser's H1 sees) the equivalent linearisation c = F E|v| / E|v|^2 over
    the Gaussian sliding velocity, one value per contact. Time domain (FMU): the force
    -F tanh(|v| / v_s) v / |v| with a small velocity scale v_s, integrated with sub-steps
    inside each communication step.
    """

    id = "friction"
    adds_damping = True
    title = "Coulomb friction at the mounts and the actuators' contacts"
    stage = Stage.CONTACT
    amplitude_dependent = True
    parameters = (
        ParameterSpec("F_c", "N", 0.0, (0.0, 20.0), "Coulomb force at each selected actuator's "
                      "contact, sliding across its line (0: none)", typical=0.2),
        ParameterSpec("F_m", "N", 0.0, (0.0, 20.0), "Coulomb force at each mount, sliding "
                      "in 3-D (0: none)", typical=0.2),
        ParameterSpec("v_s", "m/s", 1e-4, (1e-7, 1e-2), "velocity scale of the smoothed "
                      "Coulomb law in the FMU (not fitted)", fitted=False),
    )
    options = (OptionSpec("actuators", "all", "actuator contacts with F_c: all (default), "
                          "vertical, horizontal or names separated by commas"),)
    claim_groups = (("F_c", "F_m"),)
    time_domain = ("smoothed Coulomb force F tanh(|v|/v_s), explicit sub-steps of the exact "
                   "step inside doStep (sub-step chosen for stability of the tanh slope)")

    def check_table(self, table, values):
        return check_actuator_spec(table, values["actuators"])

    def apply(self, system, table, values):
        contacts = []
        if values["F_c"]:
            for i in selected_actuators(table, values["actuators"]):
                a = table.actuators[i]
                contacts.append(FrictionContact(a.name, table.position(a.position),
                                                _normal_plane(a.direction), values["F_c"],
                                                values["v_s"]))
        if values["F_m"]:
            names = table.suspension.spring_names
            for name, pos in zip(names, table.suspension.spring_positions):
                contacts.append(FrictionContact(f"mount_{name}", table.position(pos), np.eye(3),
                                                values["F_m"], values["v_s"]))
        return system.marked(self.id, friction=system.friction + tuple(contacts))
