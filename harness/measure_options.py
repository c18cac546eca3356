"""How the actuator-drive tests of :mod:`.measure` are measured: :class:`MeasureOptions`
and the random ground motion :class:`GroundNoise` (validated on construction).

A module of its own, light to import: ``avis measure --help`` shows these defaults
without loading the co-simulation.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from avis.errors import MeasureError
from avis.physics.rigid_body import COORDINATES

__all__ = ["GroundNoise", "MeasureOptions"]


@dataclass(frozen=True)
class GroundNoise:
    """Random base (lower plate) motion uncorrelated with the drive.

    Each axis in ``axes`` (independent signals) moves with a one-sided displacement PSD
    S(f) = S0 (f / f_lo)^-slope on [f_lo, f_hi] Hz and zero elsewhere, scaled so that
    its displacement rms is ``rms_m`` (m). The default, 50 um rms flat in 0.5-3 Hz on
    x, y and z, puts the coherence of every Table 1 test below 0.8 near 3 Hz at the
    default 1 V rms drive (docs/campaign-format.md) and leaves 5-20 Hz clean.
    """

    rms_m: float = 50e-6
    f_lo: float = 0.5
    f_hi: float = 3.0
    slope: float = 0.0
    axes: tuple[str, ...] = ("x", "y", "z")

    def __post_init__(self) -> None:
        object.__setattr__(self, "axes", tuple(self.axes))
        problems = []
        if not (math.isfinite(self.rms_m) and self.rms_m >= 0):
            problems.append(f"ground_noise.rms_m = {self.rms_m!r} must be >= 0 (m)")
        if not (0 < self.f_lo < self.f_hi and math.isfinite(self.f_hi)):
            problems.append(f"ground_noise band ({self.f_lo!r}, {self.f_hi!r}) Hz must have "
                            "0 < f_lo < f_hi")
        if not math.isfinite(self.slope):
            problems.append(f"ground_noise.slope = {self.slope!r} must be finite")
        bad = [a for a in self.axes if a not in COORDINATES]
        if bad or not self.axes:
            problems.append(f"ground_noise.axes {self.axes!r} must name base coordinates "
                            f"({', '.join(COORDINATES)})")
        if problems:
            raise MeasureError(problems)

    def psd_level(self) -> float:
        """S0 in m^2/Hz (rad^2/Hz for rotations) that gives ``rms_m``."""
        if self.slope == 1.0:
            integral = self.f_lo * math.log(self.f_hi / self.f_lo)
        else:
            p = 1.0 - self.slope
            integral = self.f_lo ** self.slope * (self.f_hi ** p - self.f_lo ** p) / p
        return self.rms_m ** 2 / integral


@dataclass(frozen=True)
class MeasureOptions:
    """How the tests are measured (SI units; validated on construction).

    duration_s       length of the record used for the estimate (s), after ``settle_s``
    settle_s         start transient dropped before the estimate (s)
    step_s           communication step (s); the voltage is held over each step
    drive_rms_v      rms of the drive signal u (V): the test's level
    band             (f_lo, f_hi) of the flat-spectrum drive (Hz); the FRF is kept there
    sensor_noise     rms of white acceleration noise added to the accelerometer (m/s^2)
    ground_noise     a :class:`GroundNoise`, or None for a still base
    segment_s        Welch segment (s): frequency resolution 1/segment_s Hz
    overlap          Welch overlap (fraction)
    conditioner_highpass_hz  None: ideal double integration; else the corner (Hz) of the
                     conditioner's 2nd-order high-pass
    seed             master seed; per-test seeds derive from it and are recorded
    keep_timeseries  also return the recorded time series (for ``--timeseries``)
    """

    duration_s: float = 64.0
    settle_s: float = 2.0
    step_s: float = 1e-3
    drive_rms_v: float = 1.0
    band: tuple[float, float] = (0.5, 100.0)
    sensor_noise: float = 0.0
    ground_noise: GroundNoise | None = None
    segment_s: float = 8.0
    overlap: float = 0.5
    conditioner_highpass_hz: float | None = None
    seed: int = 20240
    keep_timeseries: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "band", tuple(float(v) for v in self.band))
        p = []

        def positive(name):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                p.append(f"{name} = {v!r} must be a positive finite number")
                return False
            return True

        for name in ("duration_s", "step_s", "drive_rms_v", "segment_s"):
            positive(name)
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            p.append(f"settle_s = {self.settle_s!r} must be >= 0")
        f_lo, f_hi = self.band if len(self.band) == 2 else (math.nan, math.nan)
        if not (0 < f_lo < f_hi):
            p.append(f"band = {self.band!r} must be (f_lo, f_hi) with 0 < f_lo < f_hi (Hz)")
        elif positive("step_s") and f_hi >= 0.5 / self.step_s:
            p.append(f"band upper edge {f_hi} Hz must be below the Nyquist frequency "
                     f"{0.5 / self.step_s:g} Hz of step_s = {self.step_s} s")
        if not (math.isfinite(self.sensor_noise) and self.sensor_noise >= 0):
            p.append(f"sensor_noise = {self.sensor_noise!r} must be >= 0 (m/s^2 rms)")
        if not (0 <= self.overlap < 1):
            p.append(f"overlap = {self.overlap!r} must be in [0, 1)")
        if self.segment_s > self.duration_s:
            p.append(f"segment_s = {self.segment_s} s is longer than duration_s = {self.duration_s} s")
        hp = self.conditioner_highpass_hz
        if hp is not None and not (math.isfinite(hp) and 0 < hp < 0.5 / self.step_s):
            p.append(f"conditioner_highpass_hz = {hp!r} must be positive and below Nyquist")
        if self.ground_noise is not None and not isinstance(self.ground_noise, GroundNoise):
            p.append("ground_noise must be a GroundNoise or None")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            p.append(f"seed = {self.seed!r} must be a non-negative integer")
        if p:
            raise MeasureError(p)

    def record(self) -> dict:
        """The options as plain data (for the campaign's ``[measurement]`` section)."""
        d = asdict(self)
        d["band"] = list(self.band)
        if self.ground_noise is None:
            d.pop("ground_noise")
        else:
            d["ground_noise"]["axes"] = list(self.ground_noise.axes)
        if self.conditioner_highpass_hz is None:
            d.pop("conditioner_highpass_hz")
        d.pop("keep_timeseries")
        return d
