"""The plant FMU's variables, whatever builds it: names, causalities, units and, for each
output, what it reads (see :mod:`.plant_interface` for the model behind them).

Variables, in value-reference order: inputs (one voltage per actuator, the six base
coordinates, their rates), outputs (built-in accelerometers, displacement and
acceleration along x, y, z at each measurement point, the rigid-body coordinates),
parameters (the table's flat parameters, then each effect's ``<effect>_<param>``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .effects.entries import effect_parameter_names, table_effects
from .responses import Response
from .rigid_body import COORDINATE_UNITS, COORDINATES
from .table import TableDescription

__all__ = ["PlantVariable", "plant_variables"]

_AXES = ("x", "y", "z")
_RATE_UNITS = {"m": "m/s", "rad": "rad/s"}


@dataclass(frozen=True)
class PlantVariable:
    """One FMU variable: its causality (input, output, parameter), unit, description
    and, for outputs, the response it reads (``None`` for a rigid-body coordinate);
    ``rule`` says which values a parameter accepts (``positive``, ``non-negative``,
    ``finite``)."""

    name: str
    causality: str
    unit: str
    description: str
    response: Any = None
    coordinate: int | None = None
    rule: str = "finite"

    @property
    def output(self) -> Response | int:
        """What an output reads: its Response, or the state index of a coordinate."""
        return self.coordinate if self.response is None else self.response


_POSITIVE = ("m", "Ixx", "Iyy", "Izz", "ks")
_NON_NEGATIVE = ("kt", "kr", "d1", "d2", "d3", "d4", "d5", "d6")


def _table_rule(name: str) -> str:
    if name in _POSITIVE or (name.startswith("e") and name[1:].isdigit()):
        return "positive"
    if name in _NON_NEGATIVE:
        return "non-negative"
    return "finite"


def plant_variables(table: TableDescription) -> list[PlantVariable]:
    """The plant FMU's variables for a table description, in value-reference order."""
    out: list[PlantVariable] = []
    for a in table.actuators:
        out.append(PlantVariable(f"v_{a.name}", "input", "V", f"voltage of actuator {a.name}"))
    for c, u in zip(COORDINATES, COORDINATE_UNITS):
        out.append(PlantVariable(f"base_{c}", "input", u, f"base (lower plate) coordinate {c}"))
    for c, u in zip(COORDINATES, COORDINATE_UNITS):
        out.append(PlantVariable(f"base_{c}_dot", "input", _RATE_UNITS[u],
                                 f"rate of the base coordinate {c}"))
    for s in table.accelerometers:
        where = f"at actuator {s.at_actuator}" if s.at_actuator else "of the table"
        out.append(PlantVariable(s.name, "output", "m/s2",
                                 f"built-in accelerometer {where}, along its axis "
                                 f"({', '.join(f'{c:g}' for c in s.direction)})",
                                 Response(s.name, s.direction, "acceleration")))
    for quantity, prefix, unit in (("displacement", "disp", "m"), ("acceleration", "acc", "m/s2")):
        for p in table.points:
            for axis in _AXES:
                out.append(PlantVariable(f"{prefix}_{p.name}_{axis}", "output", unit,
                                         f"absolute {quantity} of point {p.name} along {axis}",
                                         Response(p.name, axis, quantity)))
    for i, (c, u) in enumerate(zip(COORDINATES, COORDINATE_UNITS)):
        out.append(PlantVariable(c, "output", u, f"rigid-body coordinate {c} of the upper "
                                 "plate at its centre of mass", coordinate=i))
    for name in table.parameters():
        out.append(PlantVariable(name, "parameter", table.parameter_unit(name),
                                 table.parameter_description(name), rule=_table_rule(name)))
    entries = table_effects(table)
    for name, i, pname in effect_parameter_names(entries):
        spec = entries[i][0].parameter(pname)
        low = spec.bounds[0] if spec.bounds else None
        rule = "non-negative" if low is not None and low >= 0.0 else "finite"
        out.append(PlantVariable(name, "parameter", spec.unit,
                                 f"effect {entries[i][0].id}: {spec.description}", rule=rule))
    return out
