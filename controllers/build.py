"""Build a controller FMU from a design, a python-control system or a matrix file.

:func:`build_controller_fmu` accepts

* a design from :mod:`avis.controllers.design` (:class:`PassiveDesign`,
  :class:`SisoDesign`, :class:`MimoDesign`): the FMU carries the design's gains as
  FMU parameters (``kp_A1 .. kd_A8, wc``; ``K[i,j], L[i,j]``);
* a continuous-time ``control.StateSpace`` or ``control.TransferFunction`` (a MIMO
  transfer function is realised entry by entry, see :func:`system_matrices`);
* the path of an ``.npz`` (arrays ``A, B, C, D``; optional ``input_names`` and
  ``output_names``) or a MATLAB ``.mat`` file (variables ``A, B, C, D``).

A system or a file gives a *generic LTI* controller FMU (``LtiController``): its
matrices are fixed in the FMU resources and are not FMU parameters, because the
state of a foreign realisation has no defined meaning or unit and its entries are
not independent tuning knobs (rebuild the FMU to change it).

Every FMU has the inputs and outputs of the controller contract
(:mod:`avis.controllers.contract`: ``acc1 .. acc8`` in m/s2, ``v_A1 .. v_A8`` in V) and
passes ``fmpy.validation.validate_fmu``. Two backends build it:

* ``native`` (default): C generated from the law's descriptor form
  (:func:`avis.controllers.laws.descriptor_from_parameters`, every gain an affine entry, so
  every gain stays an FMU parameter) over the native runtime, FMI 2.0 or 3.0; it loads in
  any FMI host without Python. ``resources/controller.npz`` describes the law for
  ``avis check-controller``.
* ``pythonfmu``: FMI 2.0, self-contained (hashed embedded copies of
  :mod:`avis.controllers.laws` and the slave template, plus ``controller.npz``); the host
  must provide Python with numpy and scipy.

:func:`build_python_controller_fmu` packages a controller a user writes in Python (a
pythonfmu ``Fmi2Slave``), with units and the ModelStructure completed so that it
validates.

Example
-------
>>> from avis.physics import TableModel, reference_table           # doctest: +SKIP
>>> from avis.controllers.design import siso_design                # doctest: +SKIP
>>> build_controller_fmu(siso_design(TableModel(reference_table())))  # doctest: +SKIP
PosixPath('dist/SisoController.fmu')
"""

from __future__ import annotations

import hashlib
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from avis.build_scripts.build_plant import stage_slave_module
from avis.build_scripts.model_description import finalize_model_description, read_model_description_xml
from avis.build_scripts.native import NativeModelSpec, NativeVariable, build_native_fmu
from avis.build_scripts.pythonfmu_build import build_with_pythonfmu
from avis.errors import ControllerBuildError, ControllerDimensionError, ControllerFileError
from avis.physics import COORDINATE_UNITS
from avis.physics.descriptor import Descriptor
from avis.physics.files import atomic_write

from . import controller_slave, laws
from .contract import CONTROLLER_INPUTS, CONTROLLER_OUTPUTS
from .controller_slave import CONTROLLER_RESOURCE
from .design import MimoDesign, PassiveDesign, SisoDesign
from .systems import load_matrices, tf_matrices

__all__ = ["ControllerBuildError", "ControllerFileError", "ControllerDimensionError",
           "ControllerSpec", "controller_spec", "system_matrices", "load_matrices",
           "build_controller_fmu", "build_python_controller_fmu", "native_spec",
           "default_controller_path", "DEFAULT_MODEL_NAMES", "BACKENDS"]

#: modelName (= modelIdentifier) of each kind; the default FMU is dist/<name>.fmu.
DEFAULT_MODEL_NAMES = {"passive": "PassiveController", "siso": "SisoController",
                       "mimo": "MimoController", "lti": "LtiController"}

BACKENDS = ("native", "pythonfmu")

_LAWS_LINE = re.compile(r'^LAWS_MODULE = "avis\.controllers\.laws".*$', re.MULTILINE)
_CLASS_LINE = re.compile(r"^class ControllerSlave\(Fmi2Slave\):$", re.MULTILINE)
_DEFAULT_LABEL = re.compile(r"^[uy]\[\d+\]$")
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass
class ControllerSpec:
    """Everything a controller FMU carries: kind, names, parameters, law data."""

    kind: str
    model_name: str
    description: str
    inputs: list[str]
    outputs: list[str]
    parameters: list[tuple[str, str, str]] = field(default_factory=list)  # name, unit, text
    parameter_values: list[float] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)

    def matrices(self) -> laws.Matrices:
        """The continuous law (Ac, Bc, Cc, Dc) at the default parameter values."""
        values = dict(zip((p[0] for p in self.parameters), self.parameter_values))
        return laws.matrices_from_parameters(self.kind, values, self.data,
                                             len(self.inputs), len(self.outputs))

    def units(self) -> dict[str, str]:
        units = {n: "m/s2" for n in self.inputs}
        units.update({n: "V" for n in self.outputs})
        units.update({name: unit for name, unit, _ in self.parameters})
        return units

    def to_npz(self, path: Path) -> None:
        arrays: dict[str, Any] = {
            "kind": np.array(self.kind), "description": np.array(self.description),
            "inputs": np.array(self.inputs), "outputs": np.array(self.outputs)}
        if self.parameters:
            arrays["parameter_names"] = np.array([p[0] for p in self.parameters])
            arrays["parameter_units"] = np.array([p[1] for p in self.parameters])
            arrays["parameter_descriptions"] = np.array([p[2] for p in self.parameters])
            arrays["parameter_values"] = np.array(self.parameter_values, dtype=float)
        for key, value in self.data.items():
            arrays[key] = np.asarray(value)
        np.savez(path, **arrays)


# ----------------------------------------------------------------------------- sources
def _check_contract(inputs: list[str], outputs: list[str], what: str) -> None:
    problems = []
    for label, got, want in (("inputs", inputs, CONTROLLER_INPUTS),
                             ("outputs", outputs, CONTROLLER_OUTPUTS)):
        if len(got) != len(want):
            problems.append(f"{len(got)} {label}, the contract needs {len(want)} "
                            f"({', '.join(want)})")
        elif sorted(got) != sorted(want):
            problems.append(f"{label} {', '.join(got)} are not the contract's "
                            f"{', '.join(want)}")
    if problems:
        raise ControllerDimensionError(f"{what}: " + "; ".join(problems))


def _state_units(n: int) -> list[str]:
    if n != 2 * len(COORDINATE_UNITS):
        raise ControllerBuildError(f"MIMO design model has {n} states; the avis table "
                                   f"model has {2 * len(COORDINATE_UNITS)}")
    return list(COORDINATE_UNITS) + [f"{u}/s" for u in COORDINATE_UNITS]


def _gain_design_spec(design, kind: str, name: str | None, what: str, description: str,
                      parameter_names: Callable[[], list], arrays) -> ControllerSpec:
    """The spec of a design whose gains are FMU parameters (SISO, MIMO): the contract's
    accelerometers in, the actuators' voltages out (checked first), the parameters
    ``parameter_names()`` with the design's values."""
    inputs = list(design.accelerometers)
    outputs = [f"v_{a}" for a in design.actuators]
    _check_contract(inputs, outputs, what)
    parameters = parameter_names()
    values = design.parameters()
    return ControllerSpec(kind, name or DEFAULT_MODEL_NAMES[kind], description, inputs, outputs,
                          parameters, [values[p[0]] for p in parameters], arrays)


def _from_design(design, name: str | None) -> ControllerSpec:
    if isinstance(design, PassiveDesign):
        inputs, outputs = list(design.inputs), list(design.outputs)
        _check_contract(inputs, outputs, "passive design")
        return ControllerSpec("passive", name or DEFAULT_MODEL_NAMES["passive"],
                              "Passive controller: every actuator voltage is zero",
                              inputs, outputs)
    if isinstance(design, SisoDesign):
        return _gain_design_spec(
            design, "siso", name, "SISO design",
            "Decentralized sky-hook PD controller: v_r = -(kp_r + kd_r s)/(s + wc)^2 a_r "
            "on the collocated accelerometer of each actuator",
            lambda: laws.siso_parameter_names(design.actuators),
            {"actuators": np.array(design.actuators)})
    if isinstance(design, MimoDesign):
        return _gain_design_spec(
            design, "mimo", name, "MIMO design",
            "Observer-based state feedback v = -K xhat, full-order observer (gain L) "
            "from the eight accelerometers on the table's design model",
            lambda: laws.mimo_parameter_names(_state_units(design.A.shape[0]),
                                              len(design.actuators), len(design.accelerometers)),
            {"A": design.A, "B": design.B, "C": design.C, "D": design.D})
    raise TypeError(f"not a controller design: {type(design).__name__}")


def system_matrices(system) -> tuple[laws.Matrices, list[str] | None, list[str] | None]:
    """(A, B, C, D), input labels and output labels of a continuous-time python-control
    StateSpace or TransferFunction (labels None when python-control's defaults).

    A MIMO transfer function is realised entry by entry, without slycot
    (:func:`avis.controllers.systems.tf_matrices`: exact, not minimal).
    """
    import control as ct

    if system.isdtime(strict=True):
        raise ControllerBuildError(
            f"the system is discrete-time (dt = {system.dt}); a controller FMU needs a "
            "continuous-time law (it is discretised exactly for the master's step). "
            "Neither python-control (sample_system / c2d go continuous to discrete only) nor "
            "scipy (cont2discrete) converts back; avis.controllers.systems.zoh_to_continuous "
            "inverts a zero-order-hold discretisation exactly")
    if isinstance(system, ct.TransferFunction) and (system.ninputs > 1 or system.noutputs > 1):
        matrices = tf_matrices(system)
    elif isinstance(system, (ct.StateSpace, ct.TransferFunction)):
        ss = ct.ss(system)
        matrices = tuple(np.asarray(x, dtype=float) for x in (ss.A, ss.B, ss.C, ss.D))
    else:
        raise TypeError(f"not a python-control system: {type(system).__name__}")

    def labels(names):
        names = list(names)
        return None if all(_DEFAULT_LABEL.match(n) for n in names) else names

    return matrices, labels(system.input_labels), labels(system.output_labels)


def _from_matrices(matrices, inputs, outputs, what: str, name: str | None) -> ControllerSpec:
    try:
        A, B, C, D = laws.lti_matrices(*matrices)
    except laws.LawError as exc:
        raise ControllerBuildError(f"{what}: {exc}") from None
    p, m = D.shape
    if (p, m) == (1, 1):
        raise ControllerDimensionError(
            f"{what}: a 1x1 system is one channel; the contract needs {len(CONTROLLER_INPUTS)} "
            f"inputs and {len(CONTROLLER_OUTPUTS)} outputs. For a decentralised law (each "
            "actuator driven from its own accelerometer) put one copy per actuator on the "
            "diagonal: control.append(*[law] * 8) maps acc1 .. acc8 to v_A1 .. v_A8 in order")
    inputs = list(CONTROLLER_INPUTS) if inputs is None and m == len(CONTROLLER_INPUTS) else inputs
    outputs = (list(CONTROLLER_OUTPUTS) if outputs is None and p == len(CONTROLLER_OUTPUTS)
               else outputs)
    _check_contract(inputs or [f"u[{j}]" for j in range(m)],
                    outputs or [f"y[{i}]" for i in range(p)], what)
    # Store in contract order, permuting columns/rows of named systems.
    col = [inputs.index(n) for n in CONTROLLER_INPUTS]
    row = [outputs.index(n) for n in CONTROLLER_OUTPUTS]
    return ControllerSpec(
        "lti", name or DEFAULT_MODEL_NAMES["lti"],
        f"Generic LTI controller ({A.shape[0]} states) from {what}",
        list(CONTROLLER_INPUTS), list(CONTROLLER_OUTPUTS),
        data={"A": A, "B": B[:, col], "C": C[row, :], "D": D[np.ix_(row, col)]})


def controller_spec(design_or_system, name: str | None = None) -> ControllerSpec:
    """What :func:`build_controller_fmu` puts in the FMU, without building it."""
    if name is not None and not _IDENTIFIER.match(name):
        raise ControllerBuildError(f"name {name!r} must be an identifier (letters, digits, "
                                   "underscores): it becomes the FMU's modelIdentifier")
    obj = design_or_system
    if isinstance(obj, (str, Path)):
        matrices, inputs, outputs = load_matrices(obj)
        return _from_matrices(matrices, inputs, outputs, f"{Path(obj).name}", name)
    module = type(obj).__module__
    if module.startswith("control"):
        matrices, inputs, outputs = system_matrices(obj)
        return _from_matrices(matrices, inputs, outputs, f"a {type(obj).__name__}", name)
    if module.startswith(("avis.controllers", "controllers")):
        return _from_design(obj, name)
    raise TypeError("build_controller_fmu takes a design from avis.controllers.design, a "
                    "control.StateSpace or TransferFunction, or the path of an .npz or .mat "
                    f"file; got {type(obj).__name__}")


# ----------------------------------------------------------------------------- build
def stage_controller_sources(staging: Path, spec: ControllerSpec) -> tuple[Path, list[Path]]:
    """Write the slave script (class renamed, laws module rewritten), the embedded laws
    module and controller.npz into ``staging``; return the script and project files."""

    laws_source = Path(laws.__file__).read_bytes()
    laws_module = f"avis_controller_laws_{hashlib.sha256(laws_source).hexdigest()[:8]}"
    (staging / f"{laws_module}.py").write_bytes(laws_source)

    script = stage_slave_module(
        staging, Path(controller_slave.__file__), "avis_controller",
        [(_LAWS_LINE, f'LAWS_MODULE = "{laws_module}"  # embedded copy of avis.controllers.laws',
          "LAWS_MODULE"),
         (_CLASS_LINE, f"class {spec.model_name}(Fmi2Slave):",
          "'class ControllerSlave(Fmi2Slave):'")])

    resource = staging / controller_slave.CONTROLLER_RESOURCE
    spec.to_npz(resource)
    return script, [staging / f"{laws_module}.py", resource]


def default_controller_path(model_name: str, fmi_version: int = 2) -> Path:
    """dist/<name>.fmu (FMI 2) or dist/<name>_fmi3.fmu (FMI 3)."""
    return Path("dist") / (f"{model_name}.fmu" if fmi_version == 2 else f"{model_name}_fmi3.fmu")


def native_spec(spec: ControllerSpec):
    """The NativeModelSpec of a controller: its law's descriptor form, its parameters
    (``wc`` positive, every other gain finite) and the contract's variables."""

    names = [p[0] for p in spec.parameters]
    defaults = dict(zip(names, map(float, spec.parameter_values)))
    n_in, n_out = len(spec.inputs), len(spec.outputs)

    def descriptor(values):
        blocks = laws.descriptor_from_parameters(spec.kind, {**defaults, **dict(values)},
                                                 spec.data, n_in, n_out)
        n, m = blocks["A_xx"].shape[0], blocks["A_aa"].shape[0]
        return Descriptor(E=np.eye(n), **blocks, F_x=np.zeros((n, 0)), F_a=np.zeros((m, 0)),
                          F_y=np.zeros((n_out, 0)), J_x=np.zeros((0, n)),
                          J_u=np.zeros((0, n_in)), contact_force=np.zeros(0),
                          contact_scale=np.zeros(0), delay=np.zeros(1),
                          input_names=tuple(spec.inputs), output_names=tuple(spec.outputs))

    variables = ([NativeVariable(a, "input", "m/s2", f"accelerometer {a} (m/s2)")
                  for a in spec.inputs]
                 + [NativeVariable(v, "output", "V", f"voltage command {v} (V)")
                    for v in spec.outputs]
                 + [NativeVariable(name, "parameter", unit, text, defaults[name],
                                   "positive" if name == "wc" else "finite")
                    for name, unit, text in spec.parameters])
    return NativeModelSpec(spec.model_name, spec.description, tuple(variables), descriptor,
                           kind=f"controller:{spec.kind}")


def build_controller_fmu(design_or_system, dest: str | Path | None = None, *,
                         name: str | None = None, backend: str = "native",
                         fmi_version: int = 2, cross: bool | None = None) -> Path:
    """Build a controller FMU; returns the path of the .fmu written.

    Parameters
    ----------
    design_or_system : a PassiveDesign, SisoDesign or MimoDesign; a continuous-time
        ``control.StateSpace`` or ``control.TransferFunction``; or the path of an .npz
        (A, B, C, D, optional input_names/output_names) or .mat file (A, B, C, D).
        Unnamed systems must have 8 inputs and 8 outputs, taken in contract order
        (acc1 .. acc8 -> v_A1 .. v_A8); named ones are reordered to it.
    dest : the .fmu path; default :func:`default_controller_path`.
    name : modelName and modelIdentifier (an identifier); default by kind:
        PassiveController, SisoController, MimoController, LtiController.
    backend : ``native`` (default; FMI 2 or 3) or ``pythonfmu`` (FMI 2).
    fmi_version : 2 or 3 (native only).
    cross : native: also Windows and macOS binaries (default: when ziglang is installed).

    Raises :class:`ControllerFileError` (bad file: names the file and field),
    :class:`ControllerDimensionError` (inputs/outputs vs the contract),
    :class:`ControllerBuildError` (other), ``TypeError`` (unsupported object), and
    ``avis.build_scripts.model_description.ModelDescriptionError`` if fmpy's validator
    rejects the result.
    """
    if backend not in BACKENDS:
        raise ControllerBuildError(f"backend must be one of {', '.join(BACKENDS)}, got "
                                   f"{backend!r}")
    if fmi_version not in (2, 3):
        raise ControllerBuildError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    if backend == "pythonfmu" and fmi_version != 2:
        raise ControllerBuildError("the pythonfmu backend builds FMI 2.0 only; use the "
                                   "native backend for FMI 3.0")
    spec = controller_spec(design_or_system, name)
    spec.matrices()  # the law must build from the defaults before anything is written
    dest = default_controller_path(spec.model_name, fmi_version) if dest is None else Path(dest)
    if dest.suffix != ".fmu":
        raise ValueError(f"dest must be a .fmu file path, got {str(dest)!r}")
    dest.parent.mkdir(parents=True, exist_ok=True)
    if backend == "native":
        with tempfile.TemporaryDirectory(prefix="avis_controller_") as tmp:
            law = Path(tmp) / CONTROLLER_RESOURCE
            spec.to_npz(law)
            return build_native_fmu(native_spec(spec), dest, fmi_version=fmi_version,
                                    cross=cross,
                                    resources={CONTROLLER_RESOURCE: law.read_bytes()}).path

    with tempfile.TemporaryDirectory(prefix="avis_controller_") as tmp:
        staging = Path(tmp) / "staging"
        staging.mkdir()
        script, project_files = stage_controller_sources(staging, spec)
        fmu = build_with_pythonfmu(script, Path(tmp) / dest.name, project_files,
                                   ("avis_controller_",))
        finalize_model_description(
            fmu, units=spec.units(),
            # Outputs change only in doStep (held-input rule), so none depends directly
            # on an input at a communication point: no algebraic loop with the plant.
            output_dependencies={n: () for n in spec.outputs})
        return atomic_write(dest, lambda target: shutil.copyfile(fmu, target))


def build_python_controller_fmu(script: str | Path, dest: str | Path | None = None,
                                project_files: tuple[str | Path, ...] = ()) -> Path:
    """Package a controller written in Python: ``script`` defines one pythonfmu
    ``Fmi2Slave`` subclass with the contract's inputs and outputs (see
    docs/controller-contract.md; it must follow the held-input rule: outputs change only
    in ``do_step``). The model description gets the contract's units (m/s2, V), outputs
    without direct feedthrough (``dependencies=""``) and InitialUnknowns, and must then
    pass fmpy's validator. The FMU needs Python in the host (pythonfmu). ``dest``
    defaults to dist/<class name>.fmu."""

    script = Path(script)
    if not script.is_file():
        raise ControllerFileError(f"{script}: no such file")
    with tempfile.TemporaryDirectory(prefix="avis_python_controller_") as tmp:
        out_dir = Path(tmp)
        try:
            built = build_with_pythonfmu(script, out_dir, [Path(p) for p in project_files],
                                         (script.stem,))
        except Exception as exc:  # noqa: BLE001 - pythonfmu reports anything wrong in the script
            raise ControllerFileError(f"{script}: pythonfmu could not build it: {exc}") from None
        root = read_model_description_xml(built)
        variables = {sv.get("name"): sv.get("causality")
                     for sv in root.find("ModelVariables").findall("ScalarVariable")}
        inputs = [n for n, c in variables.items() if c == "input"]
        outputs = [n for n, c in variables.items() if c == "output"]
        _check_contract(sorted(set(inputs) & set(CONTROLLER_INPUTS)) if len(inputs) >= 8
                        else inputs, sorted(set(outputs) & set(CONTROLLER_OUTPUTS))
                        if len(outputs) >= 8 else outputs, str(script))
        units = {n: "m/s2" for n in inputs if n in CONTROLLER_INPUTS}
        units.update({n: "V" for n in outputs if n in CONTROLLER_OUTPUTS})
        finalize_model_description(built, units=units,
                                   output_dependencies={n: () for n in outputs})
        dest = Path("dist") / built.name if dest is None else Path(dest)
        return atomic_write(dest, lambda target: shutil.copyfile(built, target))
