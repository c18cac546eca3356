"""Responses (the motion of a point along a direction), drive patterns and modes.

Responses are absolute (inertial) motions of body points along a direction:
displacement n . T(r) w, velocity n . T(r) w', acceleration n . T(r) w''.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Mapping, Sequence

import numpy as np

from .rigid_body import COORDINATES

__all__ = ["Quantity", "QUANTITY_UNITS", "Response", "Modes", "direction_vector", "drive_weights",
           "base_pattern", "response_geometry"]

Quantity = Literal["displacement", "velocity", "acceleration"]
QUANTITY_UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s2"}
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def direction_vector(direction: str | Sequence[float]) -> np.ndarray:
    """``"x"``, ``"y"``, ``"z"`` (optionally signed, ``"-x"``) or a unit 3-vector."""
    if isinstance(direction, str):
        sign = -1.0 if direction.startswith("-") else 1.0
        axis = direction.lstrip("+-")
        if axis not in _AXES:
            raise ValueError(f"unknown direction {direction!r} (use x, y, z or a unit vector)")
        return sign * np.array(_AXES[axis])
    n = np.asarray(direction, dtype=float)
    if n.shape != (3,) or not np.all(np.isfinite(n)):
        raise ValueError(f"direction must be 3 finite numbers, got {direction!r}")
    norm = np.linalg.norm(n)
    if abs(norm - 1.0) > 1e-6:
        raise ValueError(f"direction must be a unit vector, |n| = {norm:.6g}")
    return n


@dataclass(frozen=True)
class Response:
    """A response: the motion of a point along a direction.

    ``point`` is a name (measurement point, accelerometer or actuator of the table)
    or a position in metres; ``direction`` is ``"x" | "y" | "z"`` or a unit vector.
    A named accelerometer with no direction reads along its own axis.
    """

    point: str | tuple[float, float, float]
    direction: str | tuple[float, float, float] | None = None
    quantity: Quantity = "displacement"

    @property
    def unit(self) -> str:
        return QUANTITY_UNITS[self.quantity]


@dataclass(frozen=True)
class Modes:
    """Rigid-body modes of the suspended plate.

    ``undamped_hz`` and ``shapes`` (6 x 6, columns mass-normalised) come from
    K phi = w^2 M phi. From the eigenvalues lambda of A (one per conjugate pair,
    sorted by |lambda|): ``natural_hz`` = |lambda| / 2 pi, ``damped_hz`` =
    Im(lambda) / 2 pi and ``damping_ratios`` = -Re(lambda) / |lambda|.
    """

    undamped_hz: np.ndarray
    shapes: np.ndarray
    natural_hz: np.ndarray
    damped_hz: np.ndarray
    damping_ratios: np.ndarray

    def dominant_coordinates(self) -> list[str]:
        """The coordinate that dominates each mode's kinetic energy."""
        return [COORDINATES[int(np.argmax(np.abs(self.shapes[:, i])))] for i in range(6)]


def base_pattern(base_motion: Sequence[float] | str) -> np.ndarray:
    """Six base-coordinate weights from a coordinate name (``"z"``) or 6 numbers."""
    if isinstance(base_motion, str):
        if base_motion not in COORDINATES:
            raise ValueError(f"unknown base coordinate {base_motion!r} (use {', '.join(COORDINATES)})")
        return np.eye(6)[COORDINATES.index(base_motion)]
    g = np.asarray(base_motion, dtype=float)
    if g.shape != (6,):
        raise ValueError(f"base motion pattern must have 6 entries, got {g.shape}")
    return g


def drive_weights(actuator_names: Sequence[str],
                  drive: Mapping[str, float] | Sequence[float]) -> np.ndarray:
    """Voltage weights in actuator order from ``{"A1": 1, "A3": -1}`` or a full vector;
    unknown actuators, a wrong length and all-zero weights are errors."""
    names = tuple(actuator_names)
    if isinstance(drive, Mapping):
        unknown = [k for k in drive if k not in names]
        if unknown:
            raise ValueError(f"unknown actuator(s) {', '.join(map(repr, unknown))} in drive "
                             f"(known: {', '.join(names)})")
        w = np.array([float(drive.get(n, 0.0)) for n in names])
    else:
        w = np.asarray(drive, dtype=float)
        if w.shape != (len(names),):
            raise ValueError(f"drive must have {len(names)} weights, got shape {w.shape}")
    if not np.any(w):
        raise ValueError("drive weights are all zero")
    return w


def response_geometry(table, response: Response) -> tuple[np.ndarray, np.ndarray]:
    """Where a response is read and along which unit direction: (r (m), n), from a point
    name (measurement point, accelerometer or actuator of ``table``) or a position; a named
    accelerometer without a direction reads along its own axis. The one place every model
    resolves a response (rotations of a misaligned sensor are the model's business)."""
    point, direction = response.point, response.direction
    if isinstance(point, str):
        r = table.point_position(point)
        if direction is None:
            sensor = {a.name: a for a in table.accelerometers}.get(point)
            if sensor is None:
                raise ValueError(f"response at {point!r} needs a direction")
            direction = sensor.direction
    else:
        r = np.asarray(point, dtype=float)
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise ValueError(f"point must be a name or 3 finite coordinates, got {point!r}")
        if direction is None:
            raise ValueError("a response at a position needs a direction")
    return r, direction_vector(direction)
