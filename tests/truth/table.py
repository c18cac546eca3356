"""The nominal isolation table: Table 1 of the seed paper with the reference geometry.

Numbers are copied from shared/reference-table.md (itself from the paper's Table 1 and
section 3.1). The frame has its origin at the upper plate's centre of mass G, x along
L1, y along L2, z up; rigid-body coordinates w = [x, y, z, phi_x, phi_y, phi_z] (m, rad).
A body point r moves by u(r) = t + phi x r = t - [r]x phi, i.e. u = T(r) w with
T(r) = [I3, -[r]x].
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "NOMINAL",
    "UNKNOWNS",
    "ACTUATORS",
    "TABLE1_TESTS",
    "Geometry",
    "geometry",
    "point_map",
    "skew",
]

# Every scalar of the reference table, SI units.
NOMINAL: dict[str, float] = {
    "m": 19.3, "Ixx": 0.340, "Iyy": 0.259, "Izz": 0.500,
    "L1": 0.348, "L2": 0.300, "L3": 0.055, "L4": 0.095, "L5": 0.095, "L6": 0.054,
    "ks": 11300.0, "kt": 37600.0, "kr": 1590.0,
    "d1": 279.0, "d2": 279.0, "d3": 275.0, "d4": 6.74, "d5": 3.48, "d6": 9.32,
    "e1": 6.59, "e2": 7.85, "e3": 7.07, "e4": 8.10,
    "e5": 7.50, "e6": 7.89, "e7": 6.65, "e8": 5.97,
}

# The paper's identified unknowns (Table 1). d2 is not among them: the paper assumes
# d2 = d1. m and L1..L5 are "known" (section 3.1).
UNKNOWNS: tuple[str, ...] = (
    "e1", "e2", "e3", "e4", "e5", "e6", "e7", "e8",
    "ks", "kt", "kr", "d1", "d3", "d4", "d5", "d6", "Ixx", "Iyy", "Izz", "L6",
)

ACTUATORS: tuple[str, ...] = ("A1", "A2", "A3", "A4", "A5", "A6", "A7", "A8")

# Table 1 of the paper: (id, drive weights, measurement point, axis).
TABLE1_TESTS: tuple[tuple[str, dict[str, float], str, str], ...] = (
    ("1", {"A1": 1.0}, "M1", "z"),
    ("2", {"A2": 1.0}, "M1", "z"),
    ("3", {"A3": 1.0}, "M1", "z"),
    ("4", {"A4": 1.0}, "M1", "z"),
    ("5", {"A1": 1.0, "A2": 1.0, "A3": -1.0, "A4": -1.0}, "M3", "z"),
    ("6", {"A1": 1.0, "A4": 1.0, "A2": -1.0, "A3": -1.0}, "M2", "z"),
    ("7", {"A1": 1.0, "A4": 1.0, "A2": -1.0, "A3": -1.0}, "M1", "x"),
    ("8", {"A5": 1.0}, "M1", "x"),
    ("9", {"A6": 1.0}, "M1", "x"),
    ("10", {"A7": 1.0}, "M1", "x"),
    ("11", {"A8": 1.0}, "M1", "x"),
    ("12", {"A5": 1.0, "A7": 1.0}, "M3", "x"),
)

AXES = {"x": np.array([1.0, 0.0, 0.0]), "y": np.array([0.0, 1.0, 0.0]),
        "z": np.array([0.0, 0.0, 1.0])}


def skew(r: np.ndarray) -> np.ndarray:
    """[r]x, the matrix with [r]x a = r x a."""
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def point_map(r: np.ndarray) -> np.ndarray:
    """T(r), 3 x 6: displacement of body point r per rigid-body coordinate."""
    return np.hstack([np.eye(3), -skew(np.asarray(r, dtype=float))])


class Geometry:
    """Positions (m) and unit directions of the table's parts for given lengths.

    springs: 4 x 3 corner positions c_i; actuator_points / actuator_directions: 8 x 3;
    points: measurement points M1..M3.
    """

    def __init__(self, p: dict[str, float]):
        L1, L2, L3 = p["L1"], p["L2"], p["L3"]
        L4, L5, L6 = p["L4"], p["L5"], p["L6"]
        signs = [(1, 1), (-1, 1), (-1, -1), (1, -1)]
        self.springs = np.array([[sx * L1 / 2, sy * L2 / 2, -L3] for sx, sy in signs])
        self.actuator_points = np.vstack([
            self.springs,
            [[0.0, L4, -L6], [-L4, 0.0, -L6], [0.0, -L5, -L6], [L5, 0.0, -L6]],
        ])
        self.actuator_directions = np.array([
            [0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1],
            [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0],
        ], dtype=float)
        self.points = {
            "M1": np.array([L1 / 2, L2 / 2, -L6]),
            "M2": np.array([L1 / 2, 0.0, -L6]),
            "M3": np.array([0.0, L2 / 2, -L6]),
        }
        self.plate_size = (L1, L2)
        # Where the plate's geometric centre (the middle of the spring rectangle, at
        # the height of G) lies in this frame; the origin when G is where the
        # engineer believes it is.
        self.centre = np.zeros(3)

    def shifted(self, delta: np.ndarray) -> "Geometry":
        """The same parts seen from an origin moved by +delta (every position - delta)."""
        g = object.__new__(Geometry)
        g.springs = self.springs - delta
        g.actuator_points = self.actuator_points - delta
        g.actuator_directions = self.actuator_directions.copy()
        g.points = {k: v - delta for k, v in self.points.items()}
        g.plate_size = self.plate_size
        g.centre = self.centre - delta
        return g


def geometry(p: dict[str, float]) -> Geometry:
    """The geometry of a table with parameters p (only the lengths are read)."""
    return Geometry(p)
