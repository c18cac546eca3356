"""Known-but-uncertain table parameters as candidates beside the physical effects.

The paper treats the plate's mass and the lengths L1..L5 as known: they are not in the
fit. A payload changes the mass; a length is known to about a millimetre. "The mass is
3 % off" is an answer a diagnosis must be able to give, so each of them is a candidate
of the ranking, written as an effect of the table stage (it changes the table the
model is built from, like ``cm_offset``). These are not catalog effects: they are not
registered (a table file cannot list them) and a refit writes their values into the
table's parameters, not as ``[[effect]]`` entries.

What can be concluded: with every stiffness, damping and force constant fitted, a
change of the mass is exactly a common scale of the model (M, K, D and E all times the
same factor give the same responses per volt), so the tests cannot see it: the
candidate then fits nothing and is reported as not identifiable. The mass is
identifiable only with something that fixes the scale held, e.g. the force constants
(``fix=("e1", ..., "e8")``) from a calibration. The lengths are not a common scale:
each moves the springs, actuators or sensors it places.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Mapping

from ..physics import TableDescription
from ..physics.effects import Effect, OptionSpec, ParameterSpec, Stage, nominal_system

__all__ = ["MassChange", "LengthError", "UNCERTAIN_PARAMETERS", "parameter_candidates_for",
           "is_parameter_effect", "table_with_parameter_effects"]

#: Parameters the paper treats as known that a diagnosis also tries as candidates.
UNCERTAIN_PARAMETERS = ("m", "L1", "L2", "L3", "L4", "L5")
#: A length is known to about this much (m): more is not a plausible error of the table.
LENGTH_TOLERANCE_M = 0.005


def _rebuilt(system, table: TableDescription):
    return replace(nominal_system(table), applied=system.applied,
                   sensor_rotations=system.sensor_rotations)


class MassChange(Effect):
    """The plate's mass differs from the table's (a payload, a different top plate).

    Model change: m -> m (1 + relative); the moments of inertia are fitted anyway. Not
    identifiable while every stiffness, damping and force constant is fitted (a common
    scale of the model, see the module docstring)."""

    id = "mass_change"
    title = "the plate's mass differs from the table's"
    stage = Stage.TABLE
    parameters = (ParameterSpec("relative", "1", 0.0, (-0.5, 2.0),
                                "relative change of the mass m", typical=0.03),)

    def apply(self, system, table, values):
        m = table.inertia.m * (1.0 + values["relative"])
        return _rebuilt(system, table.with_parameters(m=m)).marked(self.id)


class LengthError(Effect):
    """A length of the table description (``target``, e.g. L3) is off by ``delta``.

    Model change: the length is moved and every position written with it moves along
    (springs, actuators, sensors, measurement points). Lengths are known to about a
    millimetre, so more than :data:`LENGTH_TOLERANCE_M` is not claimed as a wrong
    length (it points at some other physics)."""

    id = "length_error"
    title = "a length of the table is off"
    stage = Stage.TABLE
    parameters = (ParameterSpec("delta", "m", 0.0, (-0.02, 0.02), "error of the length",
                                typical=0.002),)
    options = (OptionSpec("target", "L1", "the length (a name of the table's [lengths])"),)

    def check_table(self, table, values):
        if values["target"] not in table.lengths:
            return [("target", f"{values['target']!r} is not a length of the table (known: "
                               f"{', '.join(table.lengths)})")]
        return []

    def implausible(self, values, table):
        if abs(values["delta"]) > LENGTH_TOLERANCE_M:
            return [f"{values['target']} off by {1e3 * values['delta']:.3g} mm: lengths are "
                    f"known to about a millimetre (more than {1e3 * LENGTH_TOLERANCE_M:g} mm "
                    "points at other physics)"]
        return []

    def apply(self, system, table, values):
        name = values["target"]
        length = table.lengths[name] + values["delta"]
        return _rebuilt(system, table.with_parameters({name: length})).marked(self.id)


_KINDS = (MassChange, LengthError)


def is_parameter_effect(effect: Effect) -> bool:
    return isinstance(effect, _KINDS)


def parameter_candidates_for(table: TableDescription, fitted: set[str],
                             names=UNCERTAIN_PARAMETERS) -> list[tuple[Effect, dict[str, str]]]:
    """``(effect, options)`` for every uncertain parameter of ``table`` not already fitted."""
    out: list[tuple[Effect, dict[str, str]]] = []
    for name in names:
        if name in fitted:
            continue
        if name == "m":
            out.append((MassChange(), {}))
        elif name in table.lengths:
            out.append((LengthError(), {"target": name}))
    return out


def table_with_parameter_effects(table: TableDescription,
                                 entries) -> tuple[TableDescription, list]:
    """The table with the parameter candidates among ``entries`` (``[(effect or id,
    values)]``) applied to its values, and the remaining (physical) entries."""
    changes: dict[str, float] = {}
    rest = []
    for eff, values in entries:
        if isinstance(eff, MassChange):
            changes["m"] = table.inertia.m * (1.0 + values["relative"])
        elif isinstance(eff, LengthError):
            changes[values["target"]] = table.lengths[values["target"]] + values["delta"]
        else:
            rest.append((eff, values))
    return (table.with_parameters(changes) if changes else table), rest


def describe(effect: Effect, values: Mapping[str, float], table: TableDescription) -> str:
    """'the mass m is 3.1 % high (19.9 kg, not 19.3 kg)' in words."""
    if isinstance(effect, MassChange):
        r = values["relative"]
        return (f"the mass m is {abs(100 * r):.3g} % {'high' if r > 0 else 'low'} "
                f"({table.inertia.m * (1 + r):.4g} kg, not {table.inertia.m:.4g} kg)")
    name, d = values["target"], values["delta"]
    return (f"the length {name} is {1e3 * abs(d):.3g} mm {'long' if d > 0 else 'short'} "
            f"({table.lengths[name] + d:.4g} m, not {table.lengths[name]:.4g} m)")
