"""Typed description of a co-simulation system and the check made before its first step.

A :class:`System` names its components (an FMI 2.0 or 3.0 co-simulation FMU each, with parameter
values), the connections between them (one output to one input, ``"component.variable"``
on both ends), the inputs driven from Python (:class:`ExternalInput`, e.g. base motion
sampled on the communication grid) and the inputs explicitly allowed to keep their start
value. :meth:`System.check` reads every modelDescription.xml with FMPy and reports *all*
problems in one :class:`SystemCheckError`, each naming the component, its FMU file, the
variable and, where FMPy knows it, the modelDescription.xml line.

Examples
--------
>>> system = System(
...     components=[Component("plant", "plant.fmu", {"tau": 0.01}),
...                 Component("controller", "gain.fmu", {"k": 2.0})],
...     connections=[Connection("plant.y", "controller.y"),
...                  Connection("controller.u", "plant.u")],
...     keep_start=["controller.r"])
>>> [c.end for c in system.connections]
['controller.y', 'plant.u']
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union

import numpy as np
from avis.errors import SystemCheckError

from .fmu_instance import fmu_file_problems, is_exchangeable

__all__ = [
    "CheckedSystem",
    "Component",
    "Connection",
    "ExternalInput",
    "ParameterValue",
    "Problem",
    "Signal",
    "System",
    "SystemCheckError",
    "split_name",
]

ParameterValue = Union[float, int, bool, str]
#: A signal is ``callable(k, t) -> value(s)`` evaluated at communication point
#: ``t = t0 + k*h``, or an array sampled on that grid (row ``k`` is the value at ``t_k``).
Signal = Union[Callable[[int, float], Any], np.ndarray, Sequence[float], None]

_SETTABLE_CAUSALITIES = ("parameter", "input")
# FMI 2 and FMI 3 names of one type: a connection between them is not a type mismatch.
_SAME_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}
_FLOAT_TYPES = ("Real", "Float64", "Float32")
_INTEGER_TYPES = ("Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
                  "Int64", "UInt64")


def split_name(name: str) -> tuple[str, str]:
    """Split ``"component.variable"`` at the first dot (variable names may contain dots)."""
    component, dot, variable = name.partition(".")
    if not dot or not component or not variable:
        raise ValueError(f"{name!r} is not of the form 'component.variable'")
    return component, variable


@dataclass(frozen=True)
class Component:
    """One FMU instance: ``name`` (no dots), the FMU file and its parameter values.

    ``parameters`` maps a variable name to a start value set before initialisation; it may
    name a parameter or an input (an input given a value here counts as explicitly set).
    """

    name: str
    fmu: Path
    parameters: Mapping[str, ParameterValue] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "fmu", Path(self.fmu))
        object.__setattr__(self, "parameters", dict(self.parameters))


@dataclass(frozen=True)
class Connection:
    """Output ``start`` (``"component.variable"``) drives input ``end``."""

    start: str
    end: str


@dataclass(frozen=True)
class ExternalInput:
    """Inputs ``targets`` driven by a Python signal sampled at the communication points.

    ``signal`` is ``callable(k, t)`` returning one value per target, or an array of shape
    ``(n_points,)`` (one target) or ``(n_points, len(targets))`` whose row ``k`` is the value
    at ``t_k = t0 + k*h``; the value is held over the step from ``t_k`` (zero-order hold).
    ``signal=None`` is a placeholder (e.g. read from an SSP file) that :meth:`System.check`
    reports until a signal is supplied.
    """

    targets: tuple[str, ...]
    signal: Signal = None

    def __post_init__(self) -> None:
        targets = (self.targets,) if isinstance(self.targets, str) else tuple(self.targets)
        object.__setattr__(self, "targets", targets)


@dataclass(frozen=True)
class Problem:
    """One problem found by :meth:`System.check`."""

    message: str
    component: str | None = None
    variable: str | None = None
    fmu: Path | None = None
    sourceline: int | None = None

    def __str__(self) -> str:
        where = []
        if self.fmu is not None:
            where.append(str(self.fmu))
        if self.sourceline:
            where.append(f"modelDescription.xml line {self.sourceline}")
        return self.message + (f" [{', '.join(where)}]" if where else "")


@dataclass(frozen=True)
class System:
    """Components, connections, external inputs and inputs allowed to keep their start value.

    Lists are stored as tuples; ``keep_start`` names inputs (``"component.variable"``) that
    may stay unconnected at their start value.
    """

    components: tuple[Component, ...]
    connections: tuple[Connection, ...] = ()
    external_inputs: tuple[ExternalInput, ...] = ()
    keep_start: tuple[str, ...] = ()
    name: str = "avis_system"

    def __post_init__(self) -> None:
        object.__setattr__(self, "components", tuple(self.components))
        object.__setattr__(self, "connections", tuple(self.connections))
        object.__setattr__(self, "external_inputs", tuple(self.external_inputs))
        keep = (self.keep_start,) if isinstance(self.keep_start, str) else self.keep_start
        object.__setattr__(self, "keep_start", tuple(keep))

    def component(self, name: str) -> Component:
        """The component called ``name`` (KeyError if there is none)."""
        for component in self.components:
            if component.name == name:
                return component
        raise KeyError(f"no component named {name!r}")

    def with_signals(self, signals: Mapping[str | tuple[str, ...], Signal]) -> System:
        """A copy whose external inputs take their signal from ``signals`` (keyed by targets)."""
        keyed = {((k,) if isinstance(k, str) else tuple(k)): v for k, v in signals.items()}
        inputs = [ExternalInput(e.targets, keyed.get(e.targets, e.signal))
                  for e in self.external_inputs]
        known = {e.targets for e in inputs}
        inputs += [ExternalInput(t, s) for t, s in keyed.items() if t not in known]
        return System(self.components, self.connections, inputs, self.keep_start, self.name)

    def check(self, extra_variables: Iterable[str] = ()) -> CheckedSystem:
        """Check every component, connection, parameter and input; raise one error for all.

        ``extra_variables`` are further ``"component.variable"`` names that must exist
        (e.g. the variables to record). Returns the model descriptions for the master.
        """
        return _check(self, tuple(extra_variables))


@dataclass(frozen=True)
class CheckedSystem:
    """A system that passed :meth:`System.check`, with FMPy model descriptions by component."""

    system: System
    model_descriptions: Mapping[str, Any]
    variables: Mapping[str, Mapping[str, Any]]  # component -> variable name -> ModelVariable

    def variable(self, name: str):
        """FMPy ModelVariable for ``"component.variable"``."""
        component, variable = split_name(name)
        return self.variables[component][variable]


def unit_of(variable) -> str | None:
    """The unit of an FMPy model variable, from its own attribute or its declaredType."""
    if variable.unit:
        return variable.unit
    declared = variable.declaredType
    return declared.unit if declared is not None and declared.unit else None


def _check(system: System, extra_variables: tuple[str, ...]) -> CheckedSystem:
    check = _SystemCheck()
    check.read_components(system.components)
    check.connections(system.connections)
    check.external_inputs(system.external_inputs)
    check.parameters(system.components)
    for full in system.keep_start:
        check.lookup(full, "keep_start")
    check.recorded(extra_variables)
    check.unconnected_inputs(system.components, system.keep_start)
    if check.problems:
        raise SystemCheckError(check.problems)
    return CheckedSystem(system, check.descriptions, check.variables)


class _SystemCheck:
    """The phases of :meth:`System.check`; each adds to ``problems`` and goes on, so that
    one error lists them all."""

    def __init__(self) -> None:
        self.problems: list[Problem] = []
        self.descriptions: dict[str, Any] = {}
        self.variables: dict[str, dict[str, Any]] = {}  # component -> name -> ModelVariable
        self.fmu_of: dict[str, Path] = {}
        self.driven: dict[str, str] = {}  # input full name -> what drives it
        self.explicitly_set: set[str] = set()  # inputs given a start value as a parameter

    def read_components(self, components: Sequence[Component]) -> None:
        """Read each component's modelDescription.xml (FMPy) and check it can run here."""
        from fmpy import read_model_description

        for component in components:
            name = component.name
            if "." in name or not name:
                self.problems.append(Problem(f"component name {name!r} must be non-empty without dots",
                                             name, fmu=component.fmu))
            if name in self.fmu_of:
                self.problems.append(Problem(f"component {name!r} is defined twice", name, fmu=component.fmu))
                continue
            self.fmu_of[name] = component.fmu
            if not component.fmu.is_file():
                self.problems.append(Problem(f"component {name!r}: FMU file not found", name,
                                             fmu=component.fmu))
                continue
            file_problems = fmu_file_problems(component.fmu)
            if file_problems:
                self.problems.append(Problem(f"component {name!r}: {file_problems[0]}", name,
                                             fmu=component.fmu))
                continue
            try:
                md = read_model_description(str(component.fmu), validate=False)
            except Exception as error:  # noqa: BLE001 - any unreadable FMU is one problem
                self.problems.append(Problem(f"component {name!r}: cannot read modelDescription.xml: {error}",
                                             name, fmu=component.fmu))
                continue
            if not str(md.fmiVersion).split(".")[0] in ("2", "3"):
                self.problems.append(Problem(f"component {name!r}: FMI version {md.fmiVersion} is neither "
                                             "2.0 nor 3.0", name, fmu=component.fmu))
                continue
            if md.coSimulation is None:
                self.problems.append(Problem(f"component {name!r}: FMU has no CoSimulation interface",
                                             name, fmu=component.fmu))
                continue
            file_problems = fmu_file_problems(component.fmu, md)
            if file_problems:
                self.problems.append(Problem(f"component {name!r}: {file_problems[0]}; it cannot run here",
                                             name, fmu=component.fmu))
                continue
            self.descriptions[name] = md
            self.variables[name] = {v.name: v for v in md.modelVariables}

    def lookup(self, full: str, role: str):
        """(component, variable name, ModelVariable or None); records a problem if unknown."""
        try:
            component, variable = split_name(full)
        except ValueError as error:
            self.problems.append(Problem(f"{role}: {error}"))
            return None, None, None
        if component not in self.fmu_of:
            self.problems.append(Problem(f"{role}: unknown component {component!r} in {full!r}",
                                         component, variable))
            return component, variable, None
        if component not in self.variables:  # FMU unreadable: already reported
            return component, variable, None
        mv = self.variables[component].get(variable)
        if mv is None:
            self.problems.append(Problem(f"{role}: component {component!r} has no variable {variable!r}",
                                         component, variable, self.fmu_of[component]))
        return component, variable, mv

    def problem(self, message, component, variable, mv):
        self.problems.append(Problem(message, component, variable, self.fmu_of.get(component),
                                     getattr(mv, "sourceline", None)))

    def connections(self, connections: Sequence[Connection]) -> None:
        """Each connection: output to input, same type and unit, no input driven twice."""
        for connection in connections:
            role = f"connection {connection.start} -> {connection.end}"
            sc, sv, smv = self.lookup(connection.start, role)
            ec, ev, emv = self.lookup(connection.end, role)
            if smv is not None and smv.causality != "output":
                self.problem(f"{role}: start {connection.start} has causality {smv.causality!r}, "
                             "must be 'output'", sc, sv, smv)
            if emv is not None and emv.causality != "input":
                self.problem(f"{role}: end {connection.end} has causality {emv.causality!r}, "
                             "must be 'input'", ec, ev, emv)
            if smv is not None and emv is not None:
                if _SAME_TYPE.get(smv.type, smv.type) != _SAME_TYPE.get(emv.type, emv.type):
                    self.problem(f"{role}: type mismatch, {connection.start} is {smv.type} but "
                                 f"{connection.end} is {emv.type}", ec, ev, emv)
                elif not (is_exchangeable(smv) and is_exchangeable(emv)):
                    self.problem(f"{role}: {smv.type} connections are not supported (scalar numeric and "
                                 "Boolean variables only)", ec, ev, emv)
                su, eu = unit_of(smv), unit_of(emv)
                if su and eu and su != eu:
                    self.problem(f"{role}: unit mismatch, {connection.start} is in {su!r} but "
                                 f"{connection.end} is in {eu!r}", ec, ev, emv)
            if ec is not None and ev is not None:
                end = f"{ec}.{ev}"
                if end in self.driven:
                    self.problem(f"input {end} is driven twice: by {self.driven[end]} and by "
                                 f"{connection.start}",
                                 ec, ev, emv)
                else:
                    self.driven[end] = connection.start

    def external_inputs(self, external_inputs: Sequence[ExternalInput]) -> None:
        """Each external input: a signal of the right shape, targets that are free inputs."""
        for external in external_inputs:
            role = f"external input {', '.join(external.targets)}"
            if not external.targets:
                self.problems.append(Problem(f"{role}: no targets"))
            if external.signal is None:
                self.problems.append(Problem(f"{role}: no signal supplied (declared but not given one; "
                                             "use System.with_signals)"))
            elif not callable(external.signal):
                array = np.asarray(external.signal, dtype=float)
                if array.ndim not in (1, 2) or (array.ndim == 2 and array.shape[1] != len(external.targets)) \
                        or (array.ndim == 1 and len(external.targets) != 1):
                    self.problems.append(Problem(
                        f"{role}: signal array has shape {array.shape}, expected (n_points,) for "
                        f"one target or (n_points, {len(external.targets)})"))
            for target in external.targets:
                c, v, mv = self.lookup(target, role)
                if mv is None:
                    continue
                if mv.causality != "input":
                    self.problem(f"{role}: {target} has causality {mv.causality!r}, must be 'input'",
                                 c, v, mv)
                elif not is_exchangeable(mv):
                    self.problem(f"{role}: {target} is {mv.type}; external inputs must be scalar numeric "
                                 "or Boolean variables", c, v, mv)
                if target in self.driven:
                    self.problem(f"input {target} is driven twice: by {self.driven[target]} and by an "
                                 "external input",
                                 c, v, mv)
                else:
                    self.driven[target] = "external input"

    def parameters(self, components: Sequence[Component]) -> None:
        """Each parameter value: a settable variable, a value of its type."""
        for component in components:
            if component.name not in self.variables:
                continue
            for pname, value in component.parameters.items():
                full = f"{component.name}.{pname}"
                c, v, mv = self.lookup(full, f"parameter {full}")
                if mv is None:
                    continue
                if mv.causality not in _SETTABLE_CAUSALITIES or mv.variability == "constant":
                    self.problem(f"parameter {full}: causality {mv.causality!r}, variability "
                                 f"{mv.variability!r} cannot be given a start value", c, v, mv)
                    continue
                if not _value_fits(mv.type, value):
                    self.problem(f"parameter {full}: value {value!r} does not fit type {mv.type}", c, v, mv)
                if mv.causality == "input":
                    self.explicitly_set.add(full)
                    if full in self.driven:
                        self.problem(f"parameter {full}: input is also driven by {self.driven[full]}",
                                     c, v, mv)

    def recorded(self, extra_variables: Iterable[str]) -> None:
        """Each variable to record: present, and scalar numeric or Boolean."""
        for full in extra_variables:
            c, v, mv = self.lookup(full, "recorded variable")
            if mv is not None and not is_exchangeable(mv):
                self.problem(f"recorded variable {full} is {mv.type}"
                             + (" with dimensions" if getattr(mv, "dimensions", None) else "")
                             + "; only scalar numeric and Boolean variables can be recorded", c, v, mv)

    def unconnected_inputs(self, components: Sequence[Component], keep_start) -> None:
        """Every input is connected, driven, given a value or allowed to keep its start."""
        allowed = self.driven.keys() | self.explicitly_set | set(keep_start)
        for component in components:
            for mv in self.variables.get(component.name, {}).values():
                full = f"{component.name}.{mv.name}"
                if mv.causality == "input" and full not in allowed:
                    self.problem(f"input {full} is not connected, not driven by an external input and not "
                                 f"allowed to keep its start value (keep_start)", component.name, mv.name, mv)


def _value_fits(fmi_type: str, value: Any) -> bool:
    if fmi_type in _FLOAT_TYPES:
        return isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
    if fmi_type in _INTEGER_TYPES:
        return isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if fmi_type == "Boolean":
        return isinstance(value, (bool, np.bool_))
    if fmi_type == "String":
        return isinstance(value, str)
    return False
