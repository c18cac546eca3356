"""Transmissibility measured by co-simulation, as the paper measured it (its Fig. 8).

The base (lower plate) is driven by band-limited random motion along one axis; the
plant FMU, with or without a controller FMU in the loop, is co-simulated by the
avis master; the transmissibility Z2/Z1 is the H1 estimate from the base
displacement Z1 (the sampled input) to the displacement Z2 of a point of the upper
plate (a plant output), with its coherence.

The plant's ``base_<axis>`` and ``base_<axis>_dot`` inputs get the sampled base
position and a rate; the plant holds them over a step as a ramp
wd_k + (t - t_k) wd'_k. By default the rate fed is the secant
(wd_{k+1} - wd_k) / h, so that the ramps join into the piecewise-linear
interpolant of the samples: the base the plant sees is continuous and its rate is
exactly the derivative of its position. Feeding the exact derivative instead
(``base_rate="exact"``) makes each ramp a tangent that overshoots and jumps back
at the next sample; at 1 ms that costs 0.5 dB of passive transmissibility at
50 Hz against the continuous model, the secant 0.07 dB. Every other base input
keeps its start value zero. A controller FMU is connected accelerometer
``accN`` -> controller ``accN`` and controller ``v_Ar`` -> plant ``v_Ar``.
The base motion is an external input of the master (:func:`drive_base`) or, with
``floor_inside=True``, a floor-motion source FMU in the system
(:mod:`avis.harness.floor_source`): the same signals, and an .ssp that carries its floor.
"""

from __future__ import annotations

import contextlib
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..spectra import FrfEstimate, h1_estimate
from .disturbances import BaseMotion, band_limited_random, excited_band
from .floor_source import floor_source_system
from .master import Master, Ordering
from .results import RunResult
from .base_drive import BASE_COORDINATES, BaseDrive, base_drive, drive_base, plant_base_rate
from .system import Component, Connection, ExternalInput, System

__all__ = ["TransmissibilityRun", "closed_loop_system", "vertical_test_motion",
           "plant_base_rate", "BaseDrive", "base_drive", "drive_base",
           "cosimulate_transmissibility", "BASE_COORDINATES"]


@dataclass(frozen=True)
class TransmissibilityRun:
    """An H1 transmissibility estimate and the run it came from."""

    estimate: FrfEstimate
    result: RunResult
    base_motion: BaseMotion
    response: str  # recorded plant output, e.g. "plant.disp_M1_z"
    base_rate: str  # "secant" or "exact": the base rate fed to the plant


def closed_loop_system(plant_fmu: str | Path, controller_fmu: str | Path | None = None, *,
                       plant_parameters: dict | None = None,
                       controller_parameters: dict | None = None,
                       actuators: Sequence[str] = tuple(f"A{i}" for i in range(1, 9)),
                       accelerometers: Sequence[str] = tuple(f"acc{i}" for i in range(1, 9)),
                       base_axes: Sequence[str] = ("z",), name: str = "isolation_table") -> System:
    """Plant (+ controller) with the base inputs along ``base_axes`` driven externally.

    Without a controller the voltages stay at their start value (zero): the passive table.
    """
    components = [Component("plant", Path(plant_fmu), plant_parameters or {})]
    connections: list[Connection] = []
    keep = [f"plant.base_{c}" for c in BASE_COORDINATES if c not in base_axes]
    keep += [f"plant.base_{c}_dot" for c in BASE_COORDINATES if c not in base_axes]
    if controller_fmu is None:
        keep += [f"plant.v_{a}" for a in actuators]
    else:
        components.append(Component("controller", Path(controller_fmu), controller_parameters or {}))
        connections += [Connection(f"plant.{s}", f"controller.{s}") for s in accelerometers]
        connections += [Connection(f"controller.v_{a}", f"plant.v_{a}") for a in actuators]
    targets = tuple(f"plant.base_{c}" for c in base_axes) + \
        tuple(f"plant.base_{c}_dot" for c in base_axes)
    return System(components, connections, (ExternalInput(targets, None),), tuple(keep), name)


def vertical_test_motion(duration: float, step: float, *, seed: int, rms_m: float = 1e-6,
                         f_lo: float = 0.5, f_hi: float = 100.0) -> BaseMotion:
    """Band-limited random vertical base motion with a flat velocity PSD in [f_lo, f_hi],
    scaled to ``rms_m`` displacement rms (m): broadband like the paper's shaker test."""
    unit = band_limited_random(lambda f: np.ones_like(f), duration, step, quantity="velocity",
                               axes=("z",), f_lo=f_lo, f_hi=f_hi, seed=seed)
    scale = rms_m / float(np.std(unit.position[:, 2]))
    return BaseMotion(unit.time, unit.position * scale, unit.rate * scale,
                      {**unit.metadata, "rms_m": rms_m})


def cosimulate_transmissibility(system: System, base_motion: BaseMotion, *, axis: str = "z",
                                point: str = "M1", ordering: Ordering = "jacobi",
                                segment_s: float = 4.0, settle_s: float = 2.0,
                                progress: bool | None = None,
                                ssp_path: str | Path | None = None,
                                base_rate: str = "secant", plant: str = "plant",
                                record: Sequence[str] = (), stop_time: float | None = None,
                                band_hz: tuple[float, float] | None = None,
                                floor_inside: bool = False) -> TransmissibilityRun:
    """Run ``system`` under ``base_motion`` and estimate Z2/Z1 along ``axis`` at ``point``.

    The base inputs of component ``plant`` are driven by :func:`drive_base`; the plant's
    ``disp_<point>_<axis>`` and ``base_<axis>`` are recorded, with ``record`` (more
    ``"component.variable"`` names). The run lasts the motion's span, or ``stop_time``
    (s from its start, at most that span). The first ``settle_s`` seconds (start
    transient) are dropped before the estimate, which is cut to ``band_hz``: by default
    the band the motion excites (:func:`~avis.harness.disturbances.excited_band`, e.g.
    0.891-89.1 Hz for a VC floor), because outside it the H1 divides noise by noise.
    ``ssp_path``: also write the system as an SSP archive. ``floor_inside``: the base is
    driven by a floor-motion source FMU in the system
    (:func:`~avis.harness.floor_source.floor_source_system`) instead of an external input,
    so that the SSP archive carries the floor and libcosim runs it disturbed; the signals
    recorded are the same, bit for bit. Without it the base motion stays outside the SSP
    archive (an annotation names the inputs it drove; other tools run it undisturbed).
    """
    if axis not in BASE_COORDINATES[:3]:
        raise ValueError(f"axis must be x, y or z, got {axis!r}")
    i = BASE_COORDINATES.index(axis)
    t = base_motion.time
    step = float(t[1] - t[0])
    response = f"{plant}.disp_{point}_{axis}"
    base_input = f"{plant}.base_{axis}"
    names = [response] + [n for n in (base_input, *record) if n != response]
    names = list(dict.fromkeys(names))
    end = float(t[-1]) if stop_time is None else float(t[0]) + float(stop_time)
    if end > float(t[-1]) * (1 + 1e-12) + 1e-12:
        raise ValueError(f"stop_time {stop_time} s is longer than the base motion "
                         f"({t[-1] - t[0]:g} s)")
    # a folder only for the floor-motion source FMU
    with (tempfile.TemporaryDirectory(prefix="avis_floor_") if floor_inside
          else contextlib.nullcontext()) as tmp:
        if floor_inside:
            system = floor_source_system(system, base_motion, Path(tmp) / "FloorMotion.fmu",
                                         plant=plant, base_rate=base_rate)
        else:
            system = drive_base(system, base_motion, plant=plant, base_rate=base_rate)
        with Master(system) as master:
            result = master.run(min(end, float(t[-1])), step, start_time=float(t[0]),
                                ordering=ordering, record=names, progress=progress,
                                seeds={"base_motion": base_motion.metadata.get("seed")},
                                ssp_path=ssp_path)
    keep = result.time >= t[0] + settle_s
    z1 = base_motion.position[: len(result.time), i][keep]
    z2 = result[response][keep]
    estimate = h1_estimate(z1, z2, 1.0 / step, segment_s=segment_s)
    band = excited_band(base_motion) if band_hz is None else band_hz
    if band is not None:
        estimate = estimate.band(*band)
    return TransmissibilityRun(estimate, result, base_motion, response, base_rate)
