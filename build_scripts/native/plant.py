"""The plant's native model: :class:`avis.physics.PlantInterface` as a NativeModelSpec.

Variables (names, value references, units, descriptions, start values, the rule of each
parameter) come from the interface; the descriptor from
``PlantInterface.descriptor(values)``; the one extra check is the table's: the
suspension's stiffness matrix must be positive definite (``table._check_values``'s
"singular stiffness" rule, evaluated in C from the stiffness matrix of the core).
"""

from __future__ import annotations

from typing import Mapping

from avis.physics import TableDescription, stiffness_matrix
from avis.physics.effects.entries import effect_parameter_names
from avis.physics.plant_interface import PlantInterface

from .spec import NativeModelSpec, NativeVariable, PositiveDefiniteCheck

__all__ = ["plant_spec", "PLANT_DESCRIPTION"]

PLANT_DESCRIPTION = ("Six-degree-of-freedom active vibration isolation table (rigid upper "
                     "plate on four springs, eight electrodynamic actuators); exact "
                     "discretisation of the linear model over each communication step")

_SINGULAR = ("singular stiffness matrix: the springs do not restrain every rigid-body motion; "
             "check ks, kt, kr and the spring positions")


def plant_spec(table: TableDescription, model_identifier: str = "IsolationTable") -> NativeModelSpec:
    """The NativeModelSpec of a table's plant FMU."""
    plant = PlantInterface(table)
    effect_params = {name: (i, p) for name, i, p in effect_parameter_names(plant.effects)}
    variables = []
    notes: dict[str, str] = {}
    for v in plant.variables:
        unit = None if v.unit == "1" else v.unit
        if v.causality != "parameter":
            variables.append(NativeVariable(v.name, v.causality, unit, v.description))
            continue
        start = plant.start[v.name]
        if v.name in effect_params:
            i, pname = effect_params[v.name]
            spec = plant.effects[i][0].parameter(pname)
            variables.append(NativeVariable(
                v.name, "parameter", unit, v.description, start, v.rule,
                bounds=tuple(map(float, spec.bounds)), off_value=float(spec.default)))
            notes[f"priority:{v.name}"] = "1"
        else:
            variables.append(NativeVariable(v.name, "parameter", unit, v.description, start,
                                            v.rule))
            if v.unit == "m":  # a length: geometry goes first when two parameters interact
                notes[f"priority:{v.name}"] = "0"

    def stiffness(values: Mapping[str, float]):
        return stiffness_matrix(plant.model(values).table)

    return NativeModelSpec(model_identifier, PLANT_DESCRIPTION, tuple(variables),
                           plant.descriptor, (PositiveDefiniteCheck(_SINGULAR, stiffness),),
                           kind="plant", notes=notes)
