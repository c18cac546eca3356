"""The floor inside the system: a floor-motion source FMU in place of the external base input.

The avis master drives a closed loop's base as an external input (:func:`drive_base`),
which SSP 1.0 cannot express: an .ssp of that system runs undisturbed in libcosim.
:func:`floor_source_system` puts the floor in the system instead, as a component
``floor`` (a native FMU, :mod:`avis.build_scripts.native.source`) whose outputs
``base_<c>`` and ``base_<c>_dot`` are connected to the plant's inputs of the same names.

The source plays back exactly what :func:`drive_base` feeds: at communication point
``t_k`` the position sample and the rate of :func:`plant_base_rate` (the secant by
default) of row k. The component comes last in the system, so that in Gauss-Seidel too
the plant gets the row of ``t_k`` (as an external input) and not the source's next one.
The avis master then records, bit for bit, what it records with the external input
(tests/test_floor_source.py), and libcosim runs the .ssp alone to the same result (to
about 1e-13 of peak: its step sizes differ from h by ULPs). For that the source's outputs
are zero until initialisation ends (``initialization="zero"``): libcosim passes connected
values on in initialisation mode, the avis master does not, and with zeros there both
start the loop with the plant's base at rest, the floor reaching it at the first step
(the master's default ``inputs_at_start="after-outputs"``). ``"first-sample"``: the
values at t0 (libcosim then runs what the master runs with ``"before-outputs"``).

The FMU also carries the motion as data (``resources/floor_motion.npz``, not read by its
binary): :func:`floor_source_motion` reads it back exactly, so that ``avis cosim`` of
such an .ssp knows the floor it measures the transmissibility against.

Examples
--------
>>> loop = closed_loop_system("IsolationTable.fmu", "SisoController.fmu")   # doctest: +SKIP
>>> inside = floor_source_system(loop, motion, "out/FloorMotion.fmu")       # doctest: +SKIP
>>> write_ssp(inside, "out/table_siso.ssp", stop_time=20.0, step=1e-3)      # doctest: +SKIP
"""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from avis.build_scripts.native.source import FloorSourceSpec, build_floor_source_fmu
from avis.errors import InputError

from .base_drive import base_drive, plant_base_rate
from .disturbances import BaseMotion
from .system import Component, Connection, ExternalInput, System

__all__ = ["FLOOR_COMPONENT", "floor_source_fmu", "floor_source_system", "floor_sources",
           "floor_source_motion", "without_floor_source"]

#: the name of the source component in the systems this module makes
FLOOR_COMPONENT = "floor"
_MOTION_RESOURCE = "resources/floor_motion.npz"


def _motion_bytes(motion: BaseMotion) -> bytes:
    """The motion as a compressed npz: time, the moved columns, the metadata (JSON)."""
    moved = [j for j in range(6) if np.any(motion.position[:, j]) or np.any(motion.rate[:, j])]
    buffer = io.BytesIO()
    np.savez_compressed(buffer, time=motion.time, columns=np.array(moved, dtype=np.int64),
                        position=motion.position[:, moved], rate=motion.rate[:, moved],
                        metadata=np.array(json.dumps(motion.metadata)))
    return buffer.getvalue()


def floor_source_fmu(base_motion: BaseMotion, dest: str | Path, *, base_rate: str = "secant",
                     off_grid: str = "ramp", initialization: str = "zero", fmi_version: int = 2,
                     cross: bool | None = None) -> Path:
    """Build the floor-motion source FMU of ``base_motion`` at ``dest``.

    Its outputs at ``t_k = time[0] + k * step`` are row k of the motion's position and of
    :func:`plant_base_rate` (``base_rate``: ``"secant"`` or ``"exact"``); between grid
    points (``off_grid="ramp"``) the ramp from row k, or an error (``"error"``). The
    motion's time grid must be uniform (to 1e-9 of the step), since the FMU computes
    ``t_k`` from the step."""
    time = base_motion.time
    step = base_motion.step
    grid = time[0] + np.arange(time.size) * step
    off = np.abs(time - grid)
    if np.max(off) > 1e-9 * step:
        k = int(np.flatnonzero(off > 1e-9 * step)[0])
        raise InputError(f"the base motion's time grid is not uniform: sample {k} is at "
                         f"t = {float(time[k])!r} s, not at t0 + k h = {float(grid[k])!r} s "
                         f"(h = {step!r} s); a floor source needs a uniform grid")
    spec = FloorSourceSpec(float(time[0]), step, base_motion.position,
                           plant_base_rate(base_motion, base_rate), rate_kind=base_rate,
                           off_grid=off_grid, initialization=initialization,
                           metadata=base_motion.metadata)
    build = build_floor_source_fmu(spec, dest, fmi_version=fmi_version, cross=cross,
                                   resources={"floor_motion.npz": _motion_bytes(base_motion)})
    return build.path


def floor_source_system(system: System, base_motion: BaseMotion, fmu: str | Path, *,
                        plant: str = "plant", base_rate: str = "secant",
                        component: str = FLOOR_COMPONENT, off_grid: str = "ramp",
                        initialization: str = "zero", fmi_version: int = 2,
                        cross: bool | None = None) -> System:
    """``system`` with the base of ``plant`` driven by a floor-motion source FMU.

    The FMU of ``base_motion`` is built at ``fmu`` (:func:`floor_source_fmu`) and added as
    the last component, ``component``; it drives the inputs :func:`drive_base` would drive
    (:func:`~avis.harness.base_drive.base_drive`: the moved coordinates and those the
    system already drives externally), by connections ``floor.base_<c> -> plant.base_<c>``
    and ``floor.base_<c>_dot -> plant.base_<c>_dot``. The external inputs that drove the
    plant's base are removed, every other one is kept; the undriven base inputs keep
    their start value. A floor source already in ``system`` is replaced.
    ``initialization``: the outputs before initialisation ends, ``"zero"`` or
    ``"first-sample"`` (module docstring)."""
    if component in {c.name for c in system.components} and component not in floor_sources(system):
        raise InputError(f"system {system.name!r} has a component {component!r} that is not a "
                         "floor source: choose another name for the floor")
    for name in floor_sources(system):
        system = without_floor_source(system, name)
    drive = base_drive(system, base_motion, plant=plant)
    path = floor_source_fmu(base_motion, fmu, base_rate=base_rate, off_grid=off_grid,
                            initialization=initialization, fmi_version=fmi_version, cross=cross)
    connections = [Connection(f"{component}.{t.split('.', 1)[1]}", t) for t in drive.targets]
    return System((*system.components, Component(component, path)),
                  (*system.connections, *connections), drive.other_inputs, drive.keep_start,
                  system.name)


def _is_floor_source(fmu: Path) -> bool:
    try:
        with zipfile.ZipFile(fmu) as zf:
            return _MOTION_RESOURCE in zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return False  # System.check reports an unreadable FMU with its name


def floor_sources(system: System) -> list[str]:
    """The components of ``system`` that are floor-motion sources built by avis."""
    return [c.name for c in system.components if _is_floor_source(c.fmu)]


def without_floor_source(system: System, component: str) -> System:
    """``system`` without the floor source ``component``: the inputs it drove become
    placeholders of one external input (as :func:`closed_loop_system` leaves them), for
    :func:`drive_base` or :func:`floor_source_system` to drive with another floor."""
    if component not in {c.name for c in system.components}:
        raise InputError(f"system {system.name!r} has no component {component!r}")
    prefix = f"{component}."
    driven = tuple(c.end for c in system.connections if c.start.startswith(prefix))
    kept = tuple(c for c in system.connections
                 if not c.start.startswith(prefix) and not c.end.startswith(prefix))
    inputs = system.external_inputs + ((ExternalInput(driven, None),) if driven else ())
    return System(tuple(c for c in system.components if c.name != component), kept, inputs,
                  system.keep_start, system.name)


def floor_source_motion(fmu: str | Path) -> BaseMotion:
    """The base motion a floor-source FMU built by avis plays back (read exactly from its
    ``resources/floor_motion.npz``); its metadata gains ``floor_source`` (the FMU's
    floor_motion.json: grid, rate kind, off-grid rule)."""
    fmu = Path(fmu)
    try:
        with zipfile.ZipFile(fmu) as zf:
            data = np.load(io.BytesIO(zf.read(_MOTION_RESOURCE)))
            record = json.loads(zf.read("resources/floor_motion.json"))
            time, columns = data["time"], [int(j) for j in data["columns"]]
            position, rate = np.zeros((time.size, 6)), np.zeros((time.size, 6))
            position[:, columns] = data["position"]
            rate[:, columns] = data["rate"]
            metadata = json.loads(str(data["metadata"]))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise InputError(f"{fmu}: not a floor-source FMU written by avis ({exc})") from None
    record.pop("motion_metadata", None)
    return BaseMotion(time, position, rate, {**metadata, "floor_source": record})

