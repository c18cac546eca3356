"""One run of a sweep, as a self-contained task that a Dask worker executes.

A :class:`RunTask` is plain data: the setup (the table's TOML text, the controller kind
and design options, duration, step, floor), the outputs wanted and the run's own
variable values. The FMUs travel beside it as bytes (``run_task(task, plant_bytes,
controller_bytes)``): a worker writes them once into a private temporary folder, keyed by
their SHA-256, so workers need no shared disk and only the FMU's bytes and parameter
values matter -- whatever built the FMU (pythonfmu today, native C later).

A run never raises for a failure of its own: :func:`run_task` returns a row with
``status`` ``"ok"``, ``"diverged"`` (the master's divergence rule tripped) or
``"error"`` (bad input such as a non-physical drawn table, an FMU that returned an
error, any exception), ``error_type`` and ``error``, and keeps every output computed
before the failure (the analytic stability of a diverged run, for instance).

Runs in one worker process are serialised by a process lock: several pythonfmu FMUs in
one process share one embedded interpreter, so threads gain nothing and are not known
to be safe. Start workers with ``--nthreads 1`` (``LocalCluster`` here does).
"""

from __future__ import annotations

import atexit
import dataclasses
import hashlib
import io
import json
import math
import os
import shutil
import socket
import tempfile
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from scipy import signal

from avis.controllers.design import MimoDesign, SisoDesign, loop_margins, stability_report
from avis.errors import AvisError, DivergenceError
from avis.harness.disturbances import floor_motion, third_octave_rms_velocity
from avis.harness.master import reuse_extracted_fmus
from avis.harness.transmissibility import closed_loop_system, cosimulate_transmissibility
from avis.physics import TableModel

from .designs import nominal_design, table_from_text
from .studies import diagnose_run, identify_run

__all__ = ["TASK_VERSION", "RunTask", "run_task", "run_batch", "install_fmus", "remove_fmus",
           "run_key", "nominal_design", "table_from_text",
           "apply_controller_parameters", "VC_ORDER", "fmu_file"]

#: bumped when a task computes something different from the same inputs
TASK_VERSION = 1
#: vibration criteria from the loosest to the strictest
VC_ORDER = ("VC-A", "VC-B", "VC-C", "VC-D", "VC-E")

_RUN_LOCK = threading.Lock()
_FMU_FILES: dict[str, Path] = {}
_FMU_DIR: list[Path] = []
#: FMU bytes by SHA-256 hex, installed in a worker by the sweep's plugin
_FMU_BYTES: dict[str, bytes] = {}


@dataclass(frozen=True)
class RunTask:
    """Everything one run needs except the FMU bytes (see the module docstring)."""

    key: str
    index: int
    kind: str
    setup: Mapping[str, Any]
    outputs: Mapping[str, Any]
    assignment: Mapping[str, Any]
    artefacts: bool = False
    #: files that travel with this run only (a campaign folder's files), by name
    data: Mapping[str, Any] = dataclasses.field(default_factory=dict)


def run_key(kind: str, setup: Mapping[str, Any], outputs: Mapping[str, Any],
            assignment: Mapping[str, Any], fmu_sha256: Mapping[str, str | None],
            data_sha256: Mapping[str, str] | None = None) -> str:
    """20 hex digits of the SHA-256 of a run's inputs: the task version, the setup (the
    table's text, not its path), the outputs asked for, the FMUs' SHA-256 and the run's
    variable values. Equal inputs, equal key: a resumed sweep skips the run."""
    outputs = {k: v for k, v in outputs.items() if k != "artefacts"}
    payload = {"task_version": TASK_VERSION, "kind": kind, "setup": setup, "outputs": outputs,
               "assignment": assignment, "fmus": dict(fmu_sha256)}
    if data_sha256:
        payload["data"] = dict(data_sha256)
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=_json_default)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:20]


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, set)):
        return list(value)
    raise TypeError(f"{value!r} is not JSON-serialisable")


# ----------------------------------------------------------------------------- FMU files
def fmu_file(data: bytes, name: str) -> Path:
    """The FMU ``data`` as a file in this process's private folder (written once per
    SHA-256; the folder is removed at exit)."""
    digest = hashlib.sha256(data).hexdigest()
    path = _FMU_FILES.get(digest)
    if path is not None and path.is_file():
        return path
    if not _FMU_DIR:
        _FMU_DIR.append(Path(tempfile.mkdtemp(prefix="avis_sweep_fmus_")))
        atexit.register(shutil.rmtree, _FMU_DIR[0], True)
    path = _FMU_DIR[0] / f"{digest[:16]}_{name}.fmu"
    tmp = path.with_suffix(".part")
    tmp.write_bytes(data)
    os.replace(tmp, path)
    _FMU_FILES[digest] = path
    return path


# ----------------------------------------------------------------------------- designs
def apply_controller_parameters(design, parameters: Mapping[str, float]):
    """A copy of ``design`` whose gains are the controller FMU ``parameters`` (so the
    analytic stability describes the loop the FMU runs)."""

    if isinstance(design, SisoDesign):
        return dataclasses.replace(
            design, kp=np.array([parameters[f"kp_{a}"] for a in design.actuators]),
            kd=np.array([parameters[f"kd_{a}"] for a in design.actuators]),
            wc=float(parameters["wc"]))
    if isinstance(design, MimoDesign):
        K = np.array([[parameters[f"K[{i + 1},{j + 1}]"] for j in range(design.K.shape[1])]
                      for i in range(design.K.shape[0])])
        L = np.array([[parameters[f"L[{i + 1},{j + 1}]"] for j in range(design.L.shape[1])]
                      for i in range(design.L.shape[0])])
        return dataclasses.replace(design, K=K, L=L)
    return design


# ----------------------------------------------------------------------------- the run
def run_task(task: RunTask, plant_fmu: bytes, controller_fmu: bytes | None = None) -> dict:
    """Run one task; returns its result row (never raises for a failed run)."""
    started = time.perf_counter()
    cpu_started = time.process_time()
    row: dict[str, Any] = {"key": task.key, "index": task.index, **dict(task.assignment)}
    outputs: dict[str, Any] = {}
    artefacts: dict[str, bytes] = {}
    status, error_type, error = "ok", None, None
    try:
        with _RUN_LOCK:
            if task.kind == "cosim":
                # the same two FMUs in every run of a sweep: unzipped once per process
                reuse_extracted_fmus()
                _cosim_run(task, plant_fmu, controller_fmu, outputs, artefacts)
            elif task.kind == "identify":
                identify_run(task, outputs)
            elif task.kind == "diagnose":
                diagnose_run(task, outputs)
            else:
                raise ValueError(f"unknown run kind {task.kind!r}")
    except DivergenceError as exc:
        status, error_type, error = "diverged", type(exc).__name__, str(exc)
    except AvisError as exc:
        status, error_type, error = "error", type(exc).__name__, str(exc)
    except Exception as exc:  # noqa: BLE001 - recorded with its traceback; the sweep goes on
        status, error_type = "error", type(exc).__name__
        error = f"{exc}\n" + "".join(traceback.format_exception(exc)[-6:])
    row.update(outputs)
    row.update({"status": status, "error_type": error_type, "error": error,
                "elapsed_s": time.perf_counter() - started,
                # CPU time of the process over the run: well below elapsed_s when the
                # worker shared its core with other work
                "cpu_s": time.process_time() - cpu_started,
                "worker": f"{socket.gethostname()}:{os.getpid()}",
                "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
    if artefacts:
        row["_artefacts"] = artefacts
    return row


def install_fmus(fmus: Mapping[str, bytes]) -> None:
    """Keep FMU bytes (by their SHA-256 hex) in this process for :func:`run_batch`."""
    _FMU_BYTES.update(fmus)


def remove_fmus(fmus: Mapping[str, bytes]) -> None:
    for digest in fmus:
        _FMU_BYTES.pop(digest, None)


def run_batch(tasks: list[RunTask], plant_sha256: str | None,
              controller_sha256: str | None = None) -> list[dict]:
    """Run several tasks one after the other in this worker (one Dask task for many
    short runs, see :mod:`avis.sweep.runner`), with the FMUs installed here by SHA-256
    (:func:`install_fmus`); returns their rows in order. Each row says how many runs its
    Dask task held (``task_runs``). Never raises: FMU bytes missing on this worker make
    every row an error that says so."""
    missing = [d for d in (plant_sha256, controller_sha256)
               if d is not None and d not in _FMU_BYTES]
    rows = []
    for task in tasks:
        if missing:
            row = {"key": task.key, "index": task.index, **dict(task.assignment),
                   "status": "error", "error_type": "MissingFmu",
                   "error": (f"FMU bytes {', '.join(d[:16] for d in missing)} are not on worker "
                             f"{socket.gethostname()}:{os.getpid()} (the sweep's worker plugin "
                             "did not run there)"),
                   "elapsed_s": None, "cpu_s": None,
                   "worker": f"{socket.gethostname()}:{os.getpid()}",
                   "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        else:
            row = run_task(task, _FMU_BYTES.get(plant_sha256) if plant_sha256 else None,
                           _FMU_BYTES.get(controller_sha256) if controller_sha256 else None)
        row["task_runs"] = len(tasks)
        rows.append(row)
    return rows


def _cosim_run(task: RunTask, plant_bytes: bytes, controller_bytes: bytes | None,
               outputs: dict, artefacts: dict) -> None:
    setup, wanted = task.setup, task.outputs
    metrics = tuple(wanted["metrics"])
    values = task.assignment
    table_changes = {k[6:]: float(v) for k, v in values.items() if k.startswith("table.")}
    design_changes = {k[7:]: float(v) for k, v in values.items() if k.startswith("design.")}
    controller_changes = {k[11:]: float(v) for k, v in values.items()
                          if k.startswith("controller.")}
    floor = dict(setup["floor"])
    floor.update({k[6:]: v for k, v in values.items() if k.startswith("floor.")})

    table = table_from_text(setup["table_text"]).with_parameters(table_changes)
    kind = setup["controller"]
    design = nominal_design(setup["table_text"], kind, {**setup["design"], **design_changes})
    controller_parameters = {**design.parameters(), **controller_changes}
    loop = apply_controller_parameters(design, controller_parameters)
    step = float(setup["step_s"])

    if "stability" in metrics or "margins" in metrics:
        model = TableModel(table)
    if "stability" in metrics:
        report = stability_report(model, loop, h=step, ordering=setup["ordering"], margins=False)
        outputs["stable"] = bool(report.stable)
        outputs["max_real_pole_per_s"] = float(np.max(report.continuous_poles.real))
        outputs["spectral_radius"] = float(report.spectral_radius)
    if "margins" in metrics:
        if kind == "passive":
            gm = pm = sm = math.nan
        else:
            margins = loop_margins(model, loop, "open" if kind == "siso" else "closed")
            gm = min(m.gain_margin_db for m in margins)
            pm = min(m.phase_margin_deg for m in margins)
            sm = min(m.stability_margin for m in margins)
        outputs["gain_margin_db_min"] = float(gm)
        outputs["phase_margin_deg_min"] = float(pm)
        outputs["stability_margin_min"] = float(sm)

    axis = floor["axis"]
    motion = floor_motion(floor["curve"], float(setup["duration_s"]), step,
                          axes={axis: float(floor["level"])}, seed=int(floor["seed"]))
    plant_path = fmu_file(plant_bytes, "plant")
    controller_path = None
    if kind != "passive":
        if controller_bytes is None:
            raise ValueError(f"a {kind} run needs the controller FMU's bytes")
        controller_path = fmu_file(controller_bytes, "controller")
    system = closed_loop_system(plant_path, controller_path, plant_parameters=table_changes,
                                controller_parameters=(controller_parameters
                                                       if controller_path else None),
                                base_axes=(axis,), name=f"sweep_{task.key}")
    run = cosimulate_transmissibility(system, motion, axis=axis, point=wanted["point"],
                                      ordering=setup["ordering"],
                                      segment_s=float(setup["segment_s"]),
                                      settle_s=float(setup["settle_s"]), progress=False)
    fs = 1.0 / step
    keep = run.result.time >= motion.time[0] + float(setup["settle_s"])
    table_top = run.result[run.response][keep]
    ground = motion.position[: len(run.result.time), "xyz".index(axis)][keep]

    if "transmissibility" in metrics:
        band = run.estimate.band(*wanted["peak_band_hz"])
        if band.frequency_hz.size == 0:
            raise ValueError(f"no estimate frequency in peak_band_hz {wanted['peak_band_hz']}")
        i = int(np.argmax(np.abs(band.H)))
        outputs["peak_transmissibility_db"] = float(20 * np.log10(np.abs(band.H[i])))
        outputs["peak_frequency_hz"] = float(band.frequency_hz[i])
        outputs["coherence_at_peak"] = float(band.coherence[i])
    if "band_rms" in metrics:
        lo, hi = wanted["rms_band_hz"]
        top = band_rms_velocity(table_top, fs, lo, hi, float(setup["segment_s"]))
        base = band_rms_velocity(ground, fs, lo, hi, float(setup["segment_s"]))
        outputs["rms_velocity_m_per_s"] = top
        outputs["floor_rms_velocity_m_per_s"] = base
        outputs["rms_reduction_db"] = float(20 * np.log10(base / top))
    if "vc" in metrics:
        outputs.update(vc_outputs(table_top, fs, wanted["vc_bands_hz"], wanted["vc_target"]))
    if task.artefacts:
        artefacts.update(_artefacts(run))


def band_rms_velocity(displacement: np.ndarray, fs: float, f_lo: float, f_hi: float,
                      segment_s: float) -> float:
    """Rms velocity (m/s) in [f_lo, f_hi] of a displacement record (m): the Welch PSD
    (Hann, ``segment_s`` segments, 50 % overlap) times (2 pi f)^2, summed over the band."""
    nperseg = min(int(round(segment_s * fs)), displacement.size)
    f, p = signal.welch(displacement, fs=fs, window="hann", nperseg=nperseg)
    inside = (f >= f_lo) & (f <= f_hi)
    df = f[1] - f[0]
    return float(np.sqrt(np.sum(p[inside] * (2 * np.pi * f[inside]) ** 2) * df))


def vc_outputs(displacement: np.ndarray, fs: float, bands_hz, target: str) -> dict[str, Any]:
    """Third-octave rms velocity of the table top against the VC curves: the strictest
    curve met in every band (``"none"`` if not even VC-A), whether ``target`` is met and
    the least margin to it (dB, positive = below the curve)."""

    spectrum = third_octave_rms_velocity(displacement, fs, quantity="displacement",
                                         f_lo=bands_hz[0], f_hi=bands_hz[1])
    met = [c for c in VC_ORDER if spectrum.meets(c)]
    margin = float(np.min(spectrum.margin_db(target)))
    return {"vc_class": met[-1] if met else "none", "vc_target_met": bool(margin >= 0.0),
            "vc_margin_db": margin,
            "vc_worst_band_hz": float(spectrum.centre_hz[int(np.argmin(spectrum.margin_db(target)))])}


def _artefacts(run) -> dict[str, bytes]:
    with tempfile.TemporaryDirectory(prefix="avis_sweep_run_") as tmp:
        npz = run.result.save(Path(tmp) / "run.npz").read_bytes()
    est = run.estimate
    text = io.StringIO()
    text.write("frequency_hz,magnitude,phase_deg,coherence\n")
    for f, h, c in zip(est.frequency_hz, est.H, est.coherence):
        text.write(f"{f:.6g},{abs(h):.9g},{np.degrees(np.angle(h)):.6g},{c:.6g}\n")
    return {"run.npz": npz, "transmissibility.csv": text.getvalue().encode("utf-8")}
