"""The extended linear system that effects change: mechanical form plus signal blocks.

Mechanical part, over generalised coordinates q (the six rigid-body coordinates of
the upper plate first, then whatever effects add: a plate mode, reaction masses, the
lower plate's translations):

    M q'' + D q' + K q = K_g wb + D_g wb' + P diag(e) u,

where wb are the rigid-body coordinates of the lower plate (the base) and u the
effective actuator voltages. The base is either given (wb = wd, the FMU's base
inputs) or partly a body of the system: ``wb = S_q^T q + S_g wd``. The generalised
force the lower plate receives is

    F_b = K_g^T q + D_g^T q' - K_gg wb - D_gg wb' + R diag(e) u,

which is what :mod:`.base_compliance` needs to push a finite lower plate. Column r
of P is the generalised force on q per newton of actuator r (the plate side minus
its reaction body if that body is a coordinate), column r of R the generalised force
per newton on the lower plate (its reaction when the actuator bears on it).

Drive path: u = C_c z + D_c v, z' = A_c z + B_c v (``actuator_lag`` adds z), then a
pure delay of the voltages (``voltage_delay``, s), realised in the frequency domain as
e^{-s tau} and in the FMU as a delay line.

Sensors: ``output_filters`` (e.g. the accelerometer's high-pass) multiply a
response in the frequency domain and are realised as extra states per output in the
time domain; ``sensor_rotations`` tilt the direction a sensor reads.

Contacts: ``friction`` lists Coulomb contacts (nonlinear): a describing function in
the frequency domain, a smoothed Coulomb force in the FMU.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from ..rigid_body import (COORDINATE_UNITS, COORDINATES, damping_matrix, mass_matrix,
                          point_jacobian, stiffness_matrix)
from ..table import TableDescription

__all__ = ["ExtendedSystem", "OutputFilter", "FrictionContact", "FlexibleShape",
           "SensorRotation", "nominal_system"]


@dataclass(frozen=True)
class OutputFilter:
    """A SISO filter on measured responses: y_f = H(s) y.

    ``a, b, c, d`` realise H (z' = a z + b y, y_f = c z + d y); ``applies(response,
    table)`` says which responses the sensor chain filters. ``name`` prefixes the
    filter state names.
    """

    name: str
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: float
    applies: Callable[[object, TableDescription], bool]

    def factor(self, s: np.ndarray) -> np.ndarray:
        """H(s) for complex frequencies s (rad/s)."""
        s = np.asarray(s, dtype=complex)
        n = self.a.shape[0]
        if n == 0:
            return np.full(s.shape, self.d, dtype=complex)
        Z = s[:, None, None] * np.eye(n)[None] - self.a[None]
        x = np.linalg.solve(Z, np.broadcast_to(self.b.reshape(n, 1), (len(s), n, 1)))[..., 0]
        return x @ self.c + self.d


@dataclass(frozen=True)
class FrictionContact:
    """Coulomb friction at a point of the upper plate sliding on the lower plate.

    ``position`` (m) and ``directions`` (2 x 3, unit rows: the sliding plane) define
    the relative velocity v = H (u'(plate) - u'(base)) at the contact; the force on the
    plate is -F_c v/|v| (isotropic Coulomb), in the FMU smoothed as
    -F_c tanh(|v|/v_s) v/|v|.
    """

    name: str
    position: np.ndarray
    directions: np.ndarray
    force: float          # N, Coulomb force F_c
    velocity_scale: float  # m/s, smoothing v_s of the FMU's Coulomb law


@dataclass(frozen=True)
class FlexibleShape:
    """A coordinate of the upper plate's deformation: the displacement (m per unit of
    coordinate ``index``) of a body point r is ``shape(r)`` (a 3-vector)."""

    index: int
    shape: Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SensorRotation:
    """A sensor that reads along R n instead of n; ``applies(response, table)``."""

    name: str
    rotation: np.ndarray
    applies: Callable[[object, TableDescription], bool]


@dataclass(frozen=True)
class ExtendedSystem:
    """The model of a table with effects, before it is put into first-order form.

    Arrays are never changed in place: an effect returns a new system
    (``dataclasses.replace``) with new arrays. See the module docstring for the
    equations; shapes: nq coordinates, nv actuators, nz drive-path states.
    """

    table: TableDescription
    coordinates: tuple[str, ...]
    coordinate_units: tuple[str, ...]
    M: np.ndarray          # (nq, nq)
    D: np.ndarray          # (nq, nq)
    K: np.ndarray          # (nq, nq)
    K_ground: np.ndarray   # (nq, 6): force on q per unit base displacement
    D_ground: np.ndarray   # (nq, 6): force on q per unit base rate
    K_ground_self: np.ndarray  # (6, 6)
    D_ground_self: np.ndarray  # (6, 6)
    actuator_plate: np.ndarray   # (nq, nv): generalised force per newton
    actuator_ground: np.ndarray  # (6, nv): generalised force on the base per newton
    actuator_gain: np.ndarray    # (nv,): N/V
    drive_A: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    drive_B: np.ndarray | None = None    # (nz, nv)
    drive_C: np.ndarray | None = None    # (nv, nz)
    drive_D: np.ndarray | None = None    # (nv, nv)
    drive_states: tuple[str, ...] = ()
    voltage_delay: float = 0.0           # s
    base_from_coordinates: np.ndarray | None = None  # (nq, 6): S_q
    base_from_ground: np.ndarray = field(default_factory=lambda: np.eye(6))  # S_g
    flexible: tuple[FlexibleShape, ...] = ()
    output_filters: tuple[OutputFilter, ...] = ()
    sensor_rotations: tuple[SensorRotation, ...] = ()
    friction: tuple[FrictionContact, ...] = ()
    applied: tuple[str, ...] = ()        # ids of the effects applied, in order

    def __post_init__(self):
        nv = self.actuator_gain.shape[0]
        nz = self.drive_A.shape[0]
        nq = self.M.shape[0]
        if self.drive_B is None:
            object.__setattr__(self, "drive_B", np.zeros((nz, nv)))
        if self.drive_C is None:
            object.__setattr__(self, "drive_C", np.zeros((nv, nz)))
        if self.drive_D is None:
            object.__setattr__(self, "drive_D", np.eye(nv))
        if self.base_from_coordinates is None:
            object.__setattr__(self, "base_from_coordinates", np.zeros((nq, 6)))

    # -- sizes -----------------------------------------------------------------------------
    @property
    def n_coordinates(self) -> int:
        return self.M.shape[0]

    @property
    def n_actuators(self) -> int:
        return self.actuator_gain.shape[0]

    @property
    def n_drive_states(self) -> int:
        return self.drive_A.shape[0]

    @property
    def n_states(self) -> int:
        return 2 * self.n_coordinates + self.n_drive_states

    @property
    def state_names(self) -> list[str]:
        return (list(self.coordinates) + [f"{c}_dot" for c in self.coordinates]
                + list(self.drive_states))

    # -- kinematics ------------------------------------------------------------------------
    def point_jacobian(self, r: np.ndarray) -> np.ndarray:
        """(3, nq): displacement of the upper plate's body point r per coordinate
        (rigid body plus any plate deformation)."""
        J = np.zeros((3, self.n_coordinates))
        J[:, :6] = point_jacobian(r)
        for f in self.flexible:
            J[:, f.index] += f.shape(np.asarray(r, dtype=float))
        return J

    def base_point_jacobian(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Displacement of the lower plate at r: (3, nq) over q and (3, 6) over wd."""
        T = point_jacobian(r)
        return T @ self.base_from_coordinates.T, T @ self.base_from_ground

    # -- building blocks for effects -------------------------------------------------------
    def with_coordinates(self, names: Sequence[str], units: Sequence[str],
                         mass: np.ndarray) -> "ExtendedSystem":
        """A copy with coordinates appended (mass block ``mass``), every other matrix
        padded with zeros; couplings are then added by the caller."""
        k = len(names)
        nq = self.n_coordinates

        def pad_square(X, block=None):
            Y = np.zeros((nq + k, nq + k))
            Y[:nq, :nq] = X
            if block is not None:
                Y[nq:, nq:] = block
            return Y

        def pad_rows(X):
            return np.vstack([X, np.zeros((k, X.shape[1]))])

        return replace(self, coordinates=self.coordinates + tuple(names),
                       coordinate_units=self.coordinate_units + tuple(units),
                       M=pad_square(self.M, np.asarray(mass, float)), D=pad_square(self.D),
                       K=pad_square(self.K), K_ground=pad_rows(self.K_ground),
                       D_ground=pad_rows(self.D_ground),
                       actuator_plate=pad_rows(self.actuator_plate),
                       base_from_coordinates=pad_rows(self.base_from_coordinates))

    def marked(self, effect_id: str, **changes) -> "ExtendedSystem":
        return replace(self, applied=self.applied + (effect_id,), **changes)

    @property
    def is_nominal(self) -> bool:
        return not self.applied


#: nominal systems of the last tables seen, by id (with a weak reference to check that
#: the id still names that table): a fit builds many models of one table object
_NOMINAL: dict[int, tuple[weakref.ref, ExtendedSystem]] = {}


def nominal_system(table: TableDescription) -> ExtendedSystem:
    """The paper's rigid-body model (Eq. 3) as an :class:`ExtendedSystem` (the same
    object again for the same table object: systems are never changed in place)."""
    hit = _NOMINAL.get(id(table))
    if hit is not None and hit[0]() is table:
        return hit[1]
    system = _nominal_system(table)
    for value in vars(system).values():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)  # shared: an effect must copy, never change in place
    if len(_NOMINAL) >= 64:
        _NOMINAL.pop(next(iter(_NOMINAL)))
    _NOMINAL[id(table)] = (weakref.ref(table), system)
    return system


def _nominal_system(table: TableDescription) -> ExtendedSystem:
    M = mass_matrix(table)
    K = stiffness_matrix(table)
    D = damping_matrix(table)
    gains = np.array([a.e for a in table.actuators], dtype=float)
    # generalised force per newton of each actuator: T(p_r)^T n_r (E = P diag(e))
    P = np.column_stack([point_jacobian(table.position(a.position)).T
                         @ np.asarray(a.direction, float) for a in table.actuators])
    return ExtendedSystem(
        table=table, coordinates=tuple(COORDINATES), coordinate_units=tuple(COORDINATE_UNITS),
        M=M, D=D, K=K, K_ground=K.copy(), D_ground=D.copy(), K_ground_self=K.copy(),
        D_ground_self=D.copy(), actuator_plate=P, actuator_ground=-P.copy(),
        actuator_gain=gains)
