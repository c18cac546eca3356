"""The controller-FMU contract (docs/controller-contract.md) and a checker for it.

A controller FMU that plugs into the avis plant is an FMI 2.0 co-simulation FMU with
Real inputs ``acc1 .. acc8`` (causality input, unit m/s2) and Real outputs
``v_A1 .. v_A8`` (causality output, unit V), named after the reference table's
built-in accelerometers and actuators. Over a step it holds its inputs; its outputs
after ``doStep`` are its values at the end of the step, and setting inputs changes no
output before the next ``doStep``.

:func:`check_controller_fmu` checks a (foreign) FMU file against the contract and
returns every :class:`Problem` found, each with a severity; the CLI prints them and
exits with the number of errors. An FMU avis did not build is run in a worker process
(:mod:`avis.harness.fmu_process`), so that a crash, an exit or a hang of the FMU becomes
an error naming the call and the time instead of ending or blocking the checker.

Example
-------
>>> problems = check_controller_fmu("dist/SisoController.fmu")      # doctest: +SKIP
>>> [str(p) for p in problems if p.severity == "error"]             # doctest: +SKIP
[]
"""

from __future__ import annotations

import math
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal
from xml.etree import ElementTree as ET

import numpy as np

from avis.harness.fmu_instance import (
    STEP_TERMINATED,
    FmiCallError,
    extract_fmu,
    fmu_file_problems,
    is_avis_built,
    open_instance,
)
from avis.harness.fmu_process import (
    DEFAULT_TIMEOUT,
    FmuCallTimedOut,
    FmuProcessDied,
    IsolatedFmu,
    describe_exit,
)
from avis.physics import TableModel, reference_table

from . import laws
from .controller_slave import read_controller_data
from .sampled_loop import closed_loop_discrete

__all__ = ["CONTROLLER_INPUTS", "CONTROLLER_OUTPUTS", "INPUT_UNIT", "OUTPUT_UNIT",
           "CHECK_STEP", "CHECK_STEPS", "CHECK_INPUT", "DEFAULT_TIMEOUT", "Problem", "Severity",
           "contract_names", "check_controller_fmu", "error_count"]

#: Input names (m/s2) and output names (V) of the reference table's controller.
CONTROLLER_INPUTS = tuple(f"acc{i}" for i in range(1, 9))
CONTROLLER_OUTPUTS = tuple(f"v_A{i}" for i in range(1, 9))
INPUT_UNIT, OUTPUT_UNIT = "m/s2", "V"
CHECK_STEP = 1e-3      # s, the communication step of the run check
CHECK_STEPS = 100      # steps of the run check (0.1 s)
CHECK_INPUT = 1e-2     # m/s2 on every input in the second run: a small floor vibration
_SI = {"m/s2": {"m": 1, "s": -2}, "V": {"kg": 1, "m": 2, "s": -3, "A": -1}}

Severity = Literal["error", "warning"]


@dataclass(frozen=True)
class Problem:
    """One finding of :func:`check_controller_fmu`: severity, message and, where it
    applies, the variable and its modelDescription.xml line."""

    severity: Severity
    message: str
    variable: str | None = None
    sourceline: int | None = None

    def __str__(self) -> str:
        where = f" (modelDescription.xml line {self.sourceline})" if self.sourceline else ""
        name = f"{self.variable}: " if self.variable else ""
        return f"{self.severity}: {name}{self.message}{where}"


def error_count(problems: list[Problem]) -> int:
    """How many problems are errors (the CLI's exit code)."""
    return sum(p.severity == "error" for p in problems)


def contract_names(table=None) -> tuple[list[str], list[str]]:
    """Controller input and output names for a table description (default: the
    reference table, giving :data:`CONTROLLER_INPUTS` and :data:`CONTROLLER_OUTPUTS`)."""
    if table is None:
        return list(CONTROLLER_INPUTS), list(CONTROLLER_OUTPUTS)
    return (list(table.accelerometer_names), [f"v_{a}" for a in table.actuator_names])


# ----------------------------------------------------------------------------- checker
def check_controller_fmu(path: str | Path, *, table=None, run: bool = True,
                         stability: bool = True, isolate: str = "foreign",
                         timeout: float = DEFAULT_TIMEOUT) -> list[Problem]:
    """Check the FMU at ``path`` against the controller contract.

    Checks, in order (a failure that makes later checks meaningless stops there):
    a zip archive with a modelDescription.xml; FMI version 2.0; a CoSimulation
    interface; every contract input and output present, Real, with the right
    causality and unit (a missing unit is a warning); fmpy's validator; and, with
    ``run``, a run through fmpy: instantiate, initialise, 100 steps of 1 ms with zero
    inputs and again with 0.01 m/s2 on every input, all outputs finite, no output
    changed by setting inputs before ``doStep``. With ``stability`` and an FMU that
    exposes its LTI law (an avis ``resources/controller.npz`` or a
    ``resources/lti.npz`` with A, B, C, D), the sampled closed loop with the avis
    plant model at 1 ms is checked for stability.

    The run happens in a worker process for an FMU avis did not build (``isolate=
    "foreign"``, the default; ``"all"``: always; ``"none"``: never): an FMU that crashes
    the process, ends it or does not return from a call within ``timeout`` [s] gives an
    error naming the call and the time, and the check ends by itself.

    ``table``: the table description whose accelerometer and actuator names the FMU
    must use (default the reference table). Returns the problems (empty: conforming).
    """
    if isolate not in ("foreign", "all", "none"):
        raise ValueError(f"isolate must be 'foreign', 'all' or 'none', not {isolate!r}")
    if not (timeout > 0 and math.isfinite(timeout)):
        raise ValueError(f"timeout must be a positive number of seconds, not {timeout!r}")
    path = Path(path)
    inputs, outputs = contract_names(table)
    if not path.is_file():
        return [Problem("error", f"{path}: no such file")]
    if not zipfile.is_zipfile(path):
        return [Problem("error", f"{path}: not a zip archive, so not an FMU")]
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        if "modelDescription.xml" not in names:
            return [Problem("error", f"{path}: the archive has no modelDescription.xml")]
        xml = zf.read("modelDescription.xml")
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        return [Problem("error", f"modelDescription.xml is not well-formed XML: {exc}")]
    version = root.get("fmiVersion")
    if version != "2.0":
        return [Problem("error", f"fmiVersion is {version!r}; the contract needs FMI 2.0")]
    cs = root.find("CoSimulation")
    if cs is None:
        return [Problem("error", "no CoSimulation element: the FMU offers no co-simulation "
                                 "interface (a Model Exchange FMU cannot be stepped by the "
                                 "master)")]

    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    problems: list[Problem] = []
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # noqa: BLE001 - fmpy raises several types for bad XML
        return [Problem("error", f"fmpy cannot read the model description: {exc}")]
    problems += _check_variables(md, inputs, outputs)
    problems += _check_options(cs)
    problems += [Problem("error", f"fmpy validation: {p}") for p in validate_fmu(str(path))]
    identifier = md.coSimulation.modelIdentifier
    if not any(n.startswith("binaries/") and Path(n).stem == identifier for n in names):
        problems.append(Problem("error", f"no binary binaries/<platform>/{identifier}.* in the "
                                         "archive; the FMU cannot run"))
    else:
        problems += [Problem("error" if run else "warning", f"{p}; it cannot run here")
                     for p in fmu_file_problems(path, md)]
    if run and error_count(problems) == 0:
        problems += _check_run(path, md, inputs, outputs, isolate, timeout)
    if stability and error_count(problems) == 0:
        problems += _check_stability(path, names, table)
    return problems


def _unit_of(variable) -> str | None:
    if variable.unit:
        return variable.unit
    declared = variable.declaredType
    return declared.unit if declared is not None and declared.unit else None


def _unit_matches(md, unit: str, wanted: str) -> bool:
    """The unit is the wanted one by name, or by its UnitDefinitions BaseUnit (SI
    exponents equal, factor 1, offset 0)."""
    if unit == wanted:
        return True
    for u in md.unitDefinitions:
        if u.name == unit and u.baseUnit is not None:
            b = u.baseUnit
            exps = {k: getattr(b, k) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                    if getattr(b, k)}
            return exps == _SI[wanted] and b.factor == 1 and b.offset == 0
    return False


def _check_variables(md, inputs, outputs) -> list[Problem]:
    problems: list[Problem] = []
    by_name = {v.name: v for v in md.modelVariables}
    for names, causality, unit in ((inputs, "input", INPUT_UNIT), (outputs, "output", OUTPUT_UNIT)):
        for name in names:
            v = by_name.get(name)
            if v is None:
                problems.append(Problem("error", f"missing {causality}: the contract needs a "
                                                 f"Real {causality} {name} in {unit}", name))
                continue
            line = getattr(v, "sourceline", None)
            if v.causality != causality:
                problems.append(Problem("error", f"causality is {v.causality!r}, the contract "
                                                 f"needs {causality!r}", name, line))
            if v.type != "Real":
                problems.append(Problem("error", f"type is {v.type}, the contract needs Real",
                                        name, line))
                continue
            got = _unit_of(v)
            if got is None:
                problems.append(Problem("warning", f"no unit; the contract's unit is {unit} "
                                                   "(the master cannot check the connection)",
                                        name, line))
            elif not _unit_matches(md, got, unit):
                problems.append(Problem("error", f"unit is {got!r}, the contract needs {unit}",
                                        name, line))
    expected = set(inputs)
    for v in md.modelVariables:
        if v.causality == "input" and v.name not in expected:
            problems.append(Problem(
                "warning", "input not in the contract: in a plant + controller system it is "
                           "left unconnected and the harness reports it unless it is kept at "
                           "its start value (System.keep_start)", v.name,
                getattr(v, "sourceline", None)))
    return problems


def _check_options(cs: ET.Element) -> list[Problem]:
    if cs.get("canHandleVariableCommunicationStepSize", "false") != "true":
        return [Problem("warning", "canHandleVariableCommunicationStepSize is not true; the "
                                   "master clips the last step at the stop time, so the last "
                                   "step may be shorter than the others")]
    return []


def _check_run(path: Path, md, inputs, outputs, isolate: str, timeout: float) -> list[Problem]:
    problems: list[Problem] = []
    by_name = {v.name: v for v in md.modelVariables}
    in_vars, out_vars = [by_name[n] for n in inputs], [by_name[n] for n in outputs]
    isolated = isolate == "all" or (isolate == "foreign" and not is_avis_built(md))
    where = " (in a worker process)" if isolated else ""
    with tempfile.TemporaryDirectory(prefix="avis_check_") as tmp:
        unzipped = extract_fmu(path, Path(tmp), 0)
        for label, value in (("zero inputs", 0.0), (f"inputs {CHECK_INPUT:g} m/s2", CHECK_INPUT)):
            instance, stage, t = None, "loading the FMU", 0.0
            try:
                instance = (IsolatedFmu("contract_check", md, unzipped, Path(tmp), timeout=timeout)
                            if isolated else open_instance("contract_check", md, unzipped))
                stage = "fmi2Instantiate"
                instance.instantiate(logging_on=True)
                stage = "initialisation"
                instance.setup(0.0, None)
                instance.enter_initialization()
                instance.exit_initialization()
                y = np.array(instance.read(out_vars), dtype=float)
                problems += _nonfinite(y, outputs, f"at t = 0 with {label}")
                stage = "the run"
                stepped = np.empty(len(out_vars))
                instance.bind([], out_vars, np.empty(0), stepped)
                step = instance.stepper()
                for k in range(CHECK_STEPS):
                    t = k * CHECK_STEP
                    before = np.array(instance.read(out_vars), dtype=float)
                    instance.write(in_vars, [value * (1.0 if k % 2 == 0 else -1.0)] * len(in_vars))
                    after = np.array(instance.read(out_vars), dtype=float)
                    if not np.array_equal(before, after, equal_nan=True):
                        i = int(np.argmax(before != after))
                        problems.append(Problem(
                            "error", f"changed from {float(before[i])!r} to {float(after[i])!r} when the "
                                     f"inputs were set at t = {k * CHECK_STEP:g} s, before "
                                     "doStep; the contract holds inputs until the next step",
                            outputs[i]))
                        break
                    if step(t, CHECK_STEP) == STEP_TERMINATED:
                        problems.append(Problem(
                            "error", f"the FMU asked to end the simulation in the step from "
                                     f"t = {t:g} s with {label}; a controller must run as long "
                                     "as the plant"))
                        break
                    bad = _nonfinite(stepped, outputs, f"at t = {t + CHECK_STEP:g} s with {label}")
                    if bad:
                        problems += bad
                        break
            except FmuProcessDied as error:
                problems.append(Problem("error", f"{stage} with {label}: the FMU's process "
                                                 f"{describe_exit(error.signal, error.exit_status)} "
                                                 f"in {error.function} at t = {t:g} s; the run "
                                                 "did not complete" + _tail(instance)))
            except FmuCallTimedOut as error:
                problems.append(Problem("error", f"{stage} with {label}: {error.function} at "
                                                 f"t = {t:g} s did not return within "
                                                 f"{error.timeout:g} s; the worker process was "
                                                 "stopped and the run did not complete"
                                                 + _tail(instance)))
            except FmiCallError as error:
                problems.append(Problem("error", f"{stage} with {label} failed: {error} at "
                                                 f"t = {t:g} s{where}" + _tail(instance)))
            except Exception as exc:  # noqa: BLE001 - report any failure of the FMU
                problems.append(Problem("error", f"{stage} with {label} failed: {exc}{where}"
                                                 + _tail(instance)))
            finally:
                if instance is not None:
                    instance.release()
            if error_count(problems):
                break
    return problems


def _tail(instance) -> str:
    lines = instance.log_lines() if instance is not None else []
    return f" (log: {' | '.join(lines[-3:])})" if lines else ""


def _nonfinite(y: np.ndarray, outputs, when: str) -> list[Problem]:
    bad = [i for i, value in enumerate(y) if not math.isfinite(value)]
    return [Problem("error", f"output is {float(y[i])!r} {when}", outputs[i]) for i in bad]


def _check_stability(path: Path, names: set[str], table) -> list[Problem]:
    """Sampled closed loop with the plant model, if the FMU exposes its law."""

    member = next((m for m in ("resources/controller.npz", "resources/lti.npz") if m in names),
                  None)
    if member is None:
        return []
    with tempfile.TemporaryDirectory(prefix="avis_check_") as tmp:
        with zipfile.ZipFile(path) as zf:
            target = Path(zf.extract(member, tmp))
        try:
            data = read_controller_data(target)
            if "kind" in data:
                values = dict(zip(data.get("parameter_names", []),
                                  np.atleast_1d(data.get("parameter_values", [])).tolist()))
                matrices = laws.matrices_from_parameters(data["kind"], values, data,
                                                         len(data["inputs"]),
                                                         len(data["outputs"]))
            else:
                matrices = laws.lti_matrices(data["A"], data["B"], data["C"], data["D"])
        except Exception as exc:  # noqa: BLE001 - an unreadable law is only a warning
            return [Problem("warning", f"{member} does not give an LTI law ({exc}); "
                                       "closed-loop stability not checked")]

    model = TableModel(reference_table() if table is None else table)

    @dataclass(frozen=True)
    class _Law:
        name: str = "checked"

        def matrices(self):
            return matrices

    try:
        F = closed_loop_discrete(model, _Law(), CHECK_STEP).A
    except Exception as exc:  # noqa: BLE001
        return [Problem("warning", f"closed loop with the avis plant model cannot be formed "
                                   f"({exc}); stability not checked")]
    radius = float(np.max(np.abs(np.linalg.eigvals(F)))) if F.size else 0.0
    if radius >= 1.0:
        return [Problem("error", f"the sampled closed loop with the avis plant model at "
                                 f"h = {CHECK_STEP:g} s (Jacobi) is unstable: spectral radius "
                                 f"{radius:.6f} >= 1")]
    return []
