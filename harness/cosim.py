"""Co-simulate a plant (+ controller) under a floor disturbance and summarise it (``avis cosim``).

The system comes from an SSP archive (:func:`~avis.harness.ssp.read_ssp`; libcosim and
other SSP tools run the same file) or from a plant FMU and an optional controller FMU
(:func:`~avis.harness.transmissibility.closed_loop_system`: accelerometers to the
controller, voltages back). The floor is a vibration criterion (``"VC-C"``:
:func:`~avis.harness.disturbances.floor_motion`, band levels on the curve), a PSD file
(:func:`~avis.harness.disturbances.read_psd_csv`, random phases) or a recorded floor
(:func:`~avis.harness.disturbances.recorded_floor_motion`; a file written by
``BaseMotion.save_csv`` is read exactly), or the floor inside the SSP (a floor-motion
source component, :mod:`.floor_source`). The plant component is the one with
``base_<c>`` and ``base_<c>_dot`` inputs; :func:`drive_base` drives them (or, with
``ssp_path``, a floor-motion source FMU, so that the SSP written carries the floor).

:func:`cosimulate` returns a :class:`CosimRun`: the :class:`RunResult`, the floor, the
transmissibility Z2/Z1 per moved translation (H1 of the recorded base position to the
displacement of ``point``, after ``settle_s``, cut to the excited band) and a summary:
the transmissibility peak, the band rms velocity of floor and table top over the VC
bands (1 to 80 Hz) and the strictest VC class each meets. :func:`write_run` writes the
files (``result.npz``, ``result.csv``, ``metadata.json``, ``transmissibility.png``,
``vc_spectrum.png``).

Examples
--------
>>> run = cosimulate(load_system(plant="dist/IsolationTable.fmu",            # doctest: +SKIP
...                              controller="dist/SisoController.fmu")[0],
...                  floor("VC-C", 20.0, 5e-4, axes=("z",), seed=1),
...                  CosimOptions(stop_time=20.0, step=5e-4))
>>> run.summary["axes"]["z"]["transmissibility_peak_db"]                     # doctest: +SKIP
"""

from __future__ import annotations

import math
import shutil
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from avis.errors import DisturbanceError, InputError
from avis.physics.files import write_json
from avis.plots import Curve, bode_figure, save_figure
from avis.spectra import h1_estimate

from .disturbances import (
    VC_CURVES,
    VC_FIRST_BAND_HZ,
    VC_LAST_BAND_HZ,
    BaseMotion,
    band_limited_random,
    excited_band,
    floor_motion,
    read_psd_csv,
    recorded_floor_motion,
    third_octave_bands,
    third_octave_rms_velocity,
)
from .floor_source import floor_source_motion, floor_source_system, floor_sources, without_floor_source
from .master import Master
from .results import RunResult
from .ssp import read_ssp
from .system import System
from .transmissibility import BASE_COORDINATES, closed_loop_system, drive_base

__all__ = ["CosimOptions", "CosimRun", "AxisSummary", "load_system", "find_plant", "floor",
           "still_floor", "cosimulate", "write_run", "DEFAULT_STOP_TIME", "DEFAULT_STEP"]

DEFAULT_STOP_TIME = 20.0  # s, when neither the options nor the SSP give one
DEFAULT_STEP = 1e-3       # s
_TRANSLATIONS = ("x", "y", "z")
_CSV_MAGIC = "# avis base motion"


@dataclass(frozen=True)
class CosimOptions:
    """How :func:`cosimulate` runs (SI units).

    stop_time, step  run length and communication step (s); None: the SSP's default
                     experiment, else 20 s and 1 ms
    algorithm        ``"jacobi"`` or ``"gauss-seidel"`` (the system's component order)
    record           ``"component.variable"`` names to record; None: every output of
                     the non-plant components, the plant's displacements along the moved
                     axes and the driven base inputs. The response and base signals the
                     summary needs are always added.
    point            measurement point of the transmissibility (default M1)
    settle_s         start transient left out of the estimates (s)
    segment_s        Welch segment of the H1 estimate (s)
    progress         as :meth:`Master.run`
    """

    stop_time: float | None = None
    step: float | None = None
    algorithm: str = "jacobi"
    record: tuple[str, ...] | None = None
    point: str = "M1"
    settle_s: float = 2.0
    segment_s: float = 4.0
    progress: bool | None = None

    def __post_init__(self) -> None:
        problems = []
        for name in ("stop_time", "step"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                problems.append(f"{name} = {value!r} must be a positive number of seconds")
        if self.algorithm not in ("jacobi", "gauss-seidel"):
            problems.append(f"algorithm {self.algorithm!r} must be jacobi or gauss-seidel")
        if not (self.settle_s >= 0 and self.segment_s > 0):
            problems.append("settle_s must be >= 0 and segment_s > 0")
        if problems:
            raise InputError("; ".join(problems))


@dataclass(frozen=True)
class AxisSummary:
    """What one moved translation did: the transmissibility and the VC spectra."""

    axis: str
    response: str
    frequency_hz: np.ndarray = field(repr=False)
    transmissibility: np.ndarray = field(repr=False)   # complex Z2/Z1
    coherence: np.ndarray = field(repr=False)
    band_hz: tuple[float, float] | None
    floor_spectrum: Any = field(repr=False)            # ThirdOctaveSpectrum
    table_spectrum: Any = field(repr=False)            # ThirdOctaveSpectrum or None

    def to_dict(self) -> dict:
        out: dict[str, Any] = {"response": self.response,
                               "band_hz": None if self.band_hz is None else list(self.band_hz)}
        if self.frequency_hz.size:
            k = int(np.argmax(np.abs(self.transmissibility)))
            out.update({"transmissibility_peak_db": float(20 * np.log10(abs(self.transmissibility[k]))),
                        "transmissibility_peak_hz": float(self.frequency_hz[k]),
                        "coherence_median": float(np.median(self.coherence)),
                        "h1_lines": int(self.frequency_hz.size)})
        floor_, table = self.floor_spectrum, self.table_spectrum
        if floor_ is None:
            return out
        out["floor_band_rms_velocity_m_per_s"] = floor_.total_rms()
        out["floor_bands_hz"] = [float(floor_.centre_hz[0]), float(floor_.centre_hz[-1])]
        out["floor_vc_class"] = floor_.best_class()
        if table is not None:
            out["table_band_rms_velocity_m_per_s"] = table.total_rms()
            out["table_bands_hz"] = [float(table.centre_hz[0]), float(table.centre_hz[-1])]
            out["table_vc_class"] = table.best_class()
            common = np.isin(np.round(floor_.centre_hz, 6), np.round(table.centre_hz, 6))
            floor_common = float(np.sqrt(np.sum(floor_.rms_velocity[common] ** 2)))
            # over the bands both spectra have
            out["band_rms_ratio_db"] = float(20 * np.log10(table.total_rms() / floor_common))
            cls = floor_.best_class()
            out["table_meets_floor_class"] = None if cls is None else bool(table.meets(cls))
        return out


@dataclass
class CosimRun:
    """The result of :func:`cosimulate`."""

    result: RunResult
    base_motion: BaseMotion
    axes: dict[str, AxisSummary]
    summary: dict
    system: System

    def text(self) -> str:
        """The summary a person reads (what ``avis cosim`` prints)."""
        s = self.summary
        lines = [f"{s['system']}: {s['stop_time_s']:g} s at {1e3 * s['step_s']:g} ms "
                 f"({s['algorithm']}), floor {s['floor']}"]
        if not self.axes:
            lines.append("  no base motion: no transmissibility")
        for axis, a in s["axes"].items():
            lo_hi = "" if a["band_hz"] is None else f" in {a['band_hz'][0]:.3g}-{a['band_hz'][1]:.3g} Hz"
            if "transmissibility_peak_db" in a:
                lines.append(f"  transmissibility {a['response']} / base_{axis}{lo_hi}: peak "
                             f"{a['transmissibility_peak_db']:+.2f} dB at "
                             f"{a['transmissibility_peak_hz']:.2f} Hz (median coherence "
                             f"{a['coherence_median']:.3f})")
            if "floor_band_rms_velocity_m_per_s" not in a:
                lines.append(f"  along {axis}: the record is too short for a third-octave analysis")
                continue
            floor_rms = 1e6 * a["floor_band_rms_velocity_m_per_s"]
            text = (f"  band rms velocity along {axis} (1/3-octave bands "
                    f"{a['floor_bands_hz'][0]:.3g}-{a['floor_bands_hz'][1]:.3g} Hz): floor "
                    f"{floor_rms:.3g} um/s")
            if "table_band_rms_velocity_m_per_s" in a:
                text += (f", table top {1e6 * a['table_band_rms_velocity_m_per_s']:.3g} um/s "
                         f"({a['band_rms_ratio_db']:+.1f} dB; its bands {a['table_bands_hz'][0]:.3g}-"
                         f"{a['table_bands_hz'][1]:.3g} Hz)")
            lines.append(text)
            cls = a["floor_vc_class"] or "none (above VC-A)"
            verdict = f"  VC class along {axis}: floor meets {cls}"
            if "table_vc_class" in a:
                met = a["table_meets_floor_class"]
                verdict += (f"; table top meets {a['table_vc_class'] or 'none'}"
                            + ("" if met is None else
                               f" - the floor's class {cls} is {'met' if met else 'NOT met'} on "
                               "the table top"))
            lines.append(verdict)
        return "\n".join(lines)


# ----------------------------------------------------------------------------- inputs
def load_system(ssp: str | Path | None = None, *, plant: str | Path | None = None,
                controller: str | Path | None = None,
                workdir: str | Path | None = None) -> tuple[System, Any]:
    """(system, SSP default experiment or None) from an SSP archive or from FMU files.

    An SSP is extracted into ``workdir`` (default a new temporary folder, which the
    caller removes). With ``plant`` (and ``controller``) the system is
    :func:`closed_loop_system` (its base driven by :func:`drive_base` in the run)."""

    if (ssp is None) == (plant is None):
        raise InputError("give either an SSP file or --plant (with an optional --controller)")
    if ssp is not None:
        if controller is not None:
            raise InputError("--controller goes with --plant, not with an SSP file (the SSP "
                             "holds its components)")
        path = Path(ssp)
        if not path.exists():
            raise InputError(f"{path}: no such SSP file")
        extract = Path(tempfile.mkdtemp(prefix="avis_cosim_")) if workdir is None else Path(workdir)
        try:
            return read_ssp(path, extract_to=extract)
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: cannot be read as an SSP archive: {exc}") from None
    for label, fmu in (("--plant", plant), ("--controller", controller)):
        if fmu is not None and not Path(fmu).is_file():
            raise InputError(f"{label} {fmu}: no such FMU file")
    system = closed_loop_system(plant, controller,
                                name="plant_and_controller" if controller else "plant")
    return system, None


def _inputs_and_outputs(system: System) -> dict[str, tuple[set[str], list[str]]]:
    from fmpy import read_model_description

    out = {}
    for component in system.components:
        if not component.fmu.is_file():
            raise InputError(f"component {component.name!r}: FMU file {component.fmu} not found")
        md = read_model_description(str(component.fmu), validate=False)
        inputs = {v.name for v in md.modelVariables if v.causality == "input"}
        outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
        out[component.name] = (inputs, outputs)
    return out


def find_plant(system: System, variables=None) -> str:
    """The name of the component with base inputs (``base_z`` and ``base_z_dot`` ...)."""
    variables = _inputs_and_outputs(system) if variables is None else variables
    needed = {f"base_{c}" for c in BASE_COORDINATES} | {f"base_{c}_dot" for c in BASE_COORDINATES}
    found = [name for name, (inputs, _) in variables.items() if needed <= inputs]
    if len(found) != 1:
        raise InputError(f"system {system.name!r}: {'no' if not found else 'more than one'} "
                         "component has the plant's base inputs base_x .. base_phi_z_dot "
                         f"({', '.join(found) or 'components: ' + ', '.join(variables)})")
    return found[0]


def floor(spec: str | Path, duration: float, step: float, *, axes: Sequence[str] = ("z",),
          seed: int = 1, quantity: str = "acceleration", scale: float = 1.0) -> BaseMotion:
    """The floor motion of ``spec``: a VC curve name (``"VC-A"`` .. ``"VC-E"``), a PSD
    CSV file (a ``frequency_hz`` column and one ``*_psd_*`` column,
    :func:`read_psd_csv`), a file written by ``BaseMotion.save_csv`` (read exactly), or
    a recorded floor CSV (a time column and one column per axis, of ``quantity`` in SI
    units after ``scale``; :func:`recorded_floor_motion`). ``axes``: the translations a
    VC or PSD floor moves (one independent signal each)."""
    bad = [a for a in axes if a not in _TRANSLATIONS]
    if bad or not axes:
        raise DisturbanceError(f"axes {', '.join(axes) or '(none)'}: a floor moves the "
                               "translations x, y, z")
    text = str(spec)
    if text.strip().upper() in VC_CURVES:
        return floor_motion(text, duration, step, axes=tuple(axes), seed=seed)
    path = Path(spec)
    if not path.is_file():
        raise DisturbanceError(f"floor {text!r}: neither a VC curve ({', '.join(VC_CURVES)}) "
                               "nor an existing CSV file")
    with path.open(encoding="utf-8", errors="replace") as handle:
        head = [handle.readline() for _ in range(40)]
    if head[0].startswith(_CSV_MAGIC):
        motion = BaseMotion.from_csv(path)
        if abs(motion.step - step) > 1e-9 * step or motion.time[-1] - motion.time[0] < duration * (1 - 1e-9):
            raise DisturbanceError(f"{path}: the base motion has step {motion.step:g} s over "
                                   f"{motion.time[-1] - motion.time[0]:g} s; the run needs step "
                                   f"{step:g} s over {duration:g} s")
        return motion
    header = next((line for line in head if line.strip() and not line.startswith("#")), "")
    if "frequency_hz" in [c.strip() for c in header.split(",")]:
        table, psd_quantity = read_psd_csv(path)
        f_lo, f_hi = float(table[0, 0]), float(min(table[-1, 0], 0.45 / step))
        motion = band_limited_random(table, duration, step, quantity=psd_quantity,
                                     axes=tuple(axes), f_lo=f_lo, f_hi=f_hi, seed=seed)
        return BaseMotion(motion.time, motion.position, motion.rate,
                          {**motion.metadata, "source": str(path)})
    motion = recorded_floor_motion(path, step, quantity=quantity, scale=scale, duration=duration)
    span = motion.time[-1] - motion.time[0]
    if span < duration * (1 - 1e-9):
        raise DisturbanceError(f"{path}: the record lasts {span:g} s, shorter than the run "
                               f"({duration:g} s); shorten --stop-time")
    return motion


def still_floor(duration: float, step: float) -> BaseMotion:
    """No base motion: zero position and rate on the grid."""
    n = int(math.floor(duration / step * (1 + 1e-12))) + 1
    time = np.arange(n) * step
    return BaseMotion(time, np.zeros((n, 6)), np.zeros((n, 6)), {"kind": "still", "seed": None})


# ----------------------------------------------------------------------------- the run
def _moved_axes(motion: BaseMotion) -> list[str]:
    return [c for c in _TRANSLATIONS if np.any(motion.position[:, BASE_COORDINATES.index(c)])]


def cosimulate(system: System, motion: BaseMotion | None, options: CosimOptions = CosimOptions(),
               *, experiment=None, ssp_path: str | Path | None = None) -> CosimRun:
    """Run ``system`` with its plant's base driven by ``motion`` and summarise (module
    docstring). ``motion`` None: the floor inside ``system`` (a floor-motion source
    component, e.g. of an .ssp written with ``ssp_path``), else a still floor; a given
    motion replaces a floor inside. ``experiment``: the SSP's default experiment, for the
    stop time and step the options leave open. ``ssp_path``: also write the system run as
    an SSP archive with the floor inside it (:func:`floor_source_system`), which libcosim
    runs disturbed from the archive alone; the run is then of that system (the same
    signals as with the floor as an external input, bit for bit)."""

    stop = options.stop_time or getattr(experiment, "stop_time", None) or DEFAULT_STOP_TIME
    start = getattr(experiment, "start_time", 0.0) or 0.0
    duration = stop - start
    step = options.step or getattr(experiment, "step", None) or DEFAULT_STEP
    system, motion, inside, keep_inside = _floor_of_run(system, motion, start, duration, step)
    variables = _inputs_and_outputs(system)
    plant = find_plant(system, variables)
    axes = _moved_axes(motion)
    plant_outputs = variables[plant][1]
    responses = {a: f"{plant}.disp_{options.point}_{a}" for a in axes}
    missing = [r for r in responses.values() if r.split(".", 1)[1] not in plant_outputs]
    if missing:
        raise InputError(f"the plant has no output {', '.join(missing)}; choose a measurement "
                         "point it has (--point)")
    if options.record is None:
        record = [f"{c}.{o}" for c, (_, outputs) in variables.items()
                  if c != plant and c not in inside for o in outputs]
        record += [f"{plant}.{o}" for o in plant_outputs
                   if o.startswith("disp_") and o[-1] in axes]
    else:
        record = list(options.record)
    record += list(responses.values()) + [f"{plant}.base_{a}" for a in axes]
    record = list(dict.fromkeys(record))
    settle = options.settle_s
    if motion.metadata.get("kind") == "recorded_floor_motion":
        settle = max(settle, float(motion.metadata["parameters"].get("settling_s", 0.0)))
    if axes and duration - settle < options.segment_s:
        raise InputError(f"after the {settle:g} s settling only {duration - settle:g} s of the "
                         f"run remain, less than one H1 segment ({options.segment_s:g} s); "
                         "lengthen --stop-time or shorten --segment / --settle")
    workdir = Path(tempfile.mkdtemp(prefix="avis_floor_"))
    try:
        if keep_inside:
            driven = system
        elif ssp_path is not None:
            driven = floor_source_system(system, motion, workdir / "FloorMotion.fmu", plant=plant)
        else:
            driven = drive_base(system, motion, plant=plant)
        with Master(driven) as master:
            result = master.run(stop, step, start_time=start, ordering=options.algorithm,
                                record=record, progress=options.progress,
                                seeds={"floor": motion.metadata.get("seed")},
                                ssp_path=ssp_path)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    summaries = _axis_summaries(motion, result, responses, result.time >= start + settle,
                                1.0 / step, options.segment_s)
    summary = {
        "system": system.name, "components": {c.name: str(c.fmu) for c in system.components},
        "plant_component": plant,
        "floor_inside": (inside[0] if keep_inside else
                         "floor" if ssp_path is not None else None),
        "ssp": None if ssp_path is None else str(ssp_path), "stop_time_s": duration, "start_time_s": start,
        "step_s": step, "algorithm": options.algorithm, "floor": _floor_label(motion, axes),
        "floor_metadata": motion.metadata, "settle_s": settle, "segment_s": options.segment_s,
        "options": asdict(options), "axes": {a: s.to_dict() for a, s in summaries.items()},
        "vc_curves_m_per_s": dict(VC_CURVES),
        "estimators": {"floor": "exact band levels of the generated record (periodogram of one "
                                "period)" if motion.periodic else "Welch, after settling",
                       "table_top": "Welch (third_octave_rms_velocity) of the displacement "
                                    "after settling: an estimate"},
    }
    return CosimRun(result, motion, summaries, summary, driven)


def _floor_of_run(system: System, motion: BaseMotion | None, start: float, duration: float,
                  step: float):
    """``(system, motion, floor sources, keep_inside)``: the floor of the run on its time
    grid from ``start``, either the system's own floor source (``motion`` None: kept
    inside) or ``motion`` (a floor source inside is then removed), or a still floor."""
    inside = floor_sources(system)
    keep_inside = motion is None and bool(inside)
    if keep_inside:
        motion = floor_source_motion(system.component(inside[0]).fmu)
        if abs(float(motion.time[0]) - start) > 1e-9 * step:
            raise InputError(f"the floor inside the system ({inside[0]}) starts at t = "
                             f"{float(motion.time[0])!r} s, the run at {start!r} s")
    else:
        for name in inside:  # replaced by the floor given
            system = without_floor_source(system, name)
    if motion is None:
        motion = still_floor(duration, step)
    if abs(motion.step - step) > 1e-9 * step:
        raise InputError(f"the floor motion has step {motion.step:g} s, the run {step:g} s")
    if motion.time[-1] - motion.time[0] < duration * (1 - 1e-9):
        raise InputError(f"the floor motion lasts {motion.time[-1] - motion.time[0]:g} s, the "
                         f"run {duration:g} s")
    motion = BaseMotion(motion.time - motion.time[0] + start, motion.position, motion.rate,
                        motion.metadata)
    return system, motion, inside, keep_inside


def _axis_summaries(motion: BaseMotion, result, responses: Mapping[str, str], keep: np.ndarray,
                    fs: float, segment_s: float) -> dict[str, AxisSummary]:
    """Per moved axis, after settling (``keep``): the transmissibility H1 (in the floor's
    excited band), the floor's and the table top's spectra."""
    band = excited_band(motion)
    summaries: dict[str, AxisSummary] = {}
    for a, response in responses.items():
        i = BASE_COORDINATES.index(a)
        z1 = motion.position[: len(result.time), i][keep]
        z2 = result[response][keep]
        est = h1_estimate(z1, z2, fs, segment_s=segment_s)
        if band is not None:
            est = est.band(*band)
        floor_spectrum = (motion.third_octave(a) if motion.periodic else
                          _welch_spectrum(motion.position[:, i][keep], fs))
        summaries[a] = AxisSummary(a, response, est.frequency_hz, est.H, est.coherence, band,
                                   floor_spectrum, _welch_spectrum(z2, fs))
    return summaries


def _welch_spectrum(displacement: np.ndarray, fs: float):
    """Third-octave velocity of a displacement record by Welch, from the lowest band the
    record is long enough for (None if none)."""
    centre, lower, upper = third_octave_bands(VC_FIRST_BAND_HZ, VC_LAST_BAND_HZ)
    for k, c in enumerate(centre):
        needed = 4.0 / (upper[k] - lower[k])  # s: a resolution of a quarter band
        if displacement.size / fs >= needed:
            return third_octave_rms_velocity(displacement, fs, quantity="displacement",
                                             f_lo=float(c), f_hi=VC_LAST_BAND_HZ)
    return None


def _floor_label(motion: BaseMotion, axes: list[str]) -> str:
    kind = motion.metadata.get("kind")
    p = motion.metadata.get("parameters", {})
    where = f" on {', '.join(axes)}" if axes else ""
    seed = motion.metadata.get("seed")
    seed_text = f" (seed {seed})" if isinstance(seed, int) else ""
    if kind == "floor_motion":
        return f"{p.get('curve')}{where}{seed_text}"
    if kind == "still":
        return "none (base still)"
    source = p.get("file") or motion.metadata.get("source") or kind
    return f"{source}{where}{seed_text}"


# ----------------------------------------------------------------------------- files
def write_run(run: CosimRun, out: str | Path, *, command: Sequence[str] | None = None) -> dict:
    """Write ``result.npz`` (signals and run metadata), ``result.csv`` (a ``time`` column
    and the recorded signals), ``metadata.json`` (run metadata, floor, summary, the
    command), ``transmissibility.png`` and ``vc_spectrum.png`` (when there is base
    motion) into ``out``; returns {label: path}."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {"npz": run.result.save(out / "result.npz")}
    run.result.to_csv(out / "result.csv")
    files["csv"] = out / "result.csv"
    if run.axes:
        files["transmissibility"] = _transmissibility_figure(run, out / "transmissibility.png")
        files["vc_spectrum"] = _vc_figure(run, out / "vc_spectrum.png")
    metadata = {"format": "avis-cosim/1", "command": list(command) if command else None,
                "summary": run.summary, "run": run.result.metadata,
                "files": {k: str(Path(v).name) for k, v in files.items()}}
    write_json(out / "metadata.json", metadata)
    files["metadata"] = out / "metadata.json"
    return files


def _transmissibility_figure(run: CosimRun, path: Path) -> Path:
    curves = [Curve(a.frequency_hz, a.transmissibility, f"{a.response} / base_{axis} (H1)")
              for axis, a in run.axes.items() if a.frequency_hz.size]
    band = next(iter(run.axes.values())).band_hz
    band = band if band is not None and band[1] > band[0] else None
    return bode_figure(curves, path, title=f"Transmissibility, {run.summary['system']} under "
                                           f"{run.summary['floor']}",
                       magnitude_label="|Z2/Z1| (dB)", f_range=band)


def _vc_figure(run: CosimRun, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for axis, a in run.axes.items():
        f = a.floor_spectrum
        if f is not None:
            ax.loglog(f.centre_hz, 1e6 * f.rms_velocity, "o-", label=f"floor, {axis}")
        if a.table_spectrum is not None:
            t = a.table_spectrum
            ax.loglog(t.centre_hz, 1e6 * t.rms_velocity, "s-", label=f"table top, {axis} (Welch)")
    for name, level in VC_CURVES.items():
        ax.hlines(1e6 * level, VC_FIRST_BAND_HZ, VC_LAST_BAND_HZ, colors="0.6", linestyles=":")
        ax.text(VC_LAST_BAND_HZ * 1.05, 1e6 * level, name, va="center", fontsize=8)
    ax.set_xlabel("one-third-octave band centre (Hz)")
    ax.set_ylabel("band rms velocity (um/s)")
    ax.set_title(f"Vibration criteria: floor and table top, {run.summary['system']}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)
