"""The plant FMU's interface, whatever builds it: its variables and its model for
parameter values.

Every backend (the pythonfmu slave, the generated native C FMU) takes its variables,
their order (= value references), units and descriptions from :class:`PlantInterface`,
and turns parameter values into the model with :meth:`PlantInterface.model`, so the
backends cannot disagree on what a parameter means.

Variables, in value-reference order: inputs (one voltage per actuator, the six base
coordinates, their rates), outputs (built-in accelerometers, displacement and
acceleration along x, y, z at each measurement point, the rigid-body coordinates),
parameters (the table's flat parameters, then each effect's ``<effect>_<param>``).
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from .descriptor import Descriptor, Realisation
from .effects.entries import EffectEntry, effect_parameter_names, table_effects
from .errors import TableError
from .model import TableModel
from .plant_variables import PlantVariable, plant_variables
from .responses import Response
from .table import TableDescription

__all__ = ["PlantVariable", "PlantInterface", "plant_variables", "ParameterError"]


class ParameterError(TableError):
    """Parameter values that do not make a physical table; each problem names the
    parameter, its value and the rule (``parameter ks = -1.0 is not physical: ...``)."""

    what = "in the parameters"


def _parameter_field(field_name: str, names: Sequence[str]) -> str | None:
    """The flat parameter a table-description field refers to (``suspension.ks`` -> ks,
    ``actuator[0] (A1).e`` -> e1)."""
    if field_name.startswith("actuator[") and field_name.endswith(".e"):
        return f"e{int(field_name[len('actuator['):field_name.index(']')]) + 1}"
    last = field_name.rsplit(".", 1)[-1]
    return last if last in names else None


class PlantInterface:
    """The variables of a table's plant FMU and its model for parameter values.

    >>> from avis.physics import reference_table
    >>> plant = PlantInterface(reference_table())
    >>> [v.name for v in plant.inputs][:3], len(plant.outputs), plant.start["ks"]
    (['v_A1', 'v_A2', 'v_A3'], 32, 11300.0)
    """

    def __init__(self, table: TableDescription):
        self.table = table
        self.variables = plant_variables(table)
        self.inputs = [v for v in self.variables if v.causality == "input"]
        self.outputs = [v for v in self.variables if v.causality == "output"]
        self.parameters = [v for v in self.variables if v.causality == "parameter"]
        self.effects: list[EffectEntry] = table_effects(table)
        self._effect_parameters = effect_parameter_names(self.effects)
        start = dict(table.parameters())
        start.update({n: float(self.effects[i][1][p]) for n, i, p in self._effect_parameters})
        #: start value of every parameter
        self.start: dict[str, float] = {v.name: float(start[v.name]) for v in self.parameters}

    @property
    def parameter_names(self) -> list[str]:
        return [v.name for v in self.parameters]

    def model(self, values: Mapping[str, float] | None = None) -> TableModel:
        """The model with parameter values (names as the FMU's; the others at their
        start); :class:`ParameterError` names every parameter that is not physical."""
        values = dict(values or {})
        unknown = [k for k in values if k not in self.start]
        if unknown:
            raise ParameterError([(k, "unknown parameter") for k in unknown], self.table.name)
        bad = [(k, f"parameter {k} = {v!r} is not a finite number") for k, v in values.items()
               if not np.isfinite(v)]
        if bad:
            raise ParameterError(bad, self.table.name)
        table_names = set(self.table.parameters())
        changed = {k: float(v) for k, v in values.items()
                   if k in table_names and float(v) != self.start[k]}
        try:
            table = self.table.with_parameters(changed) if changed else self.table
        except TableError as exc:
            raise self._parameter_error(exc, values) from None
        entries = [(e, dict(v)) for e, v in self.effects]
        for name, i, p in self._effect_parameters:
            if name in values:
                entries[i][1][p] = float(values[name])
        return TableModel(table, entries).check()

    def _parameter_error(self, exc: TableError, values: Mapping[str, float]) -> ParameterError:
        problems = []
        names = self.parameter_names
        for fld, msg in exc.problems:
            name = _parameter_field(fld, names)
            if name is not None:
                value = float(values.get(name, self.start[name]))
                problems.append((name, f"parameter {name} = {value!r} is not physical: "
                                       f"{msg} ({fld})"))
            else:
                problems.append((fld, msg))
        return ParameterError(problems, self.table.name)

    def output_targets(self) -> list[Response | int]:
        return [v.output for v in self.outputs]

    def descriptor(self, values: Mapping[str, float] | None = None) -> Descriptor:
        """The time-domain model of the FMU's outputs for parameter values."""
        return self.model(values).descriptor(self.output_targets(),
                                             [v.name for v in self.outputs])

    def realisation(self, values: Mapping[str, float] | None = None) -> Realisation:
        return self.descriptor(values).to_state_space()
