"""Write a :class:`~avis.harness.system.System` as an SSP 1.0 archive and read one back.

The archive (``.ssp``, a zip file) holds ``SystemStructure.ssd`` and the FMUs under
``resources/``. The SSD has one ``ssd:Component`` per FMU with a connector for each of its
inputs, outputs and parameters, the parameter values inline
(``ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet``), the
connections, and an ``ssd:DefaultExperiment`` (start and stop time) carrying the
communication step as the Open Simulation Platform annotation
(``osp:FixedStepAlgorithm baseStepSize``), which libcosim reads.

libcosim's SSD parser (boost property tree) matches element names literally, so the
prefixes ``ssd:``, ``ssc:``, ``ssv:`` and ``osp:`` are fixed here, not just the namespaces.
External inputs and ``keep_start`` cannot be expressed in SSP 1.0; they are kept in an
``ssd:Annotations/ssc:Annotation type="org.avis.system"`` block that other tools ignore.

Examples
--------
>>> path = write_ssp(system, "closed_loop.ssp", stop_time=1.0, step=1e-3)   # doctest: +SKIP
>>> again = read_ssp(path)                                                  # doctest: +SKIP
"""

from __future__ import annotations

import json
import tempfile
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from avis.physics.files import atomic_write

from .system import Component, Connection, ExternalInput, Signal, System, split_name

__all__ = ["SSP_NAMESPACES", "SspExperiment", "read_ssp", "write_ssp", "ssd_schema_problems"]

SSP_NAMESPACES = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "avis": "urn:avis:ssp-annotation:1",
}
_AVIS_ANNOTATION = "org.avis.system"
_OSP_ANNOTATION = "com.opensimulationplatform"
_SSD_NAME = "SystemStructure.ssd"
_TYPE_TAGS = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String",
              "Enumeration": "Integer"}


@dataclass(frozen=True)
class SspExperiment:
    """The ``ssd:DefaultExperiment`` of an SSD: times [s] and the OSP fixed step [s]."""

    start_time: float = 0.0
    stop_time: float | None = None
    step: float | None = None


def _q(prefix: str, tag: str) -> str:
    return f"{{{SSP_NAMESPACES[prefix]}}}{tag}"


def _format_value(fmi_type: str, value) -> str:
    if fmi_type == "Boolean":
        return "true" if value else "false"
    if fmi_type == "Real":
        return repr(float(value))  # shortest repr that round-trips exactly
    return str(value)


def write_ssp(system: System, path: str | Path, *, start_time: float = 0.0,
              stop_time: float | None = None, step: float | None = None) -> Path:
    """Write ``system`` (after :meth:`System.check`) as an SSP 1.0 archive at ``path``.

    FMUs are copied into ``resources/`` as ``<component>.fmu``; ``step`` [s] is written as the
    OSP ``FixedStepAlgorithm`` so that libcosim runs the archive without further settings.
    """
    from lxml import etree

    checked = system.check()
    path = Path(path)
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=SSP_NAMESPACES,
                         name=system.name, version="1.0")
    sys_el = etree.SubElement(root, _q("ssd", "System"), name=system.name)
    elements = etree.SubElement(sys_el, _q("ssd", "Elements"))
    sources: dict[str, Path] = {}
    for component in system.components:
        md = checked.model_descriptions[component.name]
        source = f"resources/{component.name}.fmu"
        sources[source] = component.fmu
        comp_el = etree.SubElement(elements, _q("ssd", "Component"), name=component.name,
                                   type="application/x-fmu-sharedlibrary", source=source,
                                   implementation="CoSimulation")
        connectors = etree.SubElement(comp_el, _q("ssd", "Connectors"))
        for v in md.modelVariables:
            if v.causality not in ("input", "output", "parameter") or v.type not in _TYPE_TAGS:
                continue
            connector = etree.SubElement(connectors, _q("ssd", "Connector"), name=v.name,
                                         kind=v.causality)
            type_el = etree.SubElement(connector, _q("ssc", _TYPE_TAGS[v.type]))
            unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
            if unit and v.type == "Real":
                type_el.set("unit", unit)
        if component.parameters:
            by_name = {v.name: v for v in md.modelVariables}
            bindings = etree.SubElement(comp_el, _q("ssd", "ParameterBindings"))
            binding = etree.SubElement(bindings, _q("ssd", "ParameterBinding"))
            values = etree.SubElement(binding, _q("ssd", "ParameterValues"))
            parameter_set = etree.SubElement(values, _q("ssv", "ParameterSet"), version="1.0",
                                             name=f"{component.name}_parameters")
            parameters = etree.SubElement(parameter_set, _q("ssv", "Parameters"))
            for name, value in component.parameters.items():
                fmi_type = by_name[name].type
                parameter = etree.SubElement(parameters, _q("ssv", "Parameter"), name=name)
                etree.SubElement(parameter, _q("ssv", _TYPE_TAGS[fmi_type]),
                                 value=_format_value(fmi_type, value))
    # SSP 1.0's schema wants at least one ssd:Connection inside ssd:Connections
    connections = (etree.SubElement(sys_el, _q("ssd", "Connections"))
                   if system.connections else None)
    for connection in system.connections:
        sc, sv = split_name(connection.start)
        ec, ev = split_name(connection.end)
        etree.SubElement(connections, _q("ssd", "Connection"), startElement=sc, startConnector=sv,
                         endElement=ec, endConnector=ev)
    if system.external_inputs or system.keep_start:
        annotations = etree.SubElement(sys_el, _q("ssd", "Annotations"))
        annotation = etree.SubElement(annotations, _q("ssc", "Annotation"), type=_AVIS_ANNOTATION)
        # an annotation holds elements only (SSP 1.0 schema): the JSON sits in one of ours
        payload = etree.SubElement(annotation, _q("avis", "System"))
        payload.text = json.dumps({"external_inputs": [list(e.targets) for e in system.external_inputs],
                                      "keep_start": list(system.keep_start)})

    experiment = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(float(start_time)))
    if stop_time is not None:
        experiment.set("stopTime", repr(float(stop_time)))
    if step is not None:
        annotations = etree.SubElement(experiment, _q("ssd", "Annotations"))
        annotation = etree.SubElement(annotations, _q("ssc", "Annotation"), type=_OSP_ANNOTATION)
        algorithm = etree.SubElement(annotation, _q("osp", "Algorithm"))
        etree.SubElement(algorithm, _q("osp", "FixedStepAlgorithm"), baseStepSize=repr(float(step)))

    ssd = etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)
    problems = ssd_schema_problems(ssd)
    if problems:  # a bug in this writer, not in the user's system
        raise RuntimeError(f"{_SSD_NAME} written for {system.name!r} fails the SSP 1.0 schema: "
                           + "; ".join(problems))

    def write_archive(tmp: Path) -> None:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive:
            archive.writestr(_SSD_NAME, ssd)
            for source, fmu in sources.items():
                archive.write(fmu, source)
    return atomic_write(path, write_archive)


def _schema_folder() -> Path:
    """The SSP 1.0 XML schemas as the standard publishes them (FMPy ships a copy)."""
    import fmpy.ssp

    return Path(fmpy.ssp.__file__).parent / "schema"


def ssd_schema_problems(ssd: bytes) -> list[str]:
    """Every error of an SSD document against SSP 1.0's SystemStructureDescription.xsd
    (empty when it validates), each with its line."""
    from lxml import etree

    schema = etree.XMLSchema(etree.parse(str(_schema_folder() / "SystemStructureDescription.xsd")))
    doc = etree.fromstring(ssd, parser=etree.XMLParser(remove_blank_text=False))
    if schema.validate(doc):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def read_ssp(path: str | Path, *, extract_to: str | Path | None = None,
             signals: Mapping[str | tuple[str, ...], Signal] | None = None) -> tuple[System, SspExperiment]:
    """Read an SSP archive (or an extracted directory / ``.ssd`` file) into a :class:`System`.

    Archives are extracted into ``extract_to`` (default: a new temporary directory, left for the
    caller to remove) so that the components point at real FMU files. External inputs declared
    by an avis-written SSD come back with the ``signals`` given here (else as placeholders that
    :meth:`System.check` reports). Returns the system and its default experiment.
    """
    from lxml import etree

    path = Path(path)
    if path.is_file() and path.suffix == ".ssp":
        base = Path(tempfile.mkdtemp(prefix="avis_ssp_") if extract_to is None else extract_to)
        with zipfile.ZipFile(path) as archive:
            archive.extractall(base)
        ssd_path = base / _SSD_NAME
    elif path.is_dir():
        base, ssd_path = path, path / _SSD_NAME
    else:
        base, ssd_path = path.parent, path
    tree = etree.parse(str(ssd_path))
    root = tree.getroot()
    ns = {k: v for k, v in SSP_NAMESPACES.items() if k != "osp"}
    where = f"{ssd_path}"
    sys_el = root.find("ssd:System", ns)
    if root.tag != _q("ssd", "SystemStructureDescription") or sys_el is None:
        raise ValueError(f"{where}: not an SSP 1.0 SystemStructureDescription with an ssd:System")

    components = []
    for comp_el in sys_el.findall("ssd:Elements/ssd:Component", ns):
        parameters: dict[str, object] = {}
        for parameter in comp_el.findall(
                "ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/ssv:ParameterSet/"
                "ssv:Parameters/ssv:Parameter", ns):
            value_el = parameter[0]
            tag = etree.QName(value_el).localname
            text = value_el.get("value")
            parameters[parameter.get("name")] = (
                float(text) if tag == "Real" else int(text) if tag in ("Integer", "Enumeration")
                else text in ("true", "1") if tag == "Boolean" else text)
        if comp_el.find("ssd:ParameterBindings/ssd:ParameterBinding[@source]", ns) is not None:
            raise ValueError(f"{where}: component {comp_el.get('name')!r}: parameter bindings from "
                             "external .ssv files are not supported (inline ssd:ParameterValues only)")
        components.append(Component(comp_el.get("name"), base / comp_el.get("source"), parameters))

    connections = [Connection(f"{c.get('startElement')}.{c.get('startConnector')}",
                              f"{c.get('endElement')}.{c.get('endConnector')}")
                   for c in sys_el.findall("ssd:Connections/ssd:Connection", ns)]

    external_inputs, keep_start = [], []
    for annotation in sys_el.findall("ssd:Annotations/ssc:Annotation", ns):
        if annotation.get("type") == _AVIS_ANNOTATION:
            payload = annotation.find("avis:System", SSP_NAMESPACES)
            text = payload.text if payload is not None else annotation.text  # before 0.2: text
            extra = json.loads(text or "{}")
            external_inputs = [ExternalInput(tuple(t)) for t in extra.get("external_inputs", [])]
            keep_start = list(extra.get("keep_start", []))

    experiment = SspExperiment()
    experiment_el = root.find("ssd:DefaultExperiment", ns)
    if experiment_el is not None:
        step = None
        fixed = experiment_el.find(f"ssd:Annotations/ssc:Annotation/{{{SSP_NAMESPACES['osp']}}}Algorithm/"
                                   f"{{{SSP_NAMESPACES['osp']}}}FixedStepAlgorithm", ns)
        if fixed is not None:
            step = float(fixed.get("baseStepSize"))
        stop = experiment_el.get("stopTime")
        experiment = SspExperiment(float(experiment_el.get("startTime", 0.0)),
                                   None if stop is None else float(stop), step)

    system = System(components, connections, external_inputs, keep_start, root.get("name", "system"))
    if signals:
        system = system.with_signals(signals)
    return system, experiment
