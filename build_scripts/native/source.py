"""The floor-motion source FMU: base motion samples compiled into a native co-simulation FMU.

A closed loop's floor is an external input of the avis master; SSP 1.0 cannot carry one.
This FMU carries it instead: put beside the plant in a .ssp (``avis.harness.floor_source``),
any SSP importer (libcosim, OMSimulator) runs the disturbed loop from the archive alone.

Outputs (no inputs, no parameters, no direct feedthrough): the plant's base inputs by the
same names and units, ``base_x`` .. ``base_phi_z`` (m, rad) and ``base_x_dot`` ..
``base_phi_z_dot`` (m/s, rad/s), value references 0..11 in that order. Sample k is at
``t_k = t0 + k h``. At a communication point ``t`` (fmu_src/native/avis_source.h):

* on the grid (``|t - t_k| <= grid_tolerance * h``, default 1e-6 h: 1 ns at 1 ms, what a
  host with an integer-nanosecond clock needs): exactly the samples of row k, as compiled
  in (each number written as a C99 hexadecimal literal: no decimal rounding anywhere);
* between t_k and t_k+1, ``off_grid="ramp"`` (default): ``position_k + (t - t_k) rate_k``
  and ``rate_k``, the ramp a plant holding row k sees (with secant rates: the piecewise-
  linear interpolant of the positions and its slope); ``off_grid="error"``: fmi2Error /
  fmi3Error with a message naming t and the two samples around it;
* before t0 or after the last sample: an error naming t and the record's span.

``canHandleVariableCommunicationStepSize`` is true with ``off_grid="ramp"``, false with
``"error"`` (only steps that land on the grid are accepted). The samples are compiled in,
so the binary reads no resource (no ``fmuResourceLocation`` URI to decode);
``resources/floor_motion.json`` only records where they came from (and avis's API puts
the motion itself beside it, to read it back exactly). The DefaultExperiment
is the record: start t0, stop the last sample, step h.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

import numpy as np

from avis import __version__
from avis.errors import InputError
from avis.physics.rigid_body import COORDINATE_UNITS, COORDINATES

from ..model_description import parse_unit
from .codegen import c_string
from .fmu import assemble_fmu, co_simulation, fmi_token

__all__ = ["FloorSourceSpec", "SourceBuild", "build_floor_source_fmu", "source_output_names",
           "OFF_GRID", "INITIALIZATION", "DEFAULT_SOURCE_IDENTIFIER"]

OFF_GRID = ("ramp", "error")
INITIALIZATION = ("zero", "first-sample")
DEFAULT_SOURCE_IDENTIFIER = "FloorMotion"
_RATE_UNITS = {"m": "m/s", "rad": "rad/s"}
# The source core and its component for the FMI layer all native FMUs share
_RUNTIME = ("avis_source.h", "avis_source.c", "avis_source_fmu.c")
_DESCRIPTION = ("Floor (base) motion source: the six base coordinates and their rates, sampled "
                "on a uniform grid and compiled in; outputs named as the isolation table's "
                "base inputs")


def source_output_names() -> list[str]:
    """The outputs in value-reference order: ``base_x`` .. ``base_phi_z``, then the rates."""
    return [f"base_{c}" for c in COORDINATES] + [f"base_{c}_dot" for c in COORDINATES]


@dataclass(frozen=True)
class FloorSourceSpec:
    """What a floor-motion source FMU plays back.

    ``position`` (n, 6) in m and rad and ``rate`` (n, 6) in m/s and rad/s, row k at
    ``start_time + k * step`` (s); ``rate_kind`` says what the rate is (``"secant"``: the
    slope to the next sample; ``"exact"``: the motion's derivative) for the documentation;
    ``off_grid`` see the module docstring; ``metadata`` (JSON) goes into
    resources/floor_motion.json and the description.
    """

    start_time: float
    step: float
    position: np.ndarray = field(repr=False)
    rate: np.ndarray = field(repr=False)
    rate_kind: str = "secant"
    off_grid: str = "ramp"
    grid_tolerance: float = 1e-6
    initialization: str = "zero"
    model_identifier: str = DEFAULT_SOURCE_IDENTIFIER
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        position = np.array(self.position, dtype=float)
        rate = np.array(self.rate, dtype=float)
        problems = []
        if not (np.isfinite(self.start_time) and np.isfinite(self.step) and self.step > 0):
            problems.append(f"start_time {self.start_time!r} s must be finite and step "
                            f"{self.step!r} s positive")
        for name, array in (("position", position), ("rate", rate)):
            if array.ndim != 2 or array.shape[1] != 6 or array.shape[0] < 2:
                problems.append(f"{name} must have shape (n >= 2, 6), got {array.shape}")
            elif not np.all(np.isfinite(array)):
                problems.append(f"{name} has non-finite values")
        if not problems and position.shape != rate.shape:
            problems.append(f"position {position.shape} and rate {rate.shape} differ in shape")
        if self.off_grid not in OFF_GRID:
            problems.append(f"off_grid {self.off_grid!r} must be one of {', '.join(OFF_GRID)}")
        if self.initialization not in INITIALIZATION:
            problems.append(f"initialization {self.initialization!r} must be one of "
                            f"{', '.join(INITIALIZATION)}")
        if self.rate_kind not in ("secant", "exact"):
            problems.append(f"rate_kind {self.rate_kind!r} must be secant or exact")
        if not (0 < self.grid_tolerance < 0.5):
            problems.append(f"grid_tolerance {self.grid_tolerance!r} must be in (0, 0.5) "
                            "(a fraction of the step)")
        if not self.model_identifier.isidentifier() or not self.model_identifier.isascii():
            problems.append(f"model_identifier {self.model_identifier!r} must be an ASCII C "
                            "identifier")
        if problems:
            raise InputError("floor source: " + "; ".join(problems))
        for array in (position, rate):
            array.setflags(write=False)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "rate", rate)
        object.__setattr__(self, "metadata", json.loads(json.dumps(self.metadata)))

    @property
    def n_samples(self) -> int:
        return int(self.position.shape[0])

    @property
    def stop_time(self) -> float:
        """The time of the last sample (s)."""
        return float(self.start_time + (self.n_samples - 1) * self.step)

    def moved(self) -> list[int]:
        """The coordinates (0..5) with a non-zero position or rate sample."""
        return [j for j in range(6) if np.any(self.position[:, j]) or np.any(self.rate[:, j])]


@dataclass(frozen=True)
class SourceBuild:
    """What :func:`build_floor_source_fmu` wrote."""

    path: Path
    fmi_version: int
    platforms: tuple[str, ...]
    moved: tuple[str, ...]  # the coordinates whose samples are compiled in


def _hex(x: float) -> str:
    # C99 hexadecimal floating literals are exact: the compiler does no decimal rounding
    return float(x).hex()


def _data_source(spec: FloorSourceSpec, token: str) -> str:
    moved = spec.moved()
    n_moved = len(moved)
    column = [-1] * 12
    for slot, j in enumerate(moved):
        column[j] = slot
        column[6 + j] = n_moved + slot
    rate_of = [6 + j for j in range(6)] + [-1] * 6
    names = source_output_names()
    lines = [f"/* Samples of the avis floor-motion source {spec.model_identifier}: generated by",
             " * avis.build_scripts.native.source; do not edit.",
             f" * {spec.n_samples} samples every {spec.step!r} s from t = {spec.start_time!r} s;"
             f" rates: {spec.rate_kind}; off the grid: {spec.off_grid};"
             f" in initialisation: {spec.initialization}",
             " * moved coordinates: " + (", ".join(COORDINATES[j] for j in moved) or "none")
             + " (the others are zero) */",
             "#include <stddef.h>", "", '#include "avis_source.h"', ""]
    lines.append("static const char *const NAMES[12] = {\n    "
                 + ", ".join(c_string(n) for n in names) + ",\n};")
    lines.append("static const int COLUMN[12] = {" + ", ".join(map(str, column)) + "};")
    lines.append("static const int RATE_OF[12] = {" + ", ".join(map(str, rate_of)) + "};")
    if n_moved:
        block = np.hstack([spec.position[:, moved], spec.rate[:, moved]])
        body = ",\n".join("    " + ", ".join(_hex(v) for v in row) for row in block.tolist())
        lines.append(f"static const double SAMPLES[{block.size}] = {{\n{body},\n}};")
        samples = "SAMPLES"
    else:
        samples = "NULL"
    lines.append(f"""
const avis_source_data AVIS_SOURCE = {{
    {c_string(spec.model_identifier)},
    {c_string(token)},
    {_hex(spec.start_time)}, {_hex(spec.step)},
    {spec.n_samples}, 12, NAMES, COLUMN, RATE_OF,
    {2 * n_moved}, {samples},
    {'AVIS_SOURCE_RAMP' if spec.off_grid == 'ramp' else 'AVIS_SOURCE_REFUSE'},
    {_hex(spec.grid_tolerance)},
    {'AVIS_SOURCE_INIT_ZERO' if spec.initialization == 'zero' else 'AVIS_SOURCE_INIT_SAMPLE'},
}};
""")
    return "\n".join(lines)


def _variables() -> list[tuple[str, str, str]]:
    """(name, unit, description) by value reference."""
    out = []
    for c, u in zip(COORDINATES, COORDINATE_UNITS):
        out.append((f"base_{c}", u, f"floor (base) coordinate {c}: the sample at each grid "
                                    "point, the ramp from the last sample between them"))
    for c, u in zip(COORDINATES, COORDINATE_UNITS):
        out.append((f"base_{c}_dot", _RATE_UNITS[u], f"rate of the floor coordinate {c}: the "
                                                     "sample of the last grid point, held"))
    return out


def _model_description(spec: FloorSourceSpec, version: int, token: str, sources: list[str],
                       description: str) -> bytes:
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0" if version == 2 else "3.0", "modelName": spec.model_identifier,
        ("guid" if version == 2 else "instantiationToken"): token,
        "description": description,
        "generationTool": f"avis {__version__} (native C runtime, sampled source)",
        "variableNamingConvention": "flat"})
    co_simulation(root, version, spec.model_identifier, sources,
                  variable_step=spec.off_grid == "ramp", fmu_state=False)
    variables = _variables()
    units = {}
    for _, unit, _ in variables:
        name, exps = parse_unit(unit)
        units[name] = exps
    defs = ET.SubElement(root, "UnitDefinitions")
    for name, exps in sorted(units.items()):
        u = ET.SubElement(defs, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", {b: str(e) for b, e in exps.items()})
    cats = ET.SubElement(root, "LogCategories")
    ET.SubElement(cats, "Category", name="logStatusError",
                  description="errors: a time outside the record or off its grid (always logged)")
    ET.SubElement(root, "DefaultExperiment", startTime=repr(float(spec.start_time)),
                  stopTime=repr(spec.stop_time), stepSize=repr(float(spec.step)))
    model_variables = ET.SubElement(root, "ModelVariables")
    if version == 3:
        ET.SubElement(model_variables, "Float64", name="time", valueReference=str(len(variables)),
                      causality="independent", variability="continuous",
                      description="Simulation time")
    for vr, (name, unit, text) in enumerate(variables):
        attrs = {"name": name, "valueReference": str(vr), "causality": "output",
                 "variability": "continuous", "description": text}
        if version == 2:
            sv = ET.SubElement(model_variables, "ScalarVariable", attrs)
            ET.SubElement(sv, "Real", unit=parse_unit(unit)[0])
        else:
            ET.SubElement(model_variables, "Float64", {**attrs, "unit": parse_unit(unit)[0]})
    structure = ET.SubElement(root, "ModelStructure")
    if version == 2:  # ModelStructure indices: 1-based positions in ModelVariables
        for group in ("Outputs", "InitialUnknowns"):
            node = ET.SubElement(structure, group)
            for vr in range(len(variables)):
                ET.SubElement(node, "Unknown", index=str(vr + 1), dependencies="")
    else:
        for group in ("Output", "InitialUnknown"):
            for vr in range(len(variables)):
                ET.SubElement(structure, group, valueReference=str(vr), dependencies="")
    return parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(indent="  ",
                                                                       encoding="UTF-8")


def build_floor_source_fmu(spec: FloorSourceSpec, dest: str | Path, *, fmi_version: int = 2,
                           cross: bool | None = None,
                           resources: dict[str, bytes] | None = None) -> SourceBuild:
    """Generate, compile and package the floor-motion source FMU of ``spec`` at ``dest``.

    ``cross``: also Windows and macOS binaries (default: when ziglang is installed, as for
    every native FMU; :func:`~avis.build_scripts.native.compiler.compile_binaries`). The
    FMU passes fmpy's validator (checked), is written atomically and returns a
    :class:`SourceBuild`. ``resources``: more files for resources/ (name -> bytes; the
    binary never reads them), beside floor_motion.json.
    """
    if fmi_version not in (2, 3):
        raise InputError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    dest = Path(dest)
    if dest.suffix != ".fmu":
        raise InputError(f"{dest}: the floor source must be written to a .fmu file")
    draft = _data_source(spec, "TOKEN")
    token = fmi_token(f"{fmi_version}\n{draft}")
    data_source = _data_source(spec, token)
    moved = tuple(COORDINATES[j] for j in spec.moved())
    kind = spec.metadata.get("kind")
    description = (f"{_DESCRIPTION}. {spec.n_samples} samples every {spec.step:g} s from "
                   f"t = {spec.start_time:g} s (moved: {', '.join(moved) or 'none'}; rates: "
                   f"{spec.rate_kind}; off the grid: {spec.off_grid}"
                   + (f"; record: {kind}" if kind else "") + ")")
    record = {"format": "avis-floor-source/1", "start_time_s": spec.start_time,
              "step_s": spec.step, "samples": spec.n_samples, "stop_time_s": spec.stop_time,
              "moved": list(moved), "rate_kind": spec.rate_kind, "off_grid": spec.off_grid,
              "grid_tolerance": spec.grid_tolerance, "initialization": spec.initialization,
              "motion_metadata": spec.metadata}
    binaries = assemble_fmu(
        dest, spec.model_identifier, fmi_version, _RUNTIME, {"source_data.c": data_source},
        lambda sources: _model_description(spec, fmi_version, token, sources, description),
        cross=cross,
        resources={**(resources or {}),
                   "floor_motion.json": (json.dumps(record, indent=2) + "\n").encode()})
    return SourceBuild(dest, fmi_version, tuple(sorted(binaries)), moved)
