"""The truth model: the isolation table assembled from its parts, with effects.

Generalised coordinates q: the upper plate's rigid-body coordinates w (6, about the
true centre of mass), then any elastic plate modes (modal amplitudes, m), the lower
frame's rigid-body coordinates (6, when the base is compliant) and the reaction masses
of actuators (absolute displacement along the actuator line, m). Six more columns,
g, are the floor's prescribed rigid-body motion; they only appear as forcing.

Every part is an element between two body points: a point's displacement is a 3 x N
map of z = [q; g] (N = n + 6). A spring of 3 x 3 stiffness k between points P1 and P2
adds (P1 - P2)^T k (P1 - P2) to the full stiffness, likewise dashpots; an actuator of
constant e along n between the plate point P and its other end Q adds the column
e (n^T (P - Q))^T to the input matrix. The equation of motion is

    M q'' + C q' + (K + i L) q = B G(s) v - (C_qg s + K_qg + i L_qg) g

with L the hysteretic (loss-factor) part, G(s) the drive filters (delay, coil lag),
and the external sensor reading S(s) n_s^T P(point) q (S the conditioner's high-pass,
n_s the sensor's true axis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .table import ACTUATORS, AXES, Geometry, NOMINAL, point_map

__all__ = ["TruthModel", "Assembly", "Contact", "Hardening", "PlateModeDof", "BaseBody",
           "ReactionMassDof"]


@dataclass(frozen=True)
class PlateModeDof:
    """An elastic mode of the upper plate: normal displacement shape phi(xi, eta) on
    the normalised plate (xi = 2 x / L1, eta = 2 y / L2, corners at +-1), free-plate
    natural frequency f_hz, modal damping ratio zeta."""

    shape: str
    f_hz: float
    zeta: float


@dataclass(frozen=True)
class BaseBody:
    """The lower frame as a rigid body: mass (kg), principal inertia about its centre
    of mass (kg m^2), centre of mass and foot positions relative to the plate's
    geometric centre (m), and per-foot stiffness / damping (N/m, N s/m) along x, y, z."""

    mass: float
    inertia: tuple[float, float, float]
    cm: tuple[float, float, float]
    feet: tuple[tuple[float, float, float], ...]
    foot_stiffness: tuple[float, float, float]
    foot_damping: tuple[float, float, float]


@dataclass(frozen=True)
class ReactionMassDof:
    """An actuator's moving mass (kg) on its own spring / dashpot to the plate
    (k_a N/m, d_a N s/m) and on its contact to the lower frame (k_c, d_c); the coil
    force acts between the plate and this mass."""

    actuator: int
    mass: float
    k_a: float
    d_a: float
    k_c: float
    d_c: float


@dataclass(frozen=True)
class Contact:
    """A regularised Coulomb contact: relative displacement map J (k x N, k = 2 or 3
    sliding directions), friction force F_c (N), regularisation velocity v_s (m/s):
    f = -F_c tanh(|v| / v_s) v / |v|."""

    name: str
    J: np.ndarray
    force_n: float
    v_s: float


@dataclass(frozen=True)
class Hardening:
    """A cubic hardening spring on relative displacement J (1 x N): f = -k3 (J z)^3."""

    name: str
    J: np.ndarray
    k3: float


def plate_shape(shape: str, xi: float, eta: float) -> tuple[float, float, float]:
    """phi and its derivatives d phi/d xi, d phi/d eta for the three shapes.

    twist: phi = xi eta; bending about y (the plate curves along x): (3 xi^2 - 1)/2;
    bending about x (curves along y): (3 eta^2 - 1)/2. Each is orthogonal, for a
    uniform plate, to the rigid-body motions (1, xi, eta) and to the other two shapes.
    """
    if shape == "twist":
        return xi * eta, eta, xi
    if shape == "bending_about_y":
        return (3 * xi**2 - 1) / 2, 3 * xi, 0.0
    if shape == "bending_about_x":
        return (3 * eta**2 - 1) / 2, 0.0, 3 * eta
    raise ValueError(f"plate mode shape {shape!r}: not twist, bending_about_x or bending_about_y")


# Mean of phi^2 over the plate: the modal mass is m <phi^2>.
PLATE_SHAPE_MEAN_SQUARE = {"twist": 1.0 / 9.0, "bending_about_y": 0.2, "bending_about_x": 0.2}


class Assembly:
    """Matrices of the linear model over z = [q; g], filled by elements."""

    def __init__(self, labels: list[str]):
        self.labels = labels
        self.n = len(labels)
        self.N = self.n + 6
        N = self.N
        self.M = np.zeros((self.n, self.n))
        self.C = np.zeros((N, N))
        self.K = np.zeros((N, N))
        self.L = np.zeros((N, N))
        self.B = np.zeros((N, len(ACTUATORS)))
        self.contacts: list[Contact] = []
        self.hardening: list[Hardening] = []

    def index(self, label: str) -> int:
        return self.labels.index(label)

    def spring(self, P1: np.ndarray, P2: np.ndarray, k: np.ndarray, loss: float = 0.0) -> None:
        """A 3-D spring (stiffness k, 3 x 3) between points P1, P2 (3 x N maps)."""
        D = P1 - P2
        kk = D.T @ k @ D
        self.K += kk
        self.L += loss * kk

    def dashpot(self, P1: np.ndarray, P2: np.ndarray, c: np.ndarray) -> None:
        """A 3-D dashpot (3 x 3) between points P1, P2."""
        D = P1 - P2
        self.C += D.T @ c @ D


class TruthModel:
    """The table with parameters p (flat names as in table.NOMINAL) and effects.

    Parameters
    ----------
    params : the table's true parameters (every key of NOMINAL).
    effects : effect objects (see effects.py), applied in order.
    """

    def __init__(self, params: dict[str, float] | None = None, effects=()):
        self.params = dict(NOMINAL if params is None else params)
        missing = sorted(set(NOMINAL) - set(self.params))
        if missing:
            raise ValueError(f"truth table parameters missing: {', '.join(missing)}")
        self.effects = tuple(effects)
        p = self.params
        geom = Geometry(p)
        for e in self.effects:
            geom = e.transform_geometry(geom)
        self.geometry = geom

        modes: list[PlateModeDof] = []
        base: BaseBody | None = None
        masses: list[ReactionMassDof] = []
        for e in self.effects:
            modes += e.plate_modes()
            b = e.base_body(geom, p)
            if b is not None:
                if base is not None:
                    raise ValueError("two effects each define a compliant base")
                base = b
            masses += e.reaction_masses(geom, p)
        self.modes, self.base, self.reaction_mass_dofs = modes, base, masses

        labels = ["x", "y", "z", "phi_x", "phi_y", "phi_z"]
        labels += [f"mode_{i}_{m.shape}" for i, m in enumerate(modes)]
        if base is not None:
            labels += ["base_x", "base_y", "base_z", "base_phi_x", "base_phi_y", "base_phi_z"]
        labels += [f"reaction_mass_{ACTUATORS[r.actuator]}" for r in masses]
        asm = self.assembly = Assembly(labels)
        self._assemble(asm, geom, p)
        for e in self.effects:
            e.add_elements(self, asm)

    # ---- point maps (3 x N) -------------------------------------------------------
    def plate_point(self, r: np.ndarray) -> np.ndarray:
        """Displacement of the upper plate's material point at r (rigid + elastic)."""
        asm, g = self.assembly, self.geometry
        P = np.zeros((3, asm.N))
        P[:, 0:6] = point_map(r)
        L1, L2 = g.plate_size
        rel = np.asarray(r, dtype=float) - g.centre
        xi, eta = 2 * rel[0] / L1, 2 * rel[1] / L2
        for i, mode in enumerate(self.modes):
            phi, dxi, deta = plate_shape(mode.shape, xi, eta)
            # Kirchhoff plate: a point at height z below the mid-plane moves in-plane
            # by -z times the slope of the mid-surface.
            P[:, 6 + i] = [-rel[2] * dxi * 2 / L1, -rel[2] * deta * 2 / L2, phi]
        return P

    def ground_point(self, r: np.ndarray) -> np.ndarray:
        P = np.zeros((3, self.assembly.N))
        P[:, self.assembly.n:] = point_map(r)
        return P

    def support_point(self, r: np.ndarray) -> np.ndarray:
        """Displacement of the lower frame at r: the compliant base's, else the floor's."""
        if self.base is None:
            return self.ground_point(r)
        P = np.zeros((3, self.assembly.N))
        i0 = self.assembly.index("base_x")
        P[:, i0:i0 + 6] = point_map(r)
        return P

    def plate_rigid(self) -> np.ndarray:
        R = np.zeros((6, self.assembly.N))
        R[:, 0:6] = np.eye(6)
        return R

    def support_rigid(self) -> np.ndarray:
        R = np.zeros((6, self.assembly.N))
        i0 = self.assembly.index("base_x") if self.base is not None else self.assembly.n
        R[:, i0:i0 + 6] = np.eye(6)
        return R

    def actuator_other_end(self, r: int) -> np.ndarray:
        """Where actuator r's reaction goes: its reaction mass, else the lower frame."""
        for k, ra in enumerate(self.reaction_mass_dofs):
            if ra.actuator == r:
                P = np.zeros((3, self.assembly.N))
                P[:, self.assembly.index(f"reaction_mass_{ACTUATORS[r]}")] = \
                    self.geometry.actuator_directions[r]
                return P
        return self.support_point(self.geometry.actuator_points[r])

    # ---- assembly -------------------------------------------------------------------
    def _assemble(self, asm: Assembly, geom: Geometry, p: dict[str, float]) -> None:
        asm.M[0:6, 0:6] = np.diag([p["m"], p["m"], p["m"], p["Ixx"], p["Iyy"], p["Izz"]])
        L1, L2 = geom.plate_size
        for i, mode in enumerate(self.modes):
            mu = p["m"] * PLATE_SHAPE_MEAN_SQUARE[mode.shape]
            w = 2 * np.pi * mode.f_hz
            asm.M[6 + i, 6 + i] = mu
            asm.K[6 + i, 6 + i] += mu * w**2
            asm.C[6 + i, 6 + i] += 2 * mode.zeta * mu * w

        loss_t = max((e.suspension_loss_factor() for e in self.effects), default=0.0)
        viscous_scale = min((e.viscous_damping_scale() for e in self.effects), default=1.0)

        # Suspension: each spring kt/4 in x and y, ks in z; kr about z in total.
        k_spring = np.diag([p["kt"] / 4, p["kt"] / 4, p["ks"]])
        for c in geom.springs:
            asm.spring(self.plate_point(c), self.support_point(c), k_spring, loss_t)
        rel = self.plate_rigid() - self.support_rigid()
        torsion = np.outer(rel[5], rel[5]) * p["kr"]
        asm.K += torsion
        asm.L += loss_t * torsion
        # The paper's diagonal damping, on the relative rigid-body coordinates.
        D = np.diag([p[f"d{i}"] for i in range(1, 7)]) * viscous_scale
        asm.C += rel.T @ D @ rel

        if self.base is not None:
            b = self.base
            i0 = asm.index("base_x")
            cm = geom.centre + np.asarray(b.cm)
            T = point_map(cm)
            Mb = b.mass * T.T @ T
            Mb[3:, 3:] += np.diag(b.inertia)
            asm.M[i0:i0 + 6, i0:i0 + 6] = Mb
            for f in b.feet:
                foot = geom.centre + np.asarray(f)
                Pb, Pg = self.support_point(foot), self.ground_point(foot)
                asm.spring(Pb, Pg, np.diag(b.foot_stiffness))
                asm.dashpot(Pb, Pg, np.diag(b.foot_damping))

        for ra in self.reaction_mass_dofs:
            j = asm.index(f"reaction_mass_{ACTUATORS[ra.actuator]}")
            asm.M[j, j] = ra.mass
            n = geom.actuator_directions[ra.actuator]
            pr = geom.actuator_points[ra.actuator]
            nn = np.outer(n, n)
            P_mass = self.actuator_other_end(ra.actuator)
            asm.spring(self.plate_point(pr), P_mass, ra.k_a * nn)
            asm.dashpot(self.plate_point(pr), P_mass, ra.d_a * nn)
            asm.spring(P_mass, self.support_point(pr), ra.k_c * nn)
            asm.dashpot(P_mass, self.support_point(pr), ra.d_c * nn)

        for r in range(len(ACTUATORS)):
            n = geom.actuator_directions[r]
            pr = geom.actuator_points[r]
            line = n @ (self.plate_point(pr) - self.actuator_other_end(r))
            asm.B[:, r] = p[f"e{r + 1}"] * line

    # ---- responses ------------------------------------------------------------------
    def sensor_vector(self, point: str | np.ndarray, direction: str | np.ndarray,
                      external: bool = True) -> np.ndarray:
        """Row c (N) with reading = c z: displacement at a point along a direction.

        point: M1..M3, accN (the built-in accelerometer at actuator N, along its own
        axis) or a position; the external accelerometer's axis is turned by the
        effects (misalignment) when external is True.
        """
        g = self.geometry
        if isinstance(point, str) and point.startswith("acc"):
            r = int(point[3:]) - 1
            return g.actuator_directions[r] @ self.plate_point(g.actuator_points[r])
        r = g.points[point] if isinstance(point, str) else np.asarray(point, dtype=float)
        n = AXES[direction] if isinstance(direction, str) else np.asarray(direction, dtype=float)
        if external:
            for e in self.effects:
                n = e.sensor_direction(n)
        return n @ self.plate_point(r)

    def drive_filter(self, s: np.ndarray) -> np.ndarray:
        """G(s), len(s) x 8: what reaches each coil's force per volt relative to e."""
        G = np.ones((len(s), len(ACTUATORS)), dtype=complex)
        for e in self.effects:
            G *= e.drive_filter(s)
        return G

    def sensor_filter(self, s: np.ndarray) -> np.ndarray:
        S = np.ones(len(s), dtype=complex)
        for e in self.effects:
            S *= e.sensor_filter(s)
        return S

    def dynamic_stiffness(self, f_hz: np.ndarray) -> np.ndarray:
        """Z(f) = K + i L - w^2 M + i w C over q, shape len(f) x n x n."""
        a, n = self.assembly, self.assembly.n
        w = 2 * np.pi * np.asarray(f_hz, dtype=float)
        return (a.K[:n, :n] + 1j * a.L[:n, :n])[None] - w[:, None, None] ** 2 * a.M[None] \
            + 1j * w[:, None, None] * a.C[:n, :n][None]

    def frequency_response(self, f_hz, drive: dict[str, float], point, direction,
                           quantity: str = "displacement") -> np.ndarray:
        """Reading of the external sensor (or a built-in one) per volt of the drive
        pattern: m/V (displacement), m/s/V or m/s^2/V."""
        f = np.asarray(f_hz, dtype=float)
        s = 2j * np.pi * f
        a, n = self.assembly, self.assembly.n
        w = np.array([drive.get(name, 0.0) for name in ACTUATORS])
        rhs = (a.B[:n] @ (self.drive_filter(s) * w).T).T          # len(f) x n
        q = np.linalg.solve(self.dynamic_stiffness(f), rhs[..., None])[..., 0]
        external = not (isinstance(point, str) and point.startswith("acc"))
        c = self.sensor_vector(point, direction, external)[:n]
        H = q @ c
        if external:
            H = H * self.sensor_filter(s)
        return H * _quantity_factor(s, quantity)

    def ground_response(self, f_hz, point, direction, ground_axis: int) -> np.ndarray:
        """Reading per metre (or radian) of floor motion along rigid coordinate
        ground_axis (0..5): the transmissibility to the sensor."""
        f = np.asarray(f_hz, dtype=float)
        s = 2j * np.pi * f
        a, n = self.assembly, self.assembly.n
        col = n + ground_axis
        rhs = -(a.K[:n, col] + 1j * a.L[:n, col])[None] - s[:, None] * a.C[:n, col][None]
        q = np.linalg.solve(self.dynamic_stiffness(f), rhs[..., None])[..., 0]
        c = self.sensor_vector(point, direction)[:n]
        return (q @ c) * self.sensor_filter(s)

    def undamped_modes_hz(self) -> np.ndarray:
        """Undamped natural frequencies (Hz) of the model with the floor held."""
        from scipy.linalg import eigh

        n = self.assembly.n
        lam = eigh(self.assembly.K[:n, :n], self.assembly.M, eigvals_only=True)
        return np.sqrt(np.clip(lam, 0, None)) / (2 * np.pi)


def _quantity_factor(s: np.ndarray, quantity: str) -> np.ndarray:
    k = {"displacement": 0, "velocity": 1, "acceleration": 2}.get(quantity)
    if k is None:
        raise ValueError(f"quantity {quantity!r}: not displacement, velocity or acceleration")
    return s**k
