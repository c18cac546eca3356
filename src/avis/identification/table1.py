"""The twelve actuator-drive tests of the paper's Table 1.

Each test drives actuators with voltage weights and reads the external
accelerometer at a measurement point along an axis, converted to displacement by
the signal conditioner: the FRF is X/V in m/V. ``informs`` lists the parameters the
paper identified from the test, ``group`` the tests the paper fitted together.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping

__all__ = ["DriveTest", "TABLE1_TESTS", "TABLE1_GROUPS", "PAPER_VALUES", "IDENTIFIED_PARAMETERS",
           "PAPER_TIES"]


@dataclass(frozen=True)
class DriveTest:
    """One actuator-drive test: drive weights by actuator, response point and axis."""

    id: str
    drive: Mapping[str, float]
    point: str
    direction: str
    informs: tuple[str, ...]
    group: str


def _t(i, drive, point, direction, informs, group):
    return DriveTest(str(i), MappingProxyType(dict(drive)), point, direction, tuple(informs), group)


_ROCK_X = {"A1": 1.0, "A2": 1.0, "A3": -1.0, "A4": -1.0}
_ROCK_Y = {"A1": 1.0, "A4": 1.0, "A2": -1.0, "A3": -1.0}

TABLE1_TESTS: tuple[DriveTest, ...] = (
    _t(1, {"A1": 1.0}, "M1", "z", ("e1", "ks", "d3"), "vertical"),
    _t(2, {"A2": 1.0}, "M1", "z", ("e2", "ks", "d3"), "vertical"),
    _t(3, {"A3": 1.0}, "M1", "z", ("e3", "ks", "d3"), "vertical"),
    _t(4, {"A4": 1.0}, "M1", "z", ("e4", "ks", "d3"), "vertical"),
    _t(5, _ROCK_X, "M3", "z", ("Ixx", "d4"), "rocking_x"),
    _t(6, _ROCK_Y, "M2", "z", ("Iyy", "d5"), "rocking_y"),
    _t(7, _ROCK_Y, "M1", "x", ("L6",), "centre_of_mass"),
    _t(8, {"A5": 1.0}, "M1", "x", ("e5", "kt", "d1"), "horizontal"),
    _t(9, {"A6": 1.0}, "M1", "x", ("e6", "kt", "d1"), "horizontal"),
    _t(10, {"A7": 1.0}, "M1", "x", ("e7", "kt", "d1"), "horizontal"),
    _t(11, {"A8": 1.0}, "M1", "x", ("e8", "kt", "d1"), "horizontal"),
    _t(12, {"A5": 1.0, "A7": 1.0}, "M3", "x", ("Izz", "kr", "d6"), "torsion"),
)

#: The paper's fitting groups in the order it identified them.
TABLE1_GROUPS: tuple[str, ...] = ("vertical", "rocking_x", "rocking_y", "centre_of_mass",
                                  "horizontal", "torsion")

#: The unknowns the paper identified (its Table 1), with its values (SI).
PAPER_VALUES: Mapping[str, float] = MappingProxyType({
    "e1": 6.59, "e2": 7.85, "e3": 7.07, "e4": 8.10, "ks": 11300.0, "d3": 275.0,
    "Ixx": 0.340, "d4": 6.74, "Iyy": 0.259, "d5": 3.48, "L6": 0.054,
    "e5": 7.50, "e6": 7.89, "e7": 6.65, "e8": 5.97, "kt": 37600.0, "d1": 279.0,
    "Izz": 0.500, "kr": 1590.0, "d6": 9.32,
})
IDENTIFIED_PARAMETERS: tuple[str, ...] = tuple(PAPER_VALUES)
#: Parameters the paper does not identify but ties to one it does: the y damping d2 is
#: assumed equal to the x damping d1 (its damping matrix is diagonal and only d1 is
#: identified, from the x tests 8-11).
PAPER_TIES: Mapping[str, str] = MappingProxyType({"d2": "d1"})
