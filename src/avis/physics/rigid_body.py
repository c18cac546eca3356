"""Rigid-body matrices of the seed paper's Eq. 3: M w'' + D w' + K w = D wd' + K wd + E v.

Coordinates w = [x, y, z, phi_x, phi_y, phi_z] of the upper plate at its centre of
mass G (small angles); wd are the same coordinates of the lower plate (the base).
The displacement of a body point r is u(r) = [x, y, z] + phi x r = T(r) w.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the table module imports this one for its stiffness check
    from .table import TableDescription

__all__ = [
    "COORDINATES",
    "COORDINATE_UNITS",
    "point_jacobian",
    "mass_matrix",
    "stiffness_matrix",
    "damping_matrix",
    "actuator_matrix",
]

COORDINATES = ("x", "y", "z", "phi_x", "phi_y", "phi_z")
COORDINATE_UNITS = ("m", "m", "m", "rad", "rad", "rad")


def point_jacobian(r: np.ndarray) -> np.ndarray:
    """The 3 x 6 matrix T(r) with u(r) = T(r) w for a body point at r (m)."""
    rx, ry, rz = (float(c) for c in r)
    # phi x r = [phi_y rz - phi_z ry, phi_z rx - phi_x rz, phi_x ry - phi_y rx]
    return np.array([
        [1.0, 0.0, 0.0, 0.0, rz, -ry],
        [0.0, 1.0, 0.0, -rz, 0.0, rx],
        [0.0, 0.0, 1.0, ry, -rx, 0.0],
    ])


def mass_matrix(table: TableDescription) -> np.ndarray:
    """M = diag(m, m, m, Ixx, Iyy, Izz) (kg, kg m^2)."""
    i = table.inertia
    return np.diag([i.m, i.m, i.m, i.Ixx, i.Iyy, i.Izz])


def stiffness_matrix(table: TableDescription) -> np.ndarray:
    """K = sum_i T_i^T diag(kt/n, kt/n, ks) T_i + diag(0, 0, 0, 0, 0, kr).

    Each of the n springs carries ks axially and an equal share of the total
    transverse (kt) and torsional (kr) stiffness.
    """
    s = table.suspension
    n = len(s.spring_positions)
    K = np.zeros((6, 6))
    local = np.diag([s.kt / n, s.kt / n, s.ks])
    for pos in s.spring_positions:
        T = point_jacobian(table.position(pos))
        K += T.T @ local @ T
    K[5, 5] += s.kr
    return K


def damping_matrix(table: TableDescription) -> np.ndarray:
    """D = diag(d1 .. d6) (N s/m for translations, N m s/rad for rotations)."""
    return np.diag(np.asarray(table.damping, dtype=float))


def actuator_matrix(table: TableDescription) -> np.ndarray:
    """E (6 x n_actuators, N/V and N m/V): column r is e_r T(p_r)^T n_r."""
    cols = [a.e * point_jacobian(table.position(a.position)).T @ np.asarray(a.direction, float)
            for a in table.actuators]
    return np.column_stack(cols)
