"""How a base motion drives a plant's base inputs, the one rule every path shares.

The plant's ``base_<c>`` and ``base_<c>_dot`` inputs (``c`` in x, y, z, phi_x, phi_y,
phi_z) get the sampled base position and a rate, held over a step as the ramp
wd_k + (t - t_k) wd'_k. :func:`plant_base_rate` says which rate (the secant by default);
:func:`base_drive` which inputs a motion drives in a system; :func:`drive_base` drives them
as an external input of the avis master, :func:`avis.harness.floor_source.floor_source_system`
from a floor-motion source FMU (so that an .ssp carries the floor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .disturbances import BaseMotion
from .system import ExternalInput, System

__all__ = ["BASE_COORDINATES", "plant_base_rate", "BaseDrive", "base_drive", "drive_base"]

BASE_COORDINATES = ("x", "y", "z", "phi_x", "phi_y", "phi_z")


def plant_base_rate(base_motion: BaseMotion, base_rate: str = "secant") -> np.ndarray:
    """The base rates (n x 6) to feed the plant: ``"exact"`` (the motion's own
    derivative) or ``"secant"`` ((wd_{k+1} - wd_k) / h; the last sample repeats the
    previous secant)."""
    if base_rate == "exact":
        return base_motion.rate
    if base_rate != "secant":
        raise ValueError(f"base_rate must be 'secant' or 'exact', got {base_rate!r}")
    p = base_motion.position
    if len(p) < 2:
        raise ValueError("a secant base rate needs at least two samples")
    rate = np.empty_like(p)
    rate[:-1] = np.diff(p, axis=0) / base_motion.step
    rate[-1] = rate[-2]
    return rate


@dataclass(frozen=True)
class BaseDrive:
    """Which base inputs of a plant a base motion drives (:func:`base_drive`).

    ``axes``: the coordinates driven (``"x"`` .. ``"phi_z"``), each by ``base_<c>`` and
    ``base_<c>_dot``; ``other_inputs``: the system's external inputs that do not drive the
    plant's base (kept as they are); ``keep_start``: the system's ``keep_start`` without the
    driven inputs, with every undriven base input added."""

    plant: str
    axes: tuple[str, ...]
    other_inputs: tuple[ExternalInput, ...]
    keep_start: tuple[str, ...]

    @property
    def targets(self) -> tuple[str, ...]:
        """The driven inputs: every ``base_<c>``, then every ``base_<c>_dot``."""
        return tuple(f"{self.plant}.base_{c}" for c in self.axes) + \
            tuple(f"{self.plant}.base_{c}_dot" for c in self.axes)


def base_drive(system: System, base_motion: BaseMotion, *, plant: str = "plant") -> BaseDrive:
    """The base inputs of component ``plant`` that ``base_motion`` drives in ``system``:
    the coordinates it moves (a non-zero column) and those the system already drives
    externally (e.g. the placeholders of :func:`closed_loop_system` or of an SSP written
    by avis). External inputs that drove the plant's base are dropped, others kept."""
    moved = {c for i, c in enumerate(BASE_COORDINATES) if np.any(base_motion.position[:, i])
             or np.any(base_motion.rate[:, i])}
    base_names = {f"{plant}.base_{c}" for c in BASE_COORDINATES} | \
        {f"{plant}.base_{c}_dot" for c in BASE_COORDINATES}
    kept, already = [], set()
    for external in system.external_inputs:
        if set(external.targets) <= base_names:
            already |= {t.split(".", 1)[1].removeprefix("base_").removesuffix("_dot")
                        for t in external.targets}
        else:
            kept.append(external)
    axes = tuple(c for c in BASE_COORDINATES if c in moved or c in already)
    driven = {f"{plant}.base_{c}" for c in axes} | {f"{plant}.base_{c}_dot" for c in axes}
    keep = [k for k in system.keep_start if k not in driven]
    keep += sorted(base_names - driven - set(keep))
    return BaseDrive(plant, axes, tuple(kept), tuple(keep))


def drive_base(system: System, base_motion: BaseMotion, *, plant: str = "plant",
               base_rate: str = "secant") -> System:
    """``system`` with the base inputs of component ``plant`` driven by ``base_motion``.

    The coordinates of :func:`base_drive` get the motion's position and rate
    (:func:`plant_base_rate`) as one external input; every other base input keeps its
    start value. ``keep_start`` entries of driven base inputs are dropped. Other external
    inputs are kept as they are. :func:`avis.harness.floor_source.floor_source_system`
    drives the same inputs from a source FMU instead."""
    drive = base_drive(system, base_motion, plant=plant)
    rates = plant_base_rate(base_motion, base_rate)
    columns = [base_motion.position[:, BASE_COORDINATES.index(c)] for c in drive.axes]
    columns += [rates[:, BASE_COORDINATES.index(c)] for c in drive.axes]
    targets = drive.targets
    inputs = drive.other_inputs + ((ExternalInput(targets, np.column_stack(columns)),)
                                   if targets else ())
    return System(system.components, system.connections, inputs, drive.keep_start, system.name)
