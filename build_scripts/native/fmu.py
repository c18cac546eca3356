"""Assemble a native FMU: modelDescription.xml, the C sources, the compiled binaries.

:func:`build_native_fmu` is the generator's one entry point: a NativeModelSpec in, a
validated FMI 2.0 or 3.0 co-simulation FMU out.

* The model is the spec's descriptor, verified affine in the settable parameters
  (:mod:`.affine`); the parameters that are not become ``calculatedParameter`` with
  ``variability="fixed"`` and say so in their description.
* ``sources/`` holds everything needed to rebuild the binary: the runtime
  (fmu_src/native: avis_model.c, avis_step.c, avis_state.c, avis_linalg.c, the model's
  component avis_model_fmu.c, and the FMI layer every native FMU shares: avis_fmu.c and
  the FMI 2 or 3 wrapper fmi2_cs.c / fmi3_cs.c), the generated model data, the FMI
  headers (from fmpy's copy of the standard's headers); FMI 2 lists them in
  ``<SourceFiles>``, FMI 3 in
  ``sources/buildDescription.xml``. Compile with
  ``cc -shared -fPIC -Isources sources/*.c -lm``.
* Binaries: see :mod:`.compiler`.
* The result passes ``fmpy.validation.validate_fmu`` (checked; ModelDescriptionError
  otherwise).
"""

from __future__ import annotations

import hashlib
import shutil
import tempfile
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

from avis import __version__, fmu_src
from avis.errors import ModelDescriptionError
from avis.physics.files import atomic_write

from ..model_description import parse_unit
from .affine import AffineModel, affine_model
from .codegen import model_data_source
from .compiler import compile_binaries
from .spec import NativeModelSpec

__all__ = ["NativeBuild", "build_native_fmu", "runtime_dir", "STRUCTURAL_NOTE",
           "fmu_platforms", "headers_dir", "fmi_token", "build_description", "package_fmu",
           "assemble_fmu", "co_simulation"]

STRUCTURAL_NOTE = "(structural: fixed at build time; rebuild with avis build --table to change it)"
_RUNTIME = ("avis_model.h", "avis_internal.h", "avis_model.c", "avis_step.c", "avis_state.c",
            "avis_linalg.h", "avis_linalg.c", "avis_model_fmu.c")
# The FMI layer every native FMU shares (fmu_src/native/avis_fmu.h), over its component.
_FMI_LAYER = ("avis_fmu.h", "avis_fmu.c")
_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
            3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
_CATEGORIES = (("logStatusError", "errors: bad values, a model that does not build "
                                  "(always logged)"),
               ("logStatusWarning", "warnings"),
               ("logAll", "everything else, e.g. when step matrices are computed"))


@dataclass(frozen=True)
class NativeBuild:
    """What :func:`build_native_fmu` wrote."""

    path: Path
    fmi_version: int
    platforms: tuple[str, ...]
    settable: tuple[str, ...]
    structural: dict[str, str]
    max_affine_error: float


def runtime_dir() -> Path:
    """fmu_src/native: the C runtime installed with the package."""
    return Path(fmu_src.__file__).parent / "native"


def headers_dir() -> Path:
    """The FMI 2 and 3 C headers (fmpy's copy of the standard's)."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def fmi_token(text: str) -> str:
    """A GUID / instantiation token that is a hash of ``text`` (the same FMU, the same token)."""
    return "{" + str(uuid.UUID(hashlib.sha256(text.encode()).hexdigest()[:32])) + "}"


def _number(x: float) -> str:
    return repr(float(x))


def _variable_rows(model: AffineModel):
    """(value reference, variable, causality, variability, initial, description)."""
    for vr, v in enumerate(model.spec.variables):
        if v.name in model.structural:
            yield vr, v, "calculatedParameter", "fixed", "calculated", \
                f"{v.description} = {v.start!r} {STRUCTURAL_NOTE}"
        elif v.causality == "parameter":
            yield vr, v, "parameter", "fixed", "exact", v.description
        elif v.causality == "input":
            yield vr, v, "input", "continuous", None, v.description
        else:
            yield vr, v, "output", "continuous", "calculated", v.description


def _units(model: AffineModel) -> dict[str, dict[str, int]]:
    out = {}
    for v in model.spec.variables:
        if v.unit:
            name, exps = parse_unit(v.unit)
            out[name] = exps
    return dict(sorted(out.items()))


def _common(root: ET.Element, model: AffineModel, version: int) -> None:
    units = _units(model)
    if units:
        defs = ET.SubElement(root, "UnitDefinitions")
        for name, exps in units.items():
            u = ET.SubElement(defs, "Unit", name=name)
            ET.SubElement(u, "BaseUnit", {b: str(e) for b, e in exps.items()})
    cats = ET.SubElement(root, "LogCategories")
    for name, text in _CATEGORIES:
        ET.SubElement(cats, "Category", name=name, description=text)
    ET.SubElement(root, "DefaultExperiment", startTime="0", stopTime=_number(model.spec.stop_time),
                  stepSize=_number(model.spec.step_size))


def _model_description(model: AffineModel, version: int, token: str, sources: list[str],
                       tool: str) -> bytes:
    spec = model.spec
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0" if version == 2 else "3.0", "modelName": spec.model_identifier,
        ("guid" if version == 2 else "instantiationToken"): token,
        "description": spec.description, "generationTool": tool,
        "variableNamingConvention": "flat"})
    co_simulation(root, version, spec.model_identifier, sources, variable_step=True,
                  fmu_state=True)
    _common(root, model, version)
    variables = ET.SubElement(root, "ModelVariables")
    rows = list(_variable_rows(model))
    if version == 3:
        ET.SubElement(variables, "Float64", name="time", valueReference=str(len(rows)),
                      causality="independent", variability="continuous",
                      description="Simulation time")
    for vr, v, causality, variability, initial, text in rows:
        attrs = {"name": v.name, "valueReference": str(vr), "causality": causality,
                 "variability": variability}
        if version == 2 and initial and causality != "output":
            attrs["initial"] = initial
        if version == 3 and initial and causality != "output":
            attrs["initial"] = initial
        attrs["description"] = text
        real = {}
        if causality in ("input", "parameter"):
            real["start"] = _number(v.start)
        if v.unit:
            real["unit"] = parse_unit(v.unit)[0]
        if version == 2:
            sv = ET.SubElement(variables, "ScalarVariable", attrs)
            ET.SubElement(sv, "Real", real)
        else:
            ET.SubElement(variables, "Float64", {**attrs, **real})
    structure = ET.SubElement(root, "ModelStructure")
    outputs = [r for r in rows if r[2] == "output"]
    initial = [r for r in rows if r[2] in ("output", "calculatedParameter")]
    if version == 2:
        # ModelStructure indices are 1-based positions in ModelVariables (= vr + 1).
        node = ET.SubElement(structure, "Outputs")
        for vr, *_ in outputs:
            ET.SubElement(node, "Unknown", index=str(vr + 1), dependencies="")
        node = ET.SubElement(structure, "InitialUnknowns")
        for vr, *_ in initial:
            ET.SubElement(node, "Unknown", index=str(vr + 1))
    else:
        for vr, *_ in outputs:
            ET.SubElement(structure, "Output", valueReference=str(vr), dependencies="")
        for vr, *_ in initial:
            ET.SubElement(structure, "InitialUnknown", valueReference=str(vr))
    return parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(indent="  ",
                                                                       encoding="UTF-8")


def co_simulation(root: ET.Element, version: int, model_identifier: str, sources: list[str], *,
                  variable_step: bool, fmu_state: bool) -> None:
    """The <CoSimulation> element of a native FMU's modelDescription.xml (FMI 2 lists the
    ``sources`` in it; FMI 3 in sources/buildDescription.xml): no input interpolation, no
    output derivatives, no directional derivatives, no event mode; ``variable_step``: any
    communication step size; ``fmu_state``: the FMU state can be got, set and serialised."""
    def flag(on: bool) -> str:
        return "true" if on else "false"

    if version == 2:
        root.set("numberOfEventIndicators", "0")
        cs = ET.SubElement(root, "CoSimulation", {
            "modelIdentifier": model_identifier,
            "canHandleVariableCommunicationStepSize": flag(variable_step),
            "canInterpolateInputs": "false", "maxOutputDerivativeOrder": "0",
            "canNotUseMemoryManagementFunctions": "true",
            "canGetAndSetFMUstate": flag(fmu_state), "canSerializeFMUstate": flag(fmu_state),
            "providesDirectionalDerivative": "false"})
        files = ET.SubElement(cs, "SourceFiles")
        for name in sources:
            ET.SubElement(files, "File", name=name)
    else:
        ET.SubElement(root, "CoSimulation", {
            "modelIdentifier": model_identifier,
            "canHandleVariableCommunicationStepSize": flag(variable_step),
            "canGetAndSetFMUState": flag(fmu_state), "canSerializeFMUState": flag(fmu_state),
            "providesDirectionalDerivatives": "false", "hasEventMode": "false",
            "providesIntermediateUpdate": "false",
            "canReturnEarlyAfterIntermediateUpdate": "false", "maxOutputDerivativeOrder": "0"})


def build_description(model_identifier: str, sources: list[str]) -> bytes:
    """FMI 3's sources/buildDescription.xml for C99 ``sources`` linked with libm."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    bc = ET.SubElement(root, "BuildConfiguration", modelIdentifier=model_identifier)
    files = ET.SubElement(bc, "SourceFileSet", language="C99")
    for name in sources:
        ET.SubElement(files, "SourceFile", name=name)
    ET.SubElement(bc, "Library", name="m", description="the C math library (libm)")
    return parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(indent="  ",
                                                                       encoding="UTF-8")


def fmu_platforms(fmu: str | Path) -> list[str]:
    """The platform folders under binaries/ of an FMU."""
    with zipfile.ZipFile(fmu) as zf:
        return sorted({n.split("/")[1] for n in zf.namelist()
                       if n.startswith("binaries/") and n.count("/") >= 2 and not n.endswith("/")})


def package_fmu(dest: Path, model_description: Path, binaries: dict[str, Path], sources: Path,
                resources: dict[str, bytes] | None = None) -> Path:
    """Zip modelDescription.xml, ``binaries`` ({platform folder: binary}), every file of the
    folder ``sources`` (as sources/) and ``resources`` (name -> bytes, as resources/) into
    ``dest``; fmpy's validator must report nothing (else ModelDescriptionError, dest as it
    was). Written under a unique temporary name beside dest and renamed when valid: a failed
    build leaves dest as it was, and two concurrent builds never write into one file."""
    def write_and_validate(partial: Path) -> None:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.write(model_description, "modelDescription.xml")
            for folder, binary in sorted(binaries.items()):
                zf.write(binary, f"binaries/{folder}/{binary.name}")
            for path in sorted(Path(sources).iterdir()):
                zf.write(path, f"sources/{path.name}")
            for name, data in sorted((resources or {}).items()):
                zf.writestr(f"resources/{name}", data)
        from fmpy.validation import validate_fmu  # lazy: fmpy is only needed here

        problems = validate_fmu(str(partial))
        if problems:
            raise ModelDescriptionError(dest, problems)

    return atomic_write(dest, write_and_validate)


def build_native_fmu(spec: NativeModelSpec, dest: str | Path, *, fmi_version: int = 2,
                     cross: bool | None = None, model: AffineModel | None = None,
                     resources: dict[str, bytes] | None = None) -> NativeBuild:
    """Generate, compile and package a native co-simulation FMU of ``spec``.

    ``cross``: also build Windows and macOS binaries (default: when ziglang is installed).
    ``model``: a precomputed :func:`affine_model` of ``spec`` (FMI 2 and 3 share one).
    ``resources``: files to put under resources/ (name -> bytes), e.g. a controller's law
    for ``avis check-controller``; the binary never reads them.
    """
    if fmi_version not in (2, 3):
        raise ValueError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    dest = Path(dest)
    if dest.suffix != ".fmu":
        raise ValueError(f"dest must be a .fmu file path, got {str(dest)!r}")
    model = affine_model(spec) if model is None else model
    draft = model_data_source(model, "TOKEN")
    token = fmi_token(f"{fmi_version}\n{draft}")
    tool = f"avis {__version__} (native C runtime)"
    binaries = assemble_fmu(
        dest, spec.model_identifier, fmi_version, _RUNTIME,
        {"model_data.c": model_data_source(model, token)},
        lambda sources: _model_description(model, fmi_version, token, sources, tool),
        cross=cross, resources=resources)
    return NativeBuild(dest, fmi_version, tuple(sorted(binaries)), tuple(model.settable),
                       dict(model.structural), model.max_error)


def assemble_fmu(dest: Path, model_identifier: str, fmi_version: int, runtime: Sequence[str],
                 generated: dict[str, str], model_description: Callable[[list[str]], bytes], *,
                 cross: bool | None = None,
                 resources: dict[str, bytes] | None = None) -> dict[str, Path]:
    """Stage, compile and package one native FMU at ``dest``; returns its binaries
    ({platform folder: path}, gone once packaged).

    sources/ gets the component's ``runtime`` files (from fmu_src/native), the shared FMI
    layer and the FMI ``fmi_version`` wrapper, the FMI headers and the ``generated`` files
    (name -> C text); every .c of them is compiled (generated first) and listed, for FMI 3
    in sources/buildDescription.xml. ``model_description(sources)`` gives
    modelDescription.xml for that list; ``resources`` as for :func:`package_fmu`.
    """
    wrapper = f"fmi{fmi_version}_cs.c"
    copied = (*runtime, *_FMI_LAYER, wrapper)
    sources = [n for n in (*generated, *copied) if n.endswith(".c")]
    with tempfile.TemporaryDirectory(prefix="avis_native_") as tmp:
        root = Path(tmp)
        src = root / "sources"
        src.mkdir()
        for name in copied:
            shutil.copyfile(runtime_dir() / name, src / name)
        for name in _HEADERS[fmi_version]:
            shutil.copyfile(headers_dir() / name, src / name)
        for name, text in generated.items():
            (src / name).write_text(text, encoding="utf-8")
        if fmi_version == 3:
            (src / "buildDescription.xml").write_bytes(build_description(model_identifier,
                                                                         sources))
        binaries = compile_binaries([src / s for s in sources], src, model_identifier,
                                    fmi_version, root / "binaries", cross)
        (root / "modelDescription.xml").write_bytes(model_description(sources))
        package_fmu(dest, root / "modelDescription.xml", binaries, src, resources)
    return binaries
