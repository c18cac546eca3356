"""Base-motion disturbances: six-coordinate motion of the lower plate (pure numpy/scipy).

The base coordinates are ``wd = [x, y, z, phi_x, phi_y, phi_z]`` (m, m, m, rad, rad,
rad) and their rates ``wd'`` (m/s, rad/s), sampled on the grid ``t0 + k*h``. The
plant FMU holds base motion over a step as the ramp ``wd_k + (t - t_k) wd'_k``, so
both the position and the rate are inputs; every generator here returns both, the
rate being the exact derivative of the generated signal, never a finite difference.

Generators
----------
``band_limited_random``  random motion with a given one-sided PSD (frequency-domain
                         synthesis: amplitudes from the PSD, random phases);
``sine``, ``swept_sine`` deterministic motion with analytical rate;
``recorded_floor_motion`` a measured floor record from a CSV file, integrated to
                         displacement with zero-phase high-pass drift removal;
``floor_motion``         random motion whose one-third-octave rms velocity follows a
                         vibration-criterion curve VC-A .. VC-E.

``third_octave_rms_velocity`` analyses a signal in one-third-octave bands so that a
measured floor can be checked against the VC curves. See docs/disturbances.md.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal, Mapping, Sequence

import numpy as np
from avis.physics.files import atomic_write
from scipy import fft as scipy_fft, interpolate, signal

from avis.physics.rigid_body import COORDINATES, COORDINATE_UNITS
from avis.errors import DisturbanceError

__all__ = [
    "DisturbanceError",
    "BaseMotion",
    "ThirdOctaveSpectrum",
    "COLUMNS",
    "VC_CURVES",
    "band_limited_random",
    "sine",
    "swept_sine",
    "recorded_floor_motion",
    "floor_motion",
    "vc_velocity_psd",
    "third_octave_bands",
    "third_octave_rms_velocity",
    "excited_band",
    "read_psd_csv",
    "PSD_COLUMNS",
    "MEETS_TOLERANCE_DB",
]

Quantity = Literal["displacement", "velocity", "acceleration"]
QUANTITIES: tuple[str, ...] = ("displacement", "velocity", "acceleration")
# Power of (i*omega) that turns displacement into the quantity.
_DERIVATIVE_ORDER = {"displacement": 0, "velocity": 1, "acceleration": 2}

_RATE_UNITS = {"m": "m_per_s", "rad": "rad_per_s"}
#: CSV column names, units in the name: time, the six positions, the six rates.
COLUMNS: tuple[str, ...] = (
    ("time_s",)
    + tuple(f"{c}_{u}" for c, u in zip(COORDINATES, COORDINATE_UNITS))
    + tuple(f"{c}_dot_{_RATE_UNITS[u]}" for c, u in zip(COORDINATES, COORDINATE_UNITS))
)
_CSV_MAGIC = "# avis base motion"
_TRANSLATIONS = ("x", "y", "z")

#: Vibration-criterion curves: one-third-octave band rms velocity (m/s), constant
#: from the 1 Hz to the 80 Hz band (IEST-RP-CC012 form; see docs/disturbances.md).
VC_CURVES: dict[str, float] = {
    "VC-A": 50e-6,
    "VC-B": 25e-6,
    "VC-C": 12.5e-6,
    "VC-D": 6.25e-6,
    "VC-E": 3.12e-6,
}
VC_FIRST_BAND_HZ, VC_LAST_BAND_HZ = 1.0, 80.0
#: tolerance of :meth:`ThirdOctaveSpectrum.meets` for the rounding of a band on the curve
MEETS_TOLERANCE_DB = 1e-6
# Bandwidth of a third-octave band relative to its centre frequency.
_THIRD_OCTAVE_RELATIVE_BANDWIDTH = 2.0 ** (1 / 6) - 2.0 ** (-1 / 6)


# ----------------------------------------------------------------------------- result

@dataclass(frozen=True, eq=False)
class BaseMotion:
    """Base motion sampled on a time grid.

    Attributes
    ----------
    time : (n,) array, s
    position : (n, 6) array, m and rad, columns ``x, y, z, phi_x, phi_y, phi_z``
    rate : (n, 6) array, m/s and rad/s, the exact derivative of ``position``
    metadata : dict, JSON-serialisable: ``kind``, ``parameters``, ``seed``

    Examples
    --------
    >>> from avis.harness.disturbances import sine
    >>> motion = sine(1e-6, 10.0, duration=1.0, step=1e-3, axis="z")
    >>> position, rate = motion.at(0)
    >>> round(float(rate[2]), 9)   # A * 2 pi f
    6.2832e-05
    """

    time: np.ndarray
    position: np.ndarray
    rate: np.ndarray
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        time = np.array(self.time, dtype=float)
        position = np.array(self.position, dtype=float)
        rate = np.array(self.rate, dtype=float)
        problems = []
        if time.ndim != 1 or time.size < 2:
            problems.append(f"time must be a 1-D array of at least 2 samples, "
                            f"got shape {time.shape}")
        else:
            if not np.all(np.isfinite(time)):
                problems.append(f"time has non-finite values at index {_first_bad(time)}")
            elif np.any(np.diff(time) <= 0):
                k = int(np.argmax(np.diff(time) <= 0)) + 1
                problems.append(f"time must be strictly increasing; index {k} "
                                f"({float(time[k])!r}) does not exceed index {k - 1} "
                                f"({float(time[k - 1])!r})")
            for name, array in (("position", position), ("rate", rate)):
                if array.shape != (time.size, 6):
                    problems.append(f"{name} must have shape ({time.size}, 6), got {array.shape}")
                elif not np.all(np.isfinite(array)):
                    problems.append(f"{name} has non-finite values at sample {_first_bad(array)}")
        if problems:
            raise DisturbanceError(problems)
        for array in (time, position, rate):
            array.setflags(write=False)
        object.__setattr__(self, "time", time)
        object.__setattr__(self, "position", position)
        object.__setattr__(self, "rate", rate)
        # A JSON round trip now, so that a saved and reloaded motion compares equal.
        object.__setattr__(self, "metadata", json.loads(json.dumps(self.metadata)))

    def __len__(self) -> int:
        return self.time.size

    @property
    def step(self) -> float:
        """Sample interval (s), from the span of the grid."""
        return float((self.time[-1] - self.time[0]) / (self.time.size - 1))

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Position (6,) and rate (6,) at sample ``k``: the base inputs of step ``k``."""
        return self.position[k], self.rate[k]

    def axis(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Position and rate of one coordinate (``"x"`` .. ``"phi_z"``)."""
        i = _axis_index(name, "name")
        return self.position[:, i], self.rate[:, i]

    def ramp(self, t: float | np.ndarray) -> np.ndarray:
        """The motion as the plant sees it: ``wd_k + (t - t_k) wd'_k`` with ``t_k <= t``.

        Returns shape (6,) for a scalar ``t``, (len(t), 6) for an array.
        """
        t_arr = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.time, t_arr, side="right") - 1, 0, self.time.size - 1)
        dt = (t_arr - self.time[k])[..., None]
        return self.position[k] + dt * self.rate[k]

    @property
    def periodic(self) -> bool:
        """True if the record closes on itself (last sample equal to the first, position
        and rate): the records of :func:`band_limited_random` and :func:`floor_motion`."""
        return bool(np.array_equal(self.position[0], self.position[-1])
                    and np.array_equal(self.rate[0], self.rate[-1]))

    def third_octave(self, axis: str = "z", *, f_lo: float = VC_FIRST_BAND_HZ,
                     f_hi: float = VC_LAST_BAND_HZ) -> ThirdOctaveSpectrum:
        """One-third-octave rms velocity (m/s) of a translation, from the record itself.

        A :attr:`periodic` record is analysed by its periodogram over one period (the
        closing sample left out): its cosines fall on the FFT's lines, so the band
        levels are exact (no window, no leakage, no estimator variance). Any other
        record goes through :func:`third_octave_rms_velocity` (Welch)."""
        if axis not in _TRANSLATIONS:
            raise DisturbanceError(f"axis: {axis!r}; VC curves define translational velocity "
                                   "(x, y, z)")
        velocity = self.axis(axis)[1]
        fs = 1.0 / self.step
        if self.periodic:
            return third_octave_rms_velocity(velocity[:-1], fs, f_lo=f_lo, f_hi=f_hi,
                                             method="periodogram")
        return third_octave_rms_velocity(velocity, fs, f_lo=f_lo, f_hi=f_hi)

    def meets(self, curve: str, axis: str = "z") -> bool:
        """True if the motion along ``axis`` meets the VC ``curve`` in every band
        (:meth:`third_octave`, :meth:`ThirdOctaveSpectrum.meets`)."""
        return self.third_octave(axis).meets(curve)

    def __add__(self, other: BaseMotion) -> BaseMotion:
        """Superpose two motions on the same time grid (e.g. random x plus sine z)."""
        if not isinstance(other, BaseMotion):
            return NotImplemented
        if self.time.shape != other.time.shape or not np.array_equal(self.time, other.time):
            raise DisturbanceError("cannot add base motions on different time grids")
        seeds = [m.metadata.get("seed") for m in (self, other)]
        return BaseMotion(self.time, self.position + other.position, self.rate + other.rate,
                          {"kind": "sum", "components": [self.metadata, other.metadata],
                           "seed": seeds})

    def save_csv(self, path: str | Path) -> Path:
        """Write the motion to a CSV file that :meth:`from_csv` reads back exactly.

        The first lines are comments: a magic line and the metadata as JSON. Numbers
        are written with 17 significant digits, enough to round-trip every float.
        """
        path = Path(path)
        data = np.column_stack([self.time, self.position, self.rate])
        header = f"{_CSV_MAGIC}\n# metadata: {json.dumps(self.metadata, sort_keys=True)}\n"
        def write(tmp: Path) -> None:
            with tmp.open("w", encoding="utf-8", newline="\n") as stream:
                stream.write(header)
                stream.write(",".join(COLUMNS) + "\n")
                np.savetxt(stream, data, fmt="%.17g", delimiter=",")
        return atomic_write(path, write)

    @classmethod
    def from_csv(cls, path: str | Path) -> BaseMotion:
        """Read a file written by :meth:`save_csv` (for recorded floor motion from other
        sources use :func:`recorded_floor_motion`)."""
        path = Path(path)
        lines = _read_lines(path)
        metadata: dict[str, Any] = {}
        body = 0
        while body < len(lines) and lines[body].startswith("#"):
            if lines[body].startswith("# metadata:"):
                try:
                    metadata = json.loads(lines[body][len("# metadata:"):])
                except json.JSONDecodeError as exc:
                    raise DisturbanceError(f"{path}: line {body + 1}: metadata is not valid "
                                           f"JSON ({exc.msg})") from None
            body += 1
        if body >= len(lines):
            raise DisturbanceError(f"{path}: no header line with column names")
        header = [name.strip() for name in lines[body].split(",")]
        missing = [name for name in COLUMNS if name not in header]
        if missing:
            raise DisturbanceError(f"{path}: missing column(s) {', '.join(missing)}")
        table, _ = _parse_numbers(path, lines, body, header, COLUMNS)
        order = [header.index(name) for name in COLUMNS]
        table = table[:, order]
        try:
            return cls(table[:, 0], table[:, 1:7], table[:, 7:13], metadata)
        except DisturbanceError as exc:
            raise DisturbanceError([f"{path}: {p}" for p in exc.problems]) from None


@dataclass(frozen=True, eq=False)
class ThirdOctaveSpectrum:
    """One-third-octave band rms velocity (m/s) with the band centres and edges (Hz)."""

    centre_hz: np.ndarray
    lower_hz: np.ndarray
    upper_hz: np.ndarray
    rms_velocity: np.ndarray

    def margin_db(self, curve: str) -> np.ndarray:
        """20 log10(limit / measured) per band: positive where the floor meets ``curve``."""
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(_vc_limit(curve) / self.rms_velocity)

    def meets(self, curve: str, tolerance_db: float = MEETS_TOLERANCE_DB) -> bool:
        """True if every band is at or below the curve's limit (within ``tolerance_db``,
        default 1e-6 dB: a band exactly on the curve, as :func:`floor_motion` makes
        them, sums to it within floating-point rounding, ~1e-12 dB)."""
        return bool(np.all(self.margin_db(curve) >= -tolerance_db))

    def best_class(self) -> str | None:
        """The strictest VC curve every band meets (``"VC-E"`` .. ``"VC-A"``), or None."""
        for name in sorted(VC_CURVES, key=VC_CURVES.get):
            if self.meets(name):
                return name
        return None

    def total_rms(self) -> float:
        """rms velocity (m/s) over all the bands together."""
        return float(np.sqrt(np.sum(self.rms_velocity ** 2)))


# ------------------------------------------------------------------------ generators

def band_limited_random(psd: Callable[[np.ndarray], np.ndarray] | np.ndarray | Sequence,
                        duration: float, step: float, *,
                        quantity: Quantity = "displacement",
                        axes: Mapping[str, float] | Sequence[str] = ("z",),
                        f_lo: float | None = None, f_hi: float | None = None,
                        seed: int | None = None, t0: float = 0.0) -> BaseMotion:
    """Random base motion with a given one-sided PSD, by frequency-domain synthesis.

    The signal of each axis is a sum of cosines on the frequencies ``j / (N h)`` in
    ``[f_lo, f_hi]`` (``N h`` is the span of the grid), with amplitude
    ``sqrt(2 S(f_j) df)`` from the target PSD and independent uniform random phases.
    Its periodogram over the whole record thus equals the target, and its variance the
    integral of the PSD over the band. The rate is the same sum differentiated term by
    term, evaluated exactly at the samples. The signal is periodic over ``N h``.

    Parameters
    ----------
    psd : callable or (m, 2) array
        One-sided PSD of ``quantity`` per axis, in (unit)^2/Hz for unit weight: a
        function of frequency (Hz, array in, array out) or a table of
        ``(frequency_hz, value)`` rows interpolated log-log (strictly increasing
        positive frequencies, positive values; zero outside the table).
    duration, step : float
        Length of the record and sample interval (s). The grid is ``t0 + k*step`` up
        to and including the last point not after ``t0 + duration``.
    quantity : "displacement", "velocity" or "acceleration"
        What ``psd`` describes: m^2/Hz, (m/s)^2/Hz or (m/s^2)^2/Hz (rad for rotations).
    axes : sequence of coordinate names, or mapping name -> amplitude weight
        Axes that move; a weight scales that axis' amplitude (its PSD by weight^2).
        Axes are mutually uncorrelated.
    f_lo, f_hi : float, Hz
        Band edges. Default to the table's range; required for a callable PSD.
    seed : int, optional
        Seed of ``numpy.random.default_rng``. If omitted one is drawn and recorded in
        ``metadata["seed"]``, so every run can be reproduced. Phases are drawn for all
        six axes in coordinate order, so an axis' signal does not depend on which other
        axes are enabled.

    Examples
    --------
    >>> import numpy as np
    >>> motion = band_limited_random([[1.0, 1e-12], [100.0, 1e-16]], duration=10.0,
    ...                              step=1e-3, axes={"z": 1.0}, seed=1)
    >>> motion.position.shape, motion.metadata["seed"]
    ((10001, 6), 1)
    """
    grid = _grid(duration, step, t0)
    quantity = _quantity(quantity, "quantity")
    weights = _axis_weights(axes)
    psd_function, psd_record, table_range = _psd_function(psd)
    if f_lo is None or f_hi is None:
        if table_range is None:
            raise DisturbanceError("f_lo and f_hi are required when psd is a callable")
        f_lo = table_range[0] if f_lo is None else f_lo
        f_hi = table_range[1] if f_hi is None else f_hi
    _check_band(f_lo, f_hi, step, table_range)
    seed = _seed(seed)

    n_periodic = grid.size - 1
    df = 1.0 / (n_periodic * step)
    frequency = np.fft.rfftfreq(n_periodic, step)
    # DC and Nyquist bins cannot carry an arbitrary phase; they are never used.
    in_band = (frequency >= f_lo) & (frequency <= f_hi) & (frequency > 0.0) \
        & (frequency < 0.5 / step)
    if not np.any(in_band):
        raise DisturbanceError(
            f"no frequency of the grid (resolution 1/duration = {df:.6g} Hz) lies in "
            f"[f_lo, f_hi] = [{f_lo:.6g}, {f_hi:.6g}] Hz; lengthen duration or widen the band")
    f_band = frequency[in_band]
    target = _evaluate_psd(psd_function, f_band)
    omega = 2.0 * np.pi * f_band
    displacement_psd = target / omega ** (2 * _DERIVATIVE_ORDER[quantity])
    amplitude = np.sqrt(2.0 * displacement_psd * df)

    position, rate = _random_lines(n_periodic, step, frequency, in_band, amplitude, weights, seed)
    metadata = {
        "kind": "band_limited_random",
        "parameters": {"psd": psd_record, "quantity": quantity, "duration_s": duration,
                       "step_s": step, "t0_s": t0, "f_lo_hz": f_lo, "f_hi_hz": f_hi,
                       "axes": _weights_record(weights), "frequency_resolution_hz": df},
        "seed": seed,
    }
    return BaseMotion(grid, position, rate, metadata)


def _random_lines(n_periodic: int, step: float, frequency: np.ndarray, in_band: np.ndarray,
                  amplitude: np.ndarray, weights: np.ndarray, seed: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Position and exact rate (n_periodic + 1, 6) of sums of cosines on the grid lines
    ``frequency[in_band]`` with displacement amplitudes ``amplitude`` times the axis
    weights and independent uniform phases (drawn for all six axes)."""
    rng = np.random.default_rng(seed)
    phases = rng.uniform(0.0, 2.0 * np.pi, size=(len(COORDINATES), int(in_band.sum())))
    spectrum = np.zeros((len(COORDINATES), frequency.size), dtype=complex)
    # numpy's irfft: x_k = (1/N) sum X_j e^{2 pi i j k / N}; a cosine of amplitude A
    # and phase theta has X_j = N A e^{i theta} / 2.
    spectrum[:, in_band] = 0.5 * n_periodic * weights[:, None] * amplitude * np.exp(1j * phases)
    position = np.fft.irfft(spectrum, n=n_periodic, axis=1)
    rate = np.fft.irfft(spectrum * (2j * np.pi * frequency), n=n_periodic, axis=1)
    # Periodic over N h: the closing sample equals the first one exactly.
    position = np.concatenate([position, position[:, :1]], axis=1).T
    rate = np.concatenate([rate, rate[:, :1]], axis=1).T
    return position, rate


def sine(amplitude: float, frequency: float, duration: float, step: float, *,
         axis: str = "z", phase: float = 0.0, t0: float = 0.0) -> BaseMotion:
    """``A sin(2 pi f (t - t0) + phase)`` on one axis, rate ``A 2 pi f cos(...)``.

    ``amplitude`` in m (translations) or rad (rotations), ``frequency`` in Hz,
    ``phase`` in rad. The frequency must lie below the Nyquist frequency 1/(2 step).
    """
    grid = _grid(duration, step, t0)
    index = _axis_index(axis, "axis")
    _finite("amplitude", amplitude)
    _finite("phase", phase)
    _below_nyquist("frequency", frequency, step)
    argument = 2.0 * np.pi * frequency * (grid - t0) + phase
    position = np.zeros((grid.size, 6))
    rate = np.zeros((grid.size, 6))
    position[:, index] = amplitude * np.sin(argument)
    rate[:, index] = amplitude * 2.0 * np.pi * frequency * np.cos(argument)
    metadata = {"kind": "sine",
                "parameters": {"amplitude": amplitude, "frequency_hz": frequency,
                               "duration_s": duration, "step_s": step, "axis": axis,
                               "phase_rad": phase, "t0_s": t0},
                "seed": None}
    return BaseMotion(grid, position, rate, metadata)


def swept_sine(amplitude: float, f_start: float, f_stop: float, duration: float,
               step: float, *, axis: str = "z", logarithmic: bool = True,
               phase: float = 0.0, t0: float = 0.0) -> BaseMotion:
    """Constant-amplitude sweep from ``f_start`` to ``f_stop`` (Hz) over the grid span T.

    ``x = A sin(theta(tau) + phase)``, ``tau = t - t0``, with instantaneous frequency
    ``f(tau) = f_start (f_stop/f_start)^(tau/T)`` (logarithmic) or
    ``f_start + (f_stop - f_start) tau/T`` (linear) and ``theta = 2 pi int_0^tau f``.
    The rate is exact: ``A 2 pi f(tau) cos(theta + phase)``. ``f_stop < f_start``
    sweeps downwards.
    """
    grid = _grid(duration, step, t0)
    index = _axis_index(axis, "axis")
    _finite("amplitude", amplitude)
    _finite("phase", phase)
    _below_nyquist("f_start", f_start, step)
    _below_nyquist("f_stop", f_stop, step)
    tau = grid - t0
    span = tau[-1]
    if logarithmic and f_start != f_stop:
        growth = math.log(f_stop / f_start)
        instantaneous = f_start * np.exp(growth * tau / span)
        theta = 2.0 * np.pi * f_start * span / growth * np.expm1(growth * tau / span)
    else:
        instantaneous = f_start + (f_stop - f_start) * tau / span
        theta = 2.0 * np.pi * (f_start * tau + 0.5 * (f_stop - f_start) * tau ** 2 / span)
    position = np.zeros((grid.size, 6))
    rate = np.zeros((grid.size, 6))
    position[:, index] = amplitude * np.sin(theta + phase)
    rate[:, index] = amplitude * 2.0 * np.pi * instantaneous * np.cos(theta + phase)
    metadata = {"kind": "swept_sine",
                "parameters": {"amplitude": amplitude, "f_start_hz": f_start,
                               "f_stop_hz": f_stop, "duration_s": duration, "step_s": step,
                               "axis": axis, "logarithmic": bool(logarithmic),
                               "phase_rad": phase, "t0_s": t0},
                "seed": None}
    return BaseMotion(grid, position, rate, metadata)


def recorded_floor_motion(path: str | Path, step: float, *,
                          quantity: Quantity = "acceleration",
                          columns: Mapping[str, str] | None = None,
                          time_column: str | None = None, scale: float = 1.0,
                          highpass_hz: float = 0.5, t0: float = 0.0,
                          duration: float | None = None) -> BaseMotion:
    """Base motion from a recorded floor measurement in a CSV file.

    The file has one header row of column names (lines starting with ``#`` before
    it are skipped), comma-separated numbers, a time column (s) and one column per
    measured axis. Processing, in order:

    1. the record is put on a uniform grid at its own (median) sample interval,
       by linear interpolation if the time stamps are not uniform;
    2. the linear trend is removed (sensor offset), the first and last
       ``1/highpass_hz`` seconds are faded in/out (Tukey window) and the record is
       zero-padded to twice its length;
    3. in the frequency domain the quantity is divided by ``(i 2 pi f)^p`` (p = 0, 1, 2
       for displacement, velocity, acceleration) and multiplied by zero-phase
       4th-order Butterworth magnitudes: a high-pass at ``highpass_hz`` (removes
       integration drift) and, when ``step`` is coarser than the record, a low-pass
       at ``0.4/step`` (anti-aliasing). Displacement and rate come from the same
       spectrum, so the rate is the derivative of the displacement;
    4. both are put on ``t0 + k*step`` by a cubic Hermite interpolant through the
       displacement samples with the rate as slopes.

    The first and last ``metadata["parameters"]["settling_s"]`` = ``2.5/highpass_hz``
    seconds carry the taper and filter transients; use the interior. The record must
    last at least ``10/highpass_hz``.

    Parameters
    ----------
    quantity : what the axis columns contain (SI after ``scale``).
    columns : mapping coordinate -> column name; default: every column named like a
        coordinate (``x, y, z, phi_x, phi_y, phi_z``).
    time_column : name of the time column; default the first of ``time_s, time, t``.
    scale : factor applied to the axis columns (e.g. 9.80665 for data in g).
    """
    path = Path(path)
    _positive("step", step)
    _positive("highpass_hz", highpass_hz)
    _finite("scale", scale)
    quantity = _quantity(quantity, "quantity")
    time_recorded, values, columns, time_column = _read_record(path, columns, time_column)
    values = values * scale
    dt, span, t_uniform, uniform = _uniform_record(time_recorded, values)
    # The taper lasts 1/highpass_hz; the zero-phase high-pass then needs about as long
    # again to forget the record's ends (measured: error < 0.1 % of a 5 Hz sine
    # beyond 2.5/highpass_hz with the 0.5 Hz default).
    settling = 2.5 / highpass_hz
    if t_uniform.size * dt < 4.0 * settling * (1 - 1e-9):
        raise DisturbanceError(
            f"{path}: the record lasts {t_uniform.size * dt:.6g} s; with highpass_hz = "
            f"{highpass_hz} Hz at least 10/highpass_hz = {4.0 * settling:.6g} s are needed "
            "(or raise highpass_hz)")
    lowpass_hz = 0.4 / step if step > dt * (1 + 1e-9) else None
    displacement, velocity = _integrated_record(uniform, dt, quantity, highpass_hz, lowpass_hz)
    # 4. onto the requested grid
    grid = _grid(span if duration is None else min(duration, span), step, 0.0)
    hermite = interpolate.CubicHermiteSpline(t_uniform, displacement, velocity, axis=0)
    position = np.zeros((grid.size, 6))
    rate = np.zeros((grid.size, 6))
    indices = [COORDINATES.index(axis) for axis in columns]
    position[:, indices] = hermite(grid)
    rate[:, indices] = hermite(grid, 1)
    metadata = {"kind": "recorded_floor_motion",
                "parameters": {"file": str(path), "quantity": quantity,
                               "columns": dict(columns), "time_column": time_column,
                               "scale": scale, "highpass_hz": highpass_hz,
                               "lowpass_hz": lowpass_hz, "record_step_s": dt,
                               "step_s": step, "t0_s": t0, "settling_s": settling},
                "seed": None}
    return BaseMotion(grid + t0, position, rate, metadata)


def _read_record(path: Path, columns: Mapping[str, str] | None, time_column: str | None):
    """``(time, values, columns, time_column)`` of a floor record (CSV): strictly
    increasing times and one value column per axis; the columns found when not given."""
    lines = _read_lines(path)
    body, header = _csv_header(path, lines)
    if time_column is None:
        time_column = next((n for n in ("time_s", "time", "t") if n in header), None)
        if time_column is None:
            raise DisturbanceError(f"{path}: no time column (looked for time_s, time, t; "
                                   f"header has {', '.join(header)}); pass time_column=")
    if columns is None:
        columns = {name: name for name in COORDINATES if name in header}
        if not columns:
            raise DisturbanceError(f"{path}: no column named like a coordinate "
                                   f"({', '.join(COORDINATES)}); header has "
                                   f"{', '.join(header)}; pass columns={{axis: column}}")
    for axis in columns:
        _axis_index(axis, "columns")
    wanted = [time_column, *columns.values()]
    missing = [name for name in wanted if name not in header]
    if missing:
        raise DisturbanceError(f"{path}: missing column(s) {', '.join(missing)}; header has "
                               f"{', '.join(header)}")
    table, line_numbers = _parse_numbers(path, lines, body, header, wanted)
    time_recorded = table[:, 0]
    if time_recorded.size < 4:
        raise DisturbanceError(f"{path}: at least 4 samples are needed, got {time_recorded.size}")
    decreasing = np.flatnonzero(np.diff(time_recorded) <= 0)
    if decreasing.size:
        k = int(decreasing[0]) + 1
        raise DisturbanceError(
            f"{path}: line {line_numbers[k]}: column {time_column!r} must be strictly "
            f"increasing; t = {float(time_recorded[k])!r} does not exceed "
            f"t = {float(time_recorded[k - 1])!r} on line {line_numbers[k - 1]}"
            + (f" (and {decreasing.size - 1} more places)" if decreasing.size > 1 else ""))
    return time_recorded, table[:, 1:], columns, time_column


def _uniform_record(time_recorded: np.ndarray, values: np.ndarray):
    """Step 1: ``(dt, span, t, values)`` on a uniform grid from 0 at the record's own
    (median) sample interval, linearly interpolated when the stamps are not uniform."""
    dt = float(np.median(np.diff(time_recorded)))
    span = time_recorded[-1] - time_recorded[0]
    if np.allclose(np.diff(time_recorded), dt, rtol=1e-6, atol=0.0):
        return dt, span, time_recorded - time_recorded[0], values
    t_uniform = np.arange(int(math.floor(span / dt + 1e-9)) + 1) * dt
    uniform = np.column_stack([np.interp(t_uniform, time_recorded - time_recorded[0], v)
                               for v in values.T])
    return dt, span, t_uniform, uniform


def _integrated_record(uniform: np.ndarray, dt: float, quantity: str, highpass_hz: float,
                       lowpass_hz: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Steps 2 and 3: displacement and its rate from one spectrum of the detrended,
    tapered and zero-padded record, high-passed (and low-passed) with zero phase."""
    n = uniform.shape[0]
    taper = signal.windows.tukey(n, alpha=2.0 / (highpass_hz * n * dt))
    prepared = signal.detrend(uniform, axis=0, type="linear") * taper[:, None]
    n_fft = scipy_fft.next_fast_len(2 * n, real=True)
    frequency = np.fft.rfftfreq(n_fft, dt)
    spectrum = np.fft.rfft(prepared, n=n_fft, axis=0)
    omega = 2.0 * np.pi * frequency
    with np.errstate(divide="ignore", invalid="ignore"):
        response = 1.0 / np.sqrt(1.0 + (highpass_hz / frequency) ** 8)
        integrator = np.where(frequency > 0, (1j * omega) ** (-_DERIVATIVE_ORDER[quantity]), 0.0)
    if lowpass_hz is not None:
        response = response / np.sqrt(1.0 + (frequency / lowpass_hz) ** 8)
    response[0] = 0.0
    displacement_spectrum = spectrum * (response * integrator)[:, None]
    displacement = np.fft.irfft(displacement_spectrum, n=n_fft, axis=0)[:n]
    velocity = np.fft.irfft(displacement_spectrum * (1j * omega)[:, None], n=n_fft, axis=0)[:n]
    return displacement, velocity


def excited_band(motion: BaseMotion) -> tuple[float, float] | None:
    """(f_lo, f_hi) in Hz: the band in which the generator put the motion's power, from
    its metadata (random and VC floors: their band; a sine: its frequency twice; a
    sweep: its start and stop; a recorded floor: its high-pass corner to its low-pass
    or Nyquist; a sum: the span of its parts). None when the metadata does not say
    (a motion read from a file of another origin). Outside this band an H1 estimate
    divides noise by noise."""
    return _band_of(motion.metadata)


def _band_of(metadata: Mapping[str, Any]) -> tuple[float, float] | None:
    kind = metadata.get("kind")
    p = metadata.get("parameters", {}) or {}
    if kind in ("band_limited_random", "floor_motion"):
        return float(p["f_lo_hz"]), float(p["f_hi_hz"])
    if kind == "sine":
        return float(p["frequency_hz"]), float(p["frequency_hz"])
    if kind == "swept_sine":
        lo, hi = sorted((float(p["f_start_hz"]), float(p["f_stop_hz"])))
        return lo, hi
    if kind == "recorded_floor_motion":
        top = p.get("lowpass_hz") or 0.5 / float(p["record_step_s"])
        return float(p["highpass_hz"]), float(top)
    if kind == "sum":
        bands = [b for b in (_band_of(c) for c in metadata.get("components", [])) if b]
        if bands:
            return min(b[0] for b in bands), max(b[1] for b in bands)
    return None


#: PSD columns a PSD file may hold (one of them), and the quantity each describes
PSD_COLUMNS = {"displacement_psd_m2_per_hz": "displacement",
               "velocity_psd_m2_per_s2_per_hz": "velocity",
               "acceleration_psd_m2_per_s4_per_hz": "acceleration"}


def read_psd_csv(path: str | Path) -> tuple[np.ndarray, str]:
    """A one-sided base-motion PSD from a CSV file: ``(table, quantity)`` for
    :func:`band_limited_random` (``psd=table, quantity=quantity``).

    Lines starting with ``#`` are skipped; the header names ``frequency_hz`` and exactly
    one of ``displacement_psd_m2_per_hz``, ``velocity_psd_m2_per_s2_per_hz``,
    ``acceleration_psd_m2_per_s4_per_hz`` (SI units in the name); frequencies positive
    and increasing, values positive (interpolated log-log between rows)."""
    path = Path(path)
    lines = _read_lines(path)
    body, header = _csv_header(path, lines)
    found = [c for c in PSD_COLUMNS if c in header]
    if "frequency_hz" not in header or len(found) != 1:
        raise DisturbanceError(f"{path}: a PSD file needs the columns frequency_hz and one of "
                               f"{', '.join(PSD_COLUMNS)}; header has {', '.join(header)}")
    table, _ = _parse_numbers(path, lines, body, header, ["frequency_hz", found[0]])
    try:
        _psd_function(table)
    except DisturbanceError as exc:
        raise DisturbanceError([f"{path}: {p}" for p in exc.problems]) from None
    return table, PSD_COLUMNS[found[0]]


# -------------------------------------------------------------- vibration criteria

def vc_velocity_psd(curve: str) -> Callable[[np.ndarray], np.ndarray]:
    """One-sided velocity PSD ((m/s)^2/Hz) equivalent to a VC curve.

    A band of centre f and width ``f (2^(1/6) - 2^(-1/6))`` holding the curve's rms
    velocity v has a PSD ``v^2 / (f (2^(1/6) - 2^(-1/6)))``; this is evaluated as a
    smooth function of f (so it falls as 1/f). The VC curves are defined from the
    1 Hz to the 80 Hz band; outside that range the function continues the formula.
    """
    limit = _vc_limit(curve)

    def psd(frequency: np.ndarray) -> np.ndarray:
        frequency = np.asarray(frequency, dtype=float)
        return limit ** 2 / (_THIRD_OCTAVE_RELATIVE_BANDWIDTH * frequency)

    psd.__name__ = f"vc_velocity_psd({_vc_name(curve)})"
    psd.__qualname__ = psd.__name__
    return psd


def floor_motion(curve: str, duration: float, step: float, *,
                 axes: Mapping[str, float] | Sequence[str] = ("z",),
                 seed: int | None = None, f_lo: float | None = None,
                 f_hi: float | None = None, t0: float = 0.0) -> BaseMotion:
    """Random floor motion whose third-octave rms velocity lies on a VC curve.

    By default (no ``f_lo``, ``f_hi``) the band levels are deterministic: the record is
    a sum of cosines on the grid lines j / (N h) with random phases, and the lines whose
    frequency falls in each third-octave band from 1 to 80 Hz (base-10 edges,
    0.891 .. 89.1 Hz) share exactly the curve's band power v^2, in proportion to 1/f
    (the :func:`vc_velocity_psd` shape within the band). So the record meets its own
    curve with every seed: :meth:`BaseMotion.third_octave` measures each band at the
    curve's level to rounding (relative 1e-12), and the velocity is on the curve in
    every band. Every band needs at least one line (lines are 1/duration apart; 4.3 s,
    the inverse width of the 1 Hz band, guarantees it). A Welch estimate of a finite record
    (:func:`third_octave_rms_velocity`) still scatters around the curve: that is the
    estimator's variance, not the floor's.

    With ``f_lo`` or ``f_hi`` the motion is instead :func:`band_limited_random` with
    the VC velocity PSD over [f_lo, f_hi] (band levels then random, within about 1 dB
    above 8 Hz for 60 s). Only translations (x, y, z) may be given; a weight scales the
    level of that axis (1 = on the curve).

    Examples
    --------
    >>> motion = floor_motion("VC-C", duration=20.0, step=1e-3, axes=("x", "z"), seed=7)
    >>> motion.metadata["parameters"]["curve"], motion.meets("VC-C", axis="z")
    ('VC-C', True)
    """
    name = _vc_name(curve)
    weights = _axis_weights(axes)
    rotational = [c for c, w in zip(COORDINATES, weights) if w != 0 and c not in _TRANSLATIONS]
    if rotational:
        raise DisturbanceError(f"axes: {', '.join(rotational)} rotational; VC curves define "
                               f"translational velocity (x, y, z only)")
    centre, lower, upper = third_octave_bands(VC_FIRST_BAND_HZ, VC_LAST_BAND_HZ)
    if f_lo is not None or f_hi is not None:
        motion = band_limited_random(
            vc_velocity_psd(name), duration, step, quantity="velocity", axes=axes,
            f_lo=float(lower[0]) if f_lo is None else f_lo,
            f_hi=float(upper[-1]) if f_hi is None else f_hi, seed=seed, t0=t0)
        metadata = dict(motion.metadata)
        levels = "random (band_limited_random with the VC velocity PSD)"
    else:
        grid = _grid(duration, step, t0)
        _check_band(float(lower[0]), float(upper[-1]), step, None)
        seed = _seed(seed)
        n_periodic = grid.size - 1
        df = 1.0 / (n_periodic * step)
        frequency = np.fft.rfftfreq(n_periodic, step)
        band = _band_index(frequency, lower, upper)
        in_band = band >= 0
        empty = [f"{c:.3g}" for k, c in enumerate(centre) if not np.any(band == k)]
        if empty:
            raise DisturbanceError(
                f"duration: {duration} s gives lines every {df:.3g} Hz, none in the "
                f"{', '.join(empty)} Hz band(s); at least {1.0 / (upper[0] - lower[0]):.3g} s "
                "are needed for the 1 Hz band")
        f_band, k_band = frequency[in_band], band[in_band]
        # velocity amplitude a_j of each line: sum over the band of a_j^2 / 2 = v^2
        shape = 1.0 / f_band
        totals = np.bincount(k_band, weights=shape, minlength=centre.size)
        velocity_amplitude = np.sqrt(2.0 * VC_CURVES[name] ** 2 * shape / totals[k_band])
        amplitude = velocity_amplitude / (2.0 * np.pi * f_band)
        position, rate = _random_lines(n_periodic, step, frequency, in_band, amplitude, weights,
                                       seed)
        motion = BaseMotion(grid, position, rate)
        metadata = {"kind": "floor_motion",
                    "parameters": {"duration_s": duration, "step_s": step, "t0_s": t0,
                                   "f_lo_hz": float(lower[0]), "f_hi_hz": float(upper[-1]),
                                   "axes": _weights_record(weights),
                                   "frequency_resolution_hz": df},
                    "seed": seed}
        levels = "deterministic: every band on the curve"
    metadata["kind"] = "floor_motion"
    metadata["parameters"] = {"curve": name, "rms_velocity_m_per_s": VC_CURVES[name],
                              "band_levels": levels, **metadata["parameters"]}
    return BaseMotion(motion.time, motion.position, motion.rate, metadata)


def _band_index(frequency: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Index of the band [lower, upper) holding each frequency, -1 outside every band."""
    k = np.searchsorted(lower, frequency, side="right") - 1
    inside = (k >= 0) & (frequency < upper[np.clip(k, 0, upper.size - 1)])
    return np.where(inside, k, -1)


def third_octave_bands(f_lo: float = VC_FIRST_BAND_HZ, f_hi: float = VC_LAST_BAND_HZ
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre, lower and upper frequency (Hz) of the third-octave bands whose nominal
    centres lie in [f_lo, f_hi].

    Base-10 bands (IEC 61260-1): exact centres ``10^(n/10)`` Hz (nominal 1, 1.25, 1.6,
    2, ..., 8, 10, ..., 80), edges ``10^((n -/+ 1/2)/10)`` Hz.
    """
    _positive("f_lo", f_lo)
    _positive("f_hi", f_hi)
    if f_hi < f_lo:
        raise DisturbanceError(f"f_hi ({f_hi}) must not be below f_lo ({f_lo})")
    numbers = np.arange(round(10 * math.log10(f_lo)), round(10 * math.log10(f_hi)) + 1)
    centre = 10.0 ** (numbers / 10.0)
    lower, upper = _third_octave_edges(centre)
    return centre, lower, upper


def third_octave_rms_velocity(values: np.ndarray, fs: float, *,
                              quantity: Quantity = "velocity",
                              f_lo: float = VC_FIRST_BAND_HZ, f_hi: float = VC_LAST_BAND_HZ,
                              method: Literal["welch", "periodogram"] = "welch"
                              ) -> ThirdOctaveSpectrum:
    """One-third-octave band rms velocity (m/s) of a measured or simulated signal.

    ``method="welch"`` (default, for measured signals): the velocity PSD is estimated
    with ``scipy.signal.welch`` (Hann window, 50 % overlap, segments long enough for a
    resolution of a quarter of the narrowest band) and integrated over each band, bins
    cut by a band edge counted by their overlap. ``method="periodogram"``: one FFT of
    the whole record without a window, each line counted in the band [lower, upper)
    that holds it; exact for a record that is one period of a sum of cosines on the
    FFT's lines (the generated floors: :meth:`BaseMotion.third_octave`), leaky for
    anything else. ``quantity`` says what ``values`` is (m, m/s or m/s^2);
    displacement and acceleration are converted by (2 pi f)^(+/-2).

    Examples
    --------
    >>> import numpy as np
    >>> motion = floor_motion("VC-D", duration=30.0, step=1e-3, seed=3)
    >>> spectrum = third_octave_rms_velocity(motion.axis("z")[1], fs=1000.0)
    >>> bool(np.all(np.abs(spectrum.margin_db("VC-D")[9:]) < 1.0))
    True
    """
    values = np.asarray(values, dtype=float)
    quantity = _quantity(quantity, "quantity")
    _positive("fs", fs)
    if values.ndim != 1:
        raise DisturbanceError(f"values must be a 1-D signal, got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        raise DisturbanceError(f"values has non-finite samples at index {_first_bad(values)}")
    centre, lower, upper = third_octave_bands(f_lo, f_hi)
    if upper[-1] >= 0.5 * fs:
        raise DisturbanceError(f"f_hi: the {centre[-1]:.3g} Hz band reaches {upper[-1]:.3g} Hz, "
                               f"above the Nyquist frequency {0.5 * fs:.6g} Hz of fs")
    if method == "periodogram":
        frequency = np.fft.rfftfreq(values.size, 1.0 / fs)
        spectrum = np.fft.rfft(values)
        power = 2.0 * np.abs(spectrum) ** 2 / values.size ** 2
        power[0] = 0.0
        if values.size % 2 == 0:
            power[-1] *= 0.5  # the Nyquist line appears once
        with np.errstate(divide="ignore"):
            power = power * (2.0 * np.pi * frequency) ** (2 * (1 - _DERIVATIVE_ORDER[quantity]))
        power[0] = 0.0
        band = _band_index(frequency, lower, upper)
        rms = np.sqrt(np.bincount(band[band >= 0], weights=power[band >= 0],
                                  minlength=centre.size))
        return ThirdOctaveSpectrum(centre, lower, upper, rms)
    if method != "welch":
        raise DisturbanceError(f"method must be 'welch' or 'periodogram', got {method!r}")
    resolution = (upper[0] - lower[0]) / 4.0
    nperseg = int(math.ceil(fs / resolution))
    if values.size < nperseg:
        raise DisturbanceError(
            f"values: {values.size / fs:.3g} s is too short for the {centre[0]:.3g} Hz band; "
            f"at least {nperseg / fs:.3g} s are needed (or raise f_lo)")
    frequency, density = signal.welch(values, fs=fs, window="hann", nperseg=nperseg,
                                      detrend="constant")
    with np.errstate(divide="ignore"):
        velocity_density = density * (2.0 * np.pi * frequency) ** (
            2 * (1 - _DERIVATIVE_ORDER[quantity]))
    velocity_density[0] = 0.0
    df = frequency[1] - frequency[0]
    bin_lo, bin_hi = frequency - 0.5 * df, frequency + 0.5 * df
    overlap = np.clip(np.minimum(bin_hi[None, :], upper[:, None])
                      - np.maximum(bin_lo[None, :], lower[:, None]), 0.0, None)
    rms = np.sqrt(overlap @ velocity_density)
    return ThirdOctaveSpectrum(centre, lower, upper, rms)


# --------------------------------------------------------------------------- helpers

def _grid(duration: float, step: float, t0: float) -> np.ndarray:
    _positive("step", step)
    _positive("duration", duration)
    _finite("t0", t0)
    # Points t0 + k*step (no accumulated drift), clipped at the stop time.
    count = int(math.floor(duration / step * (1.0 + 1e-12)))
    if count < 1:
        raise DisturbanceError(f"duration ({duration} s) must be at least one step ({step} s)")
    return t0 + np.arange(count + 1) * step


def _positive(name: str, value: Any) -> None:
    if not (isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value)
            and value > 0):
        raise DisturbanceError(f"{name} must be a positive finite number, got {value!r}")


def _finite(name: str, value: Any) -> None:
    if not (isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value)):
        raise DisturbanceError(f"{name} must be a finite number, got {value!r}")


def _below_nyquist(name: str, frequency: float, step: float) -> None:
    _positive(name, frequency)
    if frequency >= 0.5 / step:
        raise DisturbanceError(f"{name} ({frequency} Hz) must lie below the Nyquist frequency "
                               f"1/(2 step) = {0.5 / step:.6g} Hz")


def _quantity(value: str, name: str) -> str:
    if value not in QUANTITIES:
        raise DisturbanceError(f"{name} must be one of {', '.join(QUANTITIES)}, got {value!r}")
    return value


def _axis_index(axis: str, name: str) -> int:
    try:
        return COORDINATES.index(axis)
    except ValueError:
        raise DisturbanceError(f"{name}: unknown coordinate {axis!r}; expected one of "
                               f"{', '.join(COORDINATES)}") from None


def _axis_weights(axes: Mapping[str, float] | Sequence[str]) -> np.ndarray:
    if isinstance(axes, str):
        axes = (axes,)
    items = axes.items() if isinstance(axes, Mapping) else ((a, 1.0) for a in axes)
    weights = np.zeros(len(COORDINATES))
    for axis, weight in items:
        index = _axis_index(axis, "axes")
        _finite(f"axes[{axis!r}]", weight)
        weights[index] = weight
    if not np.any(weights):
        raise DisturbanceError("axes: no axis with a non-zero weight")
    return weights


def _weights_record(weights: np.ndarray) -> dict[str, float]:
    return {c: float(w) for c, w in zip(COORDINATES, weights) if w != 0}


def _psd_function(psd: Any) -> tuple[Callable, Any, tuple[float, float] | None]:
    """The PSD as a function, a JSON record of it and the table range (None for callables)."""
    if callable(psd):
        return psd, {"callable": getattr(psd, "__qualname__", repr(psd))}, None
    table = np.asarray(psd, dtype=float)
    if table.ndim != 2 or table.shape[1] != 2 or table.shape[0] < 2:
        raise DisturbanceError(f"psd table must have shape (m >= 2, 2) of (frequency_hz, value) "
                               f"rows, got shape {table.shape}")
    problems = []
    for row, (f, value) in enumerate(table.tolist()):
        if not (math.isfinite(f) and f > 0):
            problems.append(f"psd table row {row}: frequency {f!r} Hz must be positive")
        if not (math.isfinite(value) and value > 0):
            problems.append(f"psd table row {row}: value {value!r} must be positive "
                            f"(log-log interpolation)")
        if row and f <= table[row - 1, 0]:
            problems.append(f"psd table row {row}: frequency {f!r} Hz does not exceed the row "
                            f"before ({float(table[row - 1, 0])!r} Hz)")
    if problems:
        raise DisturbanceError(problems)
    log_f, log_s = np.log(table[:, 0]), np.log(table[:, 1])

    def interpolated(frequency: np.ndarray) -> np.ndarray:
        log_frequency = np.log(frequency)
        inside = (log_frequency >= log_f[0]) & (log_frequency <= log_f[-1])
        return np.where(inside, np.exp(np.interp(log_frequency, log_f, log_s)), 0.0)

    record = {"table_hz_value": table.tolist()}
    return interpolated, record, (float(table[0, 0]), float(table[-1, 0]))


def _evaluate_psd(function: Callable, frequency: np.ndarray) -> np.ndarray:
    values = np.broadcast_to(np.asarray(function(frequency), dtype=float), frequency.shape)
    bad = ~np.isfinite(values) | (values < 0)
    if np.any(bad):
        f = frequency[np.argmax(bad)]
        raise DisturbanceError(f"psd returned {float(values[np.argmax(bad)])!r} at {f:.6g} Hz; "
                               f"it must be finite and non-negative")
    return values


def _check_band(f_lo: float, f_hi: float, step: float,
                table_range: tuple[float, float] | None) -> None:
    _positive("f_lo", f_lo)
    _positive("f_hi", f_hi)
    if f_hi <= f_lo:
        raise DisturbanceError(f"f_hi ({f_hi} Hz) must exceed f_lo ({f_lo} Hz)")
    if f_hi >= 0.5 / step:
        raise DisturbanceError(f"f_hi ({f_hi} Hz) must lie below the Nyquist frequency "
                               f"1/(2 step) = {0.5 / step:.6g} Hz; reduce step or f_hi")
    if table_range is not None and (f_lo < table_range[0] or f_hi > table_range[1]):
        raise DisturbanceError(f"[f_lo, f_hi] = [{f_lo}, {f_hi}] Hz reaches outside the psd "
                               f"table ({table_range[0]} .. {table_range[1]} Hz)")


def _seed(seed: int | None) -> int:
    if seed is None:
        return int(np.random.SeedSequence().entropy)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise DisturbanceError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def _vc_name(curve: str) -> str:
    name = str(curve).strip().upper()
    if name not in VC_CURVES:
        raise DisturbanceError(f"curve: unknown vibration criterion {curve!r}; known curves are "
                               f"{', '.join(VC_CURVES)}")
    return name


def _vc_limit(curve: str) -> float:
    return VC_CURVES[_vc_name(curve)]


def _third_octave_edges(centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return centre * 10.0 ** -0.05, centre * 10.0 ** 0.05


def _first_bad(array: np.ndarray) -> int:
    bad = ~np.isfinite(array)
    return int(np.argmax(bad.reshape(bad.shape[0], -1).any(axis=1)))


def _read_lines(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        raise DisturbanceError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DisturbanceError(f"{path}: cannot read ({exc})") from None


def _csv_header(path: Path, lines: list[str]) -> tuple[int, list[str]]:
    """The index of the header line (the first that is neither blank nor a ``#`` comment)
    and its column names."""
    body = 0
    while body < len(lines) and (lines[body].startswith("#") or not lines[body].strip()):
        body += 1
    if body >= len(lines):
        raise DisturbanceError(f"{path}: no header line with column names")
    return body, [name.strip() for name in next(csv.reader([lines[body]]))]


def _parse_numbers(path: Path, lines: list[str], header_line: int, header: list[str],
                   wanted: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """The named columns of every data line and the file line numbers of the rows;
    one error lists every bad cell."""
    positions = [header.index(name) for name in wanted]
    rows, numbers, problems = [], [], []
    reader = csv.reader(lines[header_line + 1:])
    for offset, cells in enumerate(reader):
        line = header_line + 2 + offset
        if not cells or (len(cells) == 1 and not cells[0].strip()):
            continue
        if len(cells) != len(header):
            problems.append(f"{path}: line {line}: {len(cells)} fields, header has {len(header)}")
            continue
        row = []
        for name, position in zip(wanted, positions):
            text = cells[position].strip()
            try:
                value = float(text)
            except ValueError:
                problems.append(f"{path}: line {line}, column {name!r}: {text!r} is not a number")
                value = math.nan
            else:
                if not math.isfinite(value):
                    problems.append(f"{path}: line {line}, column {name!r}: {text} is not finite")
            row.append(value)
        rows.append(row)
        numbers.append(line)
    if problems:
        raise DisturbanceError(problems)
    if not rows:
        raise DisturbanceError(f"{path}: no data rows after the header")
    return np.array(rows, dtype=float), np.array(numbers)
