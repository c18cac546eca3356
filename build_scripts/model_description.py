"""Finish the modelDescription.xml that pythonfmu writes, so that the FMU validates.

pythonfmu 0.7 writes no units, no InitialUnknowns and output entries without
dependencies. :func:`finalize_model_description` adds them to a built .fmu in place
and checks the result with ``fmpy.validation.validate_fmu``. It knows nothing about
the plant: controller FMUs built by avis use it the same way.

Unit names are written in the Modelica/FMI style (``kg.m2``, ``N.m.s/rad``, ``m/s2``)
and each gets a ``BaseUnit`` with its SI exponents, so tools can check connections.
"""

from __future__ import annotations

import os
import re
import tempfile
import zipfile
from pathlib import Path
from typing import Mapping, Sequence
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET
from avis import __version__
from avis.errors import ModelDescriptionError, UnitError

__all__ = ["GENERATION_TOOL", "ModelDescriptionError", "UnitError", "parse_unit",
           "finalize_model_description", "read_model_description_xml"]

MODEL_DESCRIPTION = "modelDescription.xml"
#: First word of the generationTool avis writes ("avis 0.1.0 (PythonFMU 0.7.0)"): the
#: harness runs FMUs that carry it in its own process and every other FMU in a worker.
GENERATION_TOOL = "avis"
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_SYMBOLS: dict[str, dict[str, int]] = {
    **{b: {b: 1} for b in _BASE},
    "N": {"kg": 1, "m": 1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Hz": {"s": -1},
}
_TOKEN = re.compile(r"^([A-Za-z]+)(?:\^?(-?\d+))?$")
# Children of fmiModelDescription in the order the FMI 2.0 schema requires.
_ORDER = ("ModelExchange", "CoSimulation", "UnitDefinitions", "TypeDefinitions",
          "LogCategories", "DefaultExperiment", "VendorAnnotations", "ModelVariables",
          "ModelStructure")


def parse_unit(unit: str) -> tuple[str, dict[str, int]]:
    """Canonical FMI name and SI base exponents of a unit string.

    Accepts products separated by spaces or dots, powers as ``m^2`` or ``m2`` and one
    ``/``: ``"N m s/rad"`` -> ``("N.m.s/rad", {"kg": 1, "m": 2, "s": -1, "rad": -1})``.

    >>> parse_unit("kg m^2")
    ('kg.m2', {'kg': 1, 'm': 2})
    >>> parse_unit("m/s2")[1]
    {'m': 1, 's': -2}
    """
    if not isinstance(unit, str) or not unit.strip():
        raise UnitError(f"empty unit {unit!r}")
    parts = unit.split("/")
    if len(parts) > 2:
        raise UnitError(f"unit {unit!r}: at most one '/' is allowed")
    exponents: dict[str, int] = {}
    names: list[str] = []
    for sign, part in zip((1, -1), parts):
        tokens = [t for t in re.split(r"[\s.*]+", part.strip()) if t]
        if not tokens:
            raise UnitError(f"unit {unit!r}: empty {'numerator' if sign > 0 else 'denominator'}")
        written = []
        for token in tokens:
            if token == "1" and sign > 0:
                continue
            match = _TOKEN.match(token)
            if match is None or match.group(1) not in _SYMBOLS:
                raise UnitError(f"unit {unit!r}: unknown symbol {token!r} "
                                f"(known: {', '.join(_SYMBOLS)})")
            symbol, power = match.group(1), int(match.group(2) or 1)
            written.append(symbol if power == 1 else f"{symbol}{power}")
            for base, e in _SYMBOLS[symbol].items():
                exponents[base] = exponents.get(base, 0) + sign * power * e
        names.append(".".join(written) or "1")
    exponents = {b: exponents[b] for b in _BASE if exponents.get(b)}
    return "/".join(names), exponents


def read_model_description_xml(fmu_path: str | Path) -> ET.Element:
    """The root element of the modelDescription.xml inside an .fmu."""
    with zipfile.ZipFile(fmu_path) as zf:
        return ET.fromstring(zf.read(MODEL_DESCRIPTION))


def finalize_model_description(
        fmu_path: str | Path,
        units: Mapping[str, str] | None = None,
        *,
        descriptions: Mapping[str, str] | None = None,
        output_dependencies: Mapping[str, Sequence[str]] | None = None,
        validate: bool = True) -> Path:
    """Complete the modelDescription.xml of a pythonfmu-built FMU, in place.

    Parameters
    ----------
    fmu_path : path of the .fmu to rewrite.
    units : variable name -> unit (e.g. ``{"acc1": "m/s2", "ks": "N/m"}``). Each unit
        is written under its canonical name (:func:`parse_unit`) on the variable's
        ``<Real>`` and once in ``UnitDefinitions`` with its SI base exponents.
    descriptions : variable name -> description, replacing what the slave gave.
    output_dependencies : output name -> the inputs (names) it depends on directly at
        a communication point; ``()`` means no direct feedthrough. Outputs not listed
        get no ``dependencies`` attribute, which FMI reads as "may depend on every
        input" (always correct, but forces masters to assume feedthrough).
    validate : run ``fmpy.validation.validate_fmu`` on the result and raise
        :class:`ModelDescriptionError` listing every problem.

    ``ModelStructure`` is rebuilt: ``Outputs`` has one entry per output, in variable
    order; ``InitialUnknowns`` lists the outputs whose ``initial`` is calculated or
    approx (pythonfmu's outputs default to calculated) and every calculatedParameter,
    without ``dependencies`` (they may depend on every known). Unknown variable names
    raise ``KeyError``; a bad unit raises :class:`UnitError`. Returns ``fmu_path``.
    ``generationTool`` becomes ``"avis <version> (<what was there>)"`` (:data:`GENERATION_TOOL`),
    which is how the harness recognises an FMU avis built.
    """
    fmu_path = Path(fmu_path)
    root = read_model_description_xml(fmu_path)
    tool = root.get("generationTool") or "unknown"
    if not tool.startswith(GENERATION_TOOL + " "):
        root.set("generationTool", f"{GENERATION_TOOL} {__version__} ({tool})")
    variables = root.find("ModelVariables")
    if variables is None:
        raise ModelDescriptionError(fmu_path, ["no ModelVariables element"])
    scalars = list(variables.findall("ScalarVariable"))
    by_name = {sv.get("name"): sv for sv in scalars}
    index = {sv.get("name"): i + 1 for i, sv in enumerate(scalars)}

    def lookup(name: str, what: str) -> ET.Element:
        if name not in by_name:
            raise KeyError(f"{what}: no variable named {name!r} in {fmu_path.name}")
        return by_name[name]

    for name, text in (descriptions or {}).items():
        lookup(name, "descriptions").set("description", text)

    unit_defs: dict[str, dict[str, int]] = {}
    for name, unit in (units or {}).items():
        sv = lookup(name, "units")
        real = sv.find("Real")
        if real is None:
            raise UnitError(f"variable {name!r} is not a Real; only Reals carry units")
        canonical, exponents = parse_unit(unit)
        unit_defs[canonical] = exponents
        real.set("unit", canonical)

    old = root.find("UnitDefinitions")
    if old is not None:
        root.remove(old)
    if unit_defs:
        defs = ET.Element("UnitDefinitions")
        for canonical in sorted(unit_defs):
            u = ET.SubElement(defs, "Unit", name=canonical)
            ET.SubElement(u, "BaseUnit", {b: str(e) for b, e in unit_defs[canonical].items()})
        root.append(defs)

    old = root.find("ModelStructure")
    if old is not None:
        root.remove(old)
    structure = ET.Element("ModelStructure")
    outputs = [sv for sv in scalars if sv.get("causality") == "output"]
    deps = dict(output_dependencies or {})
    for name in deps:
        if lookup(name, "output_dependencies").get("causality") != "output":
            raise KeyError(f"output_dependencies: {name!r} is not an output")
    if outputs:
        node = ET.SubElement(structure, "Outputs")
        for sv in outputs:
            attrib = {"index": str(index[sv.get("name")])}
            if sv.get("name") in deps:
                attrib["dependencies"] = " ".join(
                    str(index[lookup(n, "output_dependencies").get("name")])
                    for n in deps[sv.get("name")])
            ET.SubElement(node, "Unknown", attrib)
    initial = [sv for sv in scalars
               if (sv.get("causality") == "output" and sv.get("initial", "calculated")
                   in ("calculated", "approx"))
               or sv.get("causality") == "calculatedParameter"]
    if initial:
        node = ET.SubElement(structure, "InitialUnknowns")
        for sv in initial:
            ET.SubElement(node, "Unknown", index=str(index[sv.get("name")]))
    root.append(structure)

    children = sorted(list(root), key=lambda e: _ORDER.index(e.tag) if e.tag in _ORDER else 99)
    for child in list(root):
        root.remove(child)
    root.extend(children)

    _replace_in_zip(fmu_path, MODEL_DESCRIPTION, _pretty_xml(root))
    if validate:
        from fmpy.validation import validate_fmu  # lazy: fmpy is only needed here

        problems = validate_fmu(str(fmu_path))
        if problems:
            raise ModelDescriptionError(fmu_path, problems)
    return fmu_path


def _pretty_xml(root: ET.Element) -> bytes:
    for element in root.iter():  # drop the whitespace of the pretty-printed input
        if element.text is not None and not element.text.strip():
            element.text = None
        if element.tail is not None and not element.tail.strip():
            element.tail = None
    return parseString(ET.tostring(root, encoding="UTF-8")).toprettyxml(indent="  ",
                                                                       encoding="UTF-8")


def _replace_in_zip(zip_path: Path, member: str, data: bytes) -> None:
    """Rewrite one member of a zip file (zipfile cannot replace in place)."""
    fd, tmp = tempfile.mkstemp(suffix=".fmu", dir=zip_path.parent)
    os.close(fd)
    try:
        with zipfile.ZipFile(zip_path) as src, \
                zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                if info.filename != member:
                    dst.writestr(info, src.read(info.filename))
            dst.writestr(member, data)
        os.replace(tmp, zip_path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
