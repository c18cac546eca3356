"""Physical effects a rigid-body model of the table leaves out, each from its physics.

Every effect is a frozen dataclass with SI fields; it acts on the truth model through
hooks (geometry, extra degrees of freedom, elements, drive and sensor filters, the
sensor's axis, nonlinear contacts). One line of physics per effect:

* SensorHighPass: the conditioner's high-pass on the external accelerometer,
  S(s) = s/(s + wc) (1st order) or s^2/(s^2 + wc s/Q + wc^2) (2nd, Q = 1/sqrt 2).
* ReactionMass: an actuator's coil mass m_a on k_a, d_a to the plate and k_c, d_c to
  the lower frame; the coil force e v acts between plate and mass.
* ActuatorLag: coil inductance, i = v / (R + s L): force e v / (1 + s / wc_r).
* TimeDelay: digital drive, force e v exp(-s tau).
* CentreOfMassOffset: G sits at delta from the geometric centre: every part's
  position in the true G frame is its nominal position - delta.
* Misalignment: the external accelerometer's axis is R n (R a rotation by theta
  about a unit axis), the same rotation for every test.
* CompliantBase: the lower frame is a rigid body (m_b, I_b) on four feet with 3-D
  stiffness and damping to the floor; springs, the diagonal damping and the actuators'
  reactions all act on it.
* PlateModes: elastic modes of the plate by modal superposition, shape phi(x, y),
  modal mass m <phi^2>, stiffness mu w^2, damping 2 zeta mu w.
* MountDamping: dashpots c_ix, c_iy, c_iz at each spring position (replacing the
  diagonal damping).
* BackEmf: a voltage-driven coil, F = e (v - k_b u'_line): a dashpot e k_b along the
  actuator line, between the plate and the actuator's other end.
* Friction: regularised 3-D Coulomb at the mounts and/or the actuator contacts,
  f = -F_c tanh(|v|/v_s) v/|v| (time domain only).
* HystereticMounts (no catalog effect): elastomer mounts with a loss factor,
  springs k (1 + i eta), with the viscous damping reduced to (1 - beta) D.
* HardeningMounts (no catalog effect): each mount's axial spring hardens,
  f = -ks dz - k3 dz^3 (time domain only).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .model import BaseBody, Contact, Hardening, PlateModeDof, ReactionMassDof
from .table import ACTUATORS

__all__ = [
    "Effect", "SensorHighPass", "ReactionMass", "ActuatorLag", "TimeDelay",
    "CentreOfMassOffset", "Misalignment", "CompliantBase", "PlateModes", "MountDamping",
    "BackEmf", "Friction", "HystereticMounts", "HardeningMounts",
]


class Effect:
    """Base: every hook is a no-op."""

    id = "none"
    time_domain = False     # True: only a time-domain simulation represents it

    def transform_geometry(self, geom):
        return geom

    def plate_modes(self) -> list[PlateModeDof]:
        return []

    def base_body(self, geom, p) -> BaseBody | None:
        return None

    def reaction_masses(self, geom, p) -> list[ReactionMassDof]:
        return []

    def suspension_loss_factor(self) -> float:
        return 0.0

    def viscous_damping_scale(self) -> float:
        return 1.0

    def add_elements(self, model, asm) -> None:
        pass

    def drive_filter(self, s: np.ndarray) -> np.ndarray:
        return np.ones((len(s), len(ACTUATORS)))

    def sensor_filter(self, s: np.ndarray) -> np.ndarray:
        return np.ones(len(s))

    def sensor_direction(self, n: np.ndarray) -> np.ndarray:
        return n

    def to_dict(self) -> dict:
        d = {k: _plain(v) for k, v in asdict(self).items()}
        return {"id": self.id, **d}


def _plain(v):
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, np.generic):
        return v.item()
    return v


@dataclass(frozen=True)
class SensorHighPass(Effect):
    f_c_hz: float
    order: int = 2
    id = "sensor_highpass"

    def sensor_filter(self, s):
        wc = 2 * np.pi * self.f_c_hz
        if self.order == 1:
            return s / (s + wc)
        if self.order == 2:
            return s**2 / (s**2 + np.sqrt(2) * wc * s + wc**2)
        raise ValueError(f"sensor high-pass order {self.order}: must be 1 or 2")


@dataclass(frozen=True)
class ReactionMass(Effect):
    """actuators: indices 0..7; m_a (kg); f_a_hz: sqrt((k_a + k_c)/m_a)/(2 pi);
    zeta_a: d_a + d_c = 2 zeta_a sqrt((k_a + k_c) m_a); contact_fraction k_c/(k_a + k_c)
    (0: an inertial actuator, the mass hangs on the plate only)."""

    actuators: tuple[int, ...]
    mass_kg: float
    f_a_hz: float
    zeta_a: float
    contact_fraction: float = 0.0
    id = "reaction_mass"

    def reaction_masses(self, geom, p):
        k_total = self.mass_kg * (2 * np.pi * self.f_a_hz) ** 2
        d_total = 2 * self.zeta_a * np.sqrt(k_total * self.mass_kg)
        cf = self.contact_fraction
        return [ReactionMassDof(r, self.mass_kg, (1 - cf) * k_total, (1 - cf) * d_total,
                                cf * k_total, cf * d_total) for r in self.actuators]


@dataclass(frozen=True)
class ActuatorLag(Effect):
    """f_c_hz: the L/R corner of each of the eight coils (Hz)."""

    f_c_hz: tuple[float, ...]
    id = "actuator_lag"

    def drive_filter(self, s):
        wc = 2 * np.pi * np.asarray(self.f_c_hz)
        return 1.0 / (1.0 + s[:, None] / wc[None, :])


@dataclass(frozen=True)
class TimeDelay(Effect):
    tau_s: float
    id = "time_delay"

    def drive_filter(self, s):
        return np.repeat(np.exp(-s * self.tau_s)[:, None], len(ACTUATORS), axis=1)


@dataclass(frozen=True)
class CentreOfMassOffset(Effect):
    """delta_m: where the true centre of mass lies relative to the geometric centre."""

    delta_m: tuple[float, float, float]
    id = "cm_offset"

    def transform_geometry(self, geom):
        return geom.shifted(np.asarray(self.delta_m))


def rotation(axis, angle_rad: float) -> np.ndarray:
    """Rodrigues' rotation matrix about a unit axis."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1 - np.cos(angle_rad)) * K @ K


@dataclass(frozen=True)
class Misalignment(Effect):
    """The external accelerometer's mounting is turned by tilt_deg about axis."""

    tilt_deg: float
    axis: tuple[float, float, float]
    id = "misalignment"

    def sensor_direction(self, n):
        return rotation(self.axis, np.radians(self.tilt_deg)) @ n


@dataclass(frozen=True)
class CompliantBase(BaseBody, Effect):
    """The lower frame as a rigid body on its feet (the fields of BaseBody: mass kg,
    principal inertia kg m^2 about its centre of mass, centre of mass and feet in m
    from the plate's geometric centre, per-foot stiffness and damping along x, y, z)."""

    id = "compliant_base"

    def base_body(self, geom, p):
        return self


@dataclass(frozen=True)
class PlateModes(Effect):
    """modes: (shape, free-plate frequency Hz, damping ratio) each."""

    modes: tuple[tuple[str, float, float], ...]
    id = "plate_modes"

    def plate_modes(self):
        return [PlateModeDof(s, f, z) for s, f, z in self.modes]


@dataclass(frozen=True)
class MountDamping(Effect):
    """c_ns_per_m: per spring S1..S4, dashpots along x, y, z (N s/m); they replace
    the diagonal damping matrix."""

    c_ns_per_m: tuple[tuple[float, float, float], ...]
    id = "mount_damping"

    def viscous_damping_scale(self):
        return 0.0

    def add_elements(self, model, asm):
        for c, coeffs in zip(model.geometry.springs, self.c_ns_per_m):
            asm.dashpot(model.plate_point(c), model.support_point(c), np.diag(coeffs))


@dataclass(frozen=True)
class BackEmf(Effect):
    """k_b: each coil's back-EMF constant (V s/m); with e = BL/R and k_b = BL the
    dashpot along the line is e k_b = (BL)^2 / R."""

    k_b: tuple[float, ...]
    id = "back_emf"

    def add_elements(self, model, asm):
        g, p = model.geometry, model.params
        for r in range(len(ACTUATORS)):
            n = g.actuator_directions[r]
            c = p[f"e{r + 1}"] * self.k_b[r]
            asm.dashpot(model.plate_point(g.actuator_points[r]),
                        model.actuator_other_end(r), c * np.outer(n, n))


def _plane_basis(n: np.ndarray) -> np.ndarray:
    """Two unit vectors orthogonal to n (rows)."""
    n = n / np.linalg.norm(n)
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return np.vstack([u, np.cross(n, u)])


@dataclass(frozen=True)
class Friction(Effect):
    """Coulomb friction, regularised. at_mounts: 3-D sliding at S1..S4 with force_n
    each; at_actuators: the actuators' point contacts with the lower frame slide in
    the plane normal to the actuator's line (the paper: the vertical actuators slide
    horizontally). v_s: regularisation velocity (m/s); the simulation raises it where
    its step would be unstable (see timedomain.py)."""

    mount_force_n: float
    actuator_force_n: float
    v_s: float = 2e-5
    id = "friction"
    time_domain = True

    def add_elements(self, model, asm):
        g = model.geometry
        if self.mount_force_n > 0:
            for i, c in enumerate(g.springs):
                J = model.plate_point(c) - model.support_point(c)
                asm.contacts.append(Contact(f"S{i + 1}", J, self.mount_force_n, self.v_s))
        if self.actuator_force_n > 0:
            for r in range(len(ACTUATORS)):
                n = g.actuator_directions[r]
                J = _plane_basis(n) @ (model.plate_point(g.actuator_points[r])
                                       - model.support_point(g.actuator_points[r]))
                asm.contacts.append(Contact(ACTUATORS[r], J, self.actuator_force_n, self.v_s))


@dataclass(frozen=True)
class HystereticMounts(Effect):
    """Loss factor eta of every suspension spring (translational and torsional);
    the viscous damping matrix scaled by 1 - beta."""

    eta: float
    beta: float
    id = "hysteretic_mounts"

    def suspension_loss_factor(self):
        return self.eta

    def viscous_damping_scale(self):
        return 1.0 - self.beta


@dataclass(frozen=True)
class HardeningMounts(Effect):
    """Axial cubic hardening of each spring: extra force -k3 dz^3 (k3 in N/m^3)."""

    k3: float
    id = "hardening_mounts"
    time_domain = True

    def add_elements(self, model, asm):
        for i, c in enumerate(model.geometry.springs):
            J = (model.plate_point(c) - model.support_point(c))[2:3]
            asm.hardening.append(Hardening(f"S{i + 1}", J, self.k3))
