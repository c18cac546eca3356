"""Reading and writing campaigns: ``campaign.toml`` plus FRF or time-series files.

The format is ``avis-campaign/1`` (docs/campaign-format.md). A campaign is a folder
holding ``campaign.toml``; each ``[[test]]`` names its data, either

* ``data = "<file>"``: a measured FRF, as CSV (columns ``frequency_hz, real, imag`` and
  optionally ``coherence, averages``) or as a UFF file with a dataset 58 FRF
  (function type 4; an optional function-type-6 dataset holds the coherence), or
* ``timeseries = "<file>"``: a CSV record (``time_s``, one ``v_<actuator>`` column per
  driven actuator, ``response``) from which avis estimates H1 and the coherence by
  Welch averaging (:func:`avis.spectra.h1_estimate`).

:func:`load_campaign` checks everything and raises one
:class:`~avis.identification.campaign.CampaignError` listing every problem with its
file and field or line. :func:`save_campaign` writes a campaign that
:func:`load_campaign` reads back exactly (floats with 17 significant digits in CSV,
IEEE doubles in binary UFF).

Examples
--------
>>> from avis.identification.campaign_io import load_campaign, save_campaign   # doctest: +SKIP
>>> campaign = load_campaign("campaigns/reference")                            # doctest: +SKIP
>>> save_campaign(campaign, "out/as_uff", data_format="uff")                   # doctest: +SKIP
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Mapping, Sequence

import numpy as np

from ..physics import TableDescription, TableError, load_table, reference_table, save_table
from ..physics.files import atomic_folder
from ..spectra import FrfEstimate, h1_estimate, zero_order_hold_response
from .campaign import Campaign, CampaignError, FrfTest

__all__ = ["FORMAT", "QUANTITIES", "TimeSeries", "load_campaign", "save_campaign",
           "read_timeseries_csv"]

FORMAT = "avis-campaign/1"
QUANTITIES: tuple[str, ...] = ("displacement", "velocity", "acceleration")
QUANTITY_UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s2"}
#: Power of (j omega) that turns displacement into the quantity.
_ORDER = {"displacement": 0, "velocity": 1, "acceleration": 2}
_AXES = ("x", "y", "z")

#: UFF dataset 58 "specific data type" of the ordinate for each quantity.
UFF_SPEC_TYPE = {"displacement": 8, "velocity": 11, "acceleration": 12}
_UFF_FRF, _UFF_COHERENCE, _UFF_FREQUENCY = 4, 6, 18
_UFF_SUFFIXES = (".uff", ".unv", ".uf")

_TEST_FIELDS = ("id", "drive", "response", "quantity", "level", "data", "timeseries",
                "recorded", "segment_s", "overlap", "band_hz", "drive_hold_s")
_TOP_FIELDS = ("format", "name", "description", "table", "test")
#: At most this many line problems are listed per file (then a count of the rest).
_MAX_LINE_PROBLEMS = 20
#: Voltage columns may depart from one signal times the weights by this relative rms:
#: tolerates channel noise 40 dB down, catches a wrong sign or weight in campaign.toml.
_PATTERN_TOLERANCE = 1e-2
#: Sample times may depart from t0 + k h by this fraction of h.
_UNIFORM_TOLERANCE = 1e-3

Quantity = Literal["displacement", "velocity", "acceleration"]


# --------------------------------------------------------------------------- time series
@dataclass(frozen=True, eq=False)
class TimeSeries:
    """A drive-response record of one test, the content of a ``timeseries`` file.

    ``time_s`` (s) is uniformly sampled; ``voltages`` maps each driven actuator to its
    voltage (V); ``response`` is the recorded response in the unit of ``recorded``
    (m, m/s or m/s^2). ``segment_s`` (s), ``overlap`` (fraction) and ``band_hz``
    (kept frequencies, Hz) set the Welch H1 estimate; they are written to
    campaign.toml with the test. ``drive_hold_s`` (s): the voltages are the samples of a
    staircase held that long (a DAC, or the co-simulation's zero-order hold); the H1 is
    then divided by the hold's response (:func:`avis.spectra.zero_order_hold_response`)
    so that it refers to the analog drive, as an analyser measuring the drive would.
    """

    time_s: np.ndarray
    voltages: Mapping[str, np.ndarray]
    response: np.ndarray
    recorded: Quantity = "displacement"
    segment_s: float = 4.0
    overlap: float = 0.5
    band_hz: tuple[float, float] | None = None
    drive_hold_s: float | None = None

    @property
    def sample_rate_hz(self) -> float:
        """From the whole span, rounded to 12 significant digits: sample times written
        as decimals (or summed in floating point) carry errors of a few ulps, and the
        nominal rate (1000 Hz, not 1000.0000000000001) keeps the Welch bins exact."""
        t = self.time_s
        return float(f"{(t.size - 1) / float(t[-1] - t[0]):.12g}")

    def drive_signal(self, drive: Mapping[str, float]) -> tuple[np.ndarray, float]:
        """The one signal u (V) with voltages = weight * u, by least squares, and the
        relative rms residual of the voltage columns against that pattern."""
        names = [a for a, w in drive.items() if w != 0.0]
        weights = np.array([float(drive[a]) for a in names])
        V = np.column_stack([np.asarray(self.voltages[a], dtype=float) for a in names])
        u = V @ weights / float(weights @ weights)
        norm = float(np.linalg.norm(V))
        residual = float(np.linalg.norm(V - np.outer(u, weights))) / norm if norm > 0 else 0.0
        return u, residual

    def frf(self, drive: Mapping[str, float], quantity: Quantity) -> FrfEstimate:
        """H1 (``quantity`` per volt of the drive pattern) with coherence and averages."""
        u, _ = self.drive_signal(drive)
        est = h1_estimate(u, np.asarray(self.response, dtype=float), self.sample_rate_hz,
                          segment_s=self.segment_s, overlap=self.overlap)
        H = est.H * (2j * np.pi * est.frequency_hz) ** (_ORDER[quantity] - _ORDER[self.recorded])
        if self.drive_hold_s:
            H = H / zero_order_hold_response(est.frequency_hz, self.drive_hold_s)
        est = FrfEstimate(est.frequency_hz, H, est.coherence, est.averages)
        return est if self.band_hz is None else est.band(*self.band_hz)


# --------------------------------------------------------------------------- problems
class _Problems:
    """Collects (where, message) pairs; caps line problems per file."""

    def __init__(self) -> None:
        self.items: list[tuple[str, str]] = []
        self._per_file: dict[str, int] = {}

    def add(self, where: str, message: str) -> None:
        self.items.append((where, message))

    def line(self, file: str, line: int, message: str, kind: str = "line") -> None:
        """A problem at ``line`` of ``file`` (``kind="point"`` for a UFF data point)."""
        n = self._per_file.get(file, 0) + 1
        self._per_file[file] = n
        if n <= _MAX_LINE_PROBLEMS:
            self.add(f"{file} {kind} {line}", message)

    def close_file(self, file: str) -> None:
        """Report how many line problems of ``file`` were not listed (once per batch)."""
        n = self._per_file.get(file, 0)
        if n > _MAX_LINE_PROBLEMS:
            self.add(file, f"{n - _MAX_LINE_PROBLEMS} more line problem(s) not listed")
            self._per_file[file] = _MAX_LINE_PROBLEMS


# --------------------------------------------------------------------------- CSV
def _read_csv(path: Path, label: str, required: Sequence[str], optional: Sequence[str],
              problems: _Problems) -> tuple[dict[str, np.ndarray], np.ndarray] | None:
    """Numeric columns by name and the file line number of each row, or None.

    Lines starting with ``#`` and blank lines are skipped; the first other line is
    the header. Every bad cell, NaN or infinity is reported with its line.
    """
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except OSError as exc:
        problems.add(label, f"cannot read file ({exc.strerror or exc})")
        return None
    except UnicodeDecodeError as exc:
        problems.add(label, f"not a text (UTF-8) file: byte 0x{exc.object[exc.start]:02x} at "
                            f"offset {exc.start} (a binary file given as CSV?)")
        return None
    header_at = next((i for i, s in enumerate(lines) if s.strip() and not s.lstrip().startswith("#")),
                     None)
    if header_at is None:
        problems.add(label, "no header line with column names")
        return None
    header = [h.strip() for h in lines[header_at].split(",")]
    missing = [c for c in required if c not in header]
    for c in missing:
        problems.add(f"{label} line {header_at + 1}", f"missing column {c!r} "
                     f"(header: {', '.join(header)})")
    if missing:
        return None
    wanted = [c for c in list(required) + list(optional) if c in header]
    index = [header.index(c) for c in wanted]
    rows: list[list[float]] = []
    numbers: list[int] = []
    for i in range(header_at + 1, len(lines)):
        text = lines[i].strip()
        if not text or text.startswith("#"):
            continue
        cells = [c.strip() for c in text.split(",")]
        if len(cells) != len(header):
            problems.line(label, i + 1, f"{len(cells)} fields, the header has {len(header)}")
            continue
        row = []
        for name, j in zip(wanted, index):
            try:
                value = float(cells[j])
            except ValueError:
                problems.line(label, i + 1, f"{name} = {cells[j]!r} is not a number")
                value = math.nan
            else:
                if not math.isfinite(value):
                    problems.line(label, i + 1, f"{name} is {cells[j]} (NaN or infinite)")
            row.append(value)
        rows.append(row)
        numbers.append(i + 1)
    problems.close_file(label)
    if not rows:
        problems.add(label, "no data lines")
        return None
    table = np.array(rows, dtype=float)
    return {c: table[:, k] for k, c in enumerate(wanted)}, np.array(numbers)


def _check_frequencies(f: np.ndarray, label: str, numbers: Sequence[int], problems: _Problems,
                       kind: str = "line") -> None:
    """Non-negative, strictly increasing frequencies; reports each bad one at its
    line (or UFF point) ``numbers[k]``."""
    for k in range(len(f)):
        if not math.isfinite(f[k]):
            continue
        if f[k] < 0.0:
            problems.line(label, numbers[k], f"frequency {f[k]:.9g} Hz is negative", kind)
        if k > 0 and math.isfinite(f[k - 1]) and f[k] <= f[k - 1]:
            what = "duplicate" if f[k] == f[k - 1] else "not increasing"
            problems.line(label, numbers[k], f"frequency {f[k]:.9g} Hz {what}: the previous "
                                             f"point is {f[k - 1]:.9g} Hz", kind)


def _read_frf_csv(path: Path, label: str, problems: _Problems):
    got = _read_csv(path, label, ("frequency_hz", "real", "imag"), ("coherence", "averages"),
                    problems)
    if got is None:
        return None
    cols, lines = got
    n0 = len(problems.items)
    _check_frequencies(cols["frequency_hz"], label, [int(n) for n in lines], problems)
    coherence = cols.get("coherence")
    if coherence is not None:
        for k in np.flatnonzero((coherence < 0.0) | (coherence > 1.0)):
            problems.line(label, int(lines[k]), f"coherence {coherence[k]:.6g} is outside [0, 1]")
    averages = None
    if "averages" in cols:
        a = cols["averages"]
        bad = np.flatnonzero(~((a >= 1) & (a == np.round(a))))
        for k in bad:
            problems.line(label, int(lines[k]), f"averages {a[k]:.6g} is not a positive integer")
        if bad.size == 0:
            if np.all(a == a[0]):
                averages = int(a[0])
            else:
                problems.add(label, "averages must be the same on every line "
                                    f"(found {', '.join(str(int(v)) for v in np.unique(a)[:5])})")
    problems.close_file(label)
    if len(problems.items) > n0:
        return None
    H = cols["real"] + 1j * cols["imag"]
    return cols["frequency_hz"], H, coherence, averages


# --------------------------------------------------------------------------- UFF 58
def _uff_direction(direction) -> int:
    if isinstance(direction, str) and direction.lstrip("+-") in _AXES:
        sign = -1 if direction.startswith("-") else 1
        return sign * (_AXES.index(direction.lstrip("+-")) + 1)
    return 0  # not along an axis: "scalar"; the direction lives in campaign.toml


def _uff_node(table: TableDescription, point) -> int:
    """Points 1.., accelerometers 101.., actuators 201..; 0 for coordinates."""
    if isinstance(point, str):
        for base, names in ((0, table.point_names), (100, table.accelerometer_names),
                            (200, table.actuator_names)):
            if point in names:
                return base + names.index(point) + 1
    return 0


def _write_uff(path: Path, test: FrfTest, table: TableDescription) -> None:
    import pyuff

    drive = {a: w for a, w in test.drive.items() if w != 0.0}
    single = len(drive) == 1
    ref_name = next(iter(drive)) if single else None
    ref_dir = 0
    if single:
        n = table.actuators[table.actuator_names.index(ref_name)].direction
        vec = np.array([float(v) for v in n]) if all(isinstance(v, (int, float)) for v in n) else None
        if vec is not None and np.count_nonzero(vec) == 1:
            axis = int(np.flatnonzero(vec)[0])
            ref_dir = int(np.sign(vec[axis])) * (axis + 1)
    point = test.point if isinstance(test.point, str) else "[" + ", ".join(map(repr, test.point)) + "]"
    direction = (test.direction if isinstance(test.direction, str) or test.direction is None
                 else "[" + ", ".join(map(repr, test.direction)) + "]")
    ids = [f"avis test {test.id}",
           "drive " + " ".join(f"{a}={w!r}" for a, w in test.drive.items()),
           f"response point={point} direction={direction} quantity={test.quantity}",
           "averages=" + ("NONE" if test.averages is None else str(test.averages))
           + " level=" + ("NONE" if test.level is None else repr(test.level)),
           "written by avis (avis-campaign/1)"]
    common = dict(binary=1, load_case_id=0 if single else 1,
                  rsp_node=_uff_node(table, test.point), rsp_dir=_uff_direction(test.direction),
                  ref_node=_uff_node(table, ref_name) if single else 0, ref_dir=ref_dir,
                  x=np.asarray(test.frequency_hz, dtype=float), abscissa_spacing=0,
                  abscissa_spec_data_type=_UFF_FREQUENCY, abscissa_axis_units_lab="Hz",
                  orddenom_spec_data_type=0, orddenom_axis_units_lab="V",
                  z_axis_spec_data_type=0, id1=ids[0][:80], id2=ids[1][:80], id3=ids[2][:80],
                  id4=ids[3][:80], id5=ids[4][:80])
    sets = [pyuff.prepare_58(func_type=_UFF_FRF, data=np.asarray(test.H, dtype=complex),
                             ordinate_spec_data_type=UFF_SPEC_TYPE[test.quantity],
                             ordinate_len_unit_exp=1,
                             ordinate_axis_units_lab=QUANTITY_UNITS[test.quantity], **common)]
    if test.coherence is not None:
        sets.append(pyuff.prepare_58(func_type=_UFF_COHERENCE,
                                     data=np.asarray(test.coherence, dtype=float),
                                     ordinate_spec_data_type=0, ordinate_axis_units_lab="1",
                                     **common))
    # Axis labels are not parameters of prepare_58 but are written from the dict.
    labels = [test.quantity, "coherence"]
    for dset, label in zip(sets, labels):
        dset.update(abscissa_axis_lab="frequency", ordinate_axis_lab=label,
                    orddenom_axis_lab="voltage")
    # pyuff 2.5.8 truncates a binary set written with mode="overwrite" (it reopens the
    # file "wt" after the data), so every set is appended to an empty file.
    path.write_bytes(b"")
    uff = pyuff.UFF(str(path))
    for dset in sets:
        uff.write_sets(dset, mode="add")
    _fix_uff_byte_counts(path)


def _fix_uff_byte_counts(path: Path) -> None:
    """pyuff 2.5.8 writes num_pts * 8 as the byte count of a binary 58 set whatever the
    data layout; put the true count (abscissa and ordinate values, 8 bytes each) so
    other readers that trust the field read the whole set."""
    raw = bytearray(path.read_bytes())
    pos = 0
    while True:
        at = raw.find(b"    58b", pos)
        if at < 0:
            break
        end = raw.index(b"\n", at)
        header = raw[at:end].decode("ascii")
        record7_start = at
        for _ in range(7):  # id lines 1-5, record 6, then record 7
            record7_start = raw.index(b"\n", record7_start) + 1
        record7 = raw[record7_start:raw.index(b"\n", record7_start)].decode("ascii")
        ord_type, num_pts = int(record7[0:10]), int(record7[10:20])
        values_per_point = {2: 2, 4: 2, 5: 3, 6: 3}[ord_type]  # uneven spacing: x + data
        n_bytes = num_pts * values_per_point * 8
        fixed = header[:31] + f"{n_bytes:12d}" + header[43:]
        raw[at:end] = fixed.encode("ascii")
        pos = end
    path.write_bytes(bytes(raw))


def _uff_unfinished_dataset(path: Path) -> tuple[str, int] | None:
    """(type, byte offset) of a dataset the file ends inside, or None when every dataset
    is complete. UFF delimits each dataset by a line "    -1" before and after it; the
    line after the opening one holds the type. A binary dataset ("58b") declares on that
    line how many ASCII lines and how many bytes of data follow, so a file cut inside
    its data is caught too."""
    try:
        raw = path.read_bytes()
    except OSError:
        return None  # reported by the reader

    def next_line(pos: int) -> int:
        end = raw.find(b"\n", pos)
        return len(raw) if end < 0 else end + 1

    pos = 0
    while pos < len(raw):
        end = next_line(pos)
        if raw[pos:end].strip() != b"-1":
            pos = end
            continue
        start = pos
        header_end = next_line(end)
        header = raw[end:header_end].split()
        if not header:
            return ("?", start)
        kind = header[0].decode("ascii", "replace")
        if kind.endswith("b") and len(header) >= 5:  # binary: ASCII lines, then bytes
            try:
                n_lines, n_bytes = int(header[3]), int(header[4])
            except ValueError:
                return (kind, start)
            pos = header_end
            for _ in range(n_lines):
                pos = next_line(pos)
            pos += n_bytes
            if pos > len(raw):
                return (kind, start)
            close = raw.find(b"-1", pos)
            if close < 0 or raw[pos:close].strip():
                return (kind, start)
            pos = next_line(close)
            continue
        pos = header_end
        while pos < len(raw):  # ASCII: up to the closing -1 line
            end = next_line(pos)
            if raw[pos:end].strip() == b"-1":
                break
            pos = end
        else:
            return (kind, start)
        pos = end
    return None


def _read_frf_uff(path: Path, label: str, quantity: str | None, problems: _Problems):
    import pyuff

    unfinished = _uff_unfinished_dataset(path)
    if unfinished is not None:
        kind, offset = unfinished
        problems.add(label, f"the file ends inside the dataset {kind} that starts at byte "
                            f"{offset}: the file is cut short (truncated copy?)")
        return None
    try:
        sets = pyuff.UFF(str(path)).read_sets()
    except Exception as exc:  # pyuff raises bare Exception for malformed files
        problems.add(label, f"not a readable UFF file ({exc})")
        return None
    sets = [sets] if isinstance(sets, dict) else list(sets)
    frfs = [s for s in sets if s.get("type") == 58 and s.get("func_type") == _UFF_FRF]
    cohs = [s for s in sets if s.get("type") == 58 and s.get("func_type") == _UFF_COHERENCE]
    if len(frfs) != 1:
        problems.add(label, f"needs exactly one dataset 58 with function type 4 (FRF), "
                            f"found {len(frfs)}")
        return None
    frf = frfs[0]
    n0 = len(problems.items)
    spec = frf.get("ordinate_spec_data_type", 0)
    if quantity in UFF_SPEC_TYPE and spec in UFF_SPEC_TYPE.values() and spec != UFF_SPEC_TYPE[quantity]:
        said = next(q for q, v in UFF_SPEC_TYPE.items() if v == spec)
        problems.add(f"{label} dataset 58 ordinate", f"the file's ordinate is {said} "
                     f"(specific data type {spec}) but campaign.toml says quantity = {quantity!r}")
    f = np.asarray(frf["x"], dtype=float)
    H = np.asarray(frf["data"], dtype=complex)
    if f.shape != H.shape:
        problems.add(label, f"{f.size} frequencies but {H.size} FRF values")
        return None
    for k in np.flatnonzero(~np.isfinite(f)):
        problems.line(label, k + 1, "frequency is NaN or infinite", "point")
    for k in np.flatnonzero(~np.isfinite(H)):
        problems.line(label, k + 1, f"FRF value at {f[k]:.6g} Hz is NaN or infinite", "point")
    _check_frequencies(f, label, range(1, f.size + 1), problems, "point")
    coherence = None
    if len(cohs) > 1:
        problems.add(label, f"at most one coherence dataset (function type 6), found {len(cohs)}")
    elif cohs:
        c = np.asarray(cohs[0]["data"], dtype=float).real
        fc = np.asarray(cohs[0]["x"], dtype=float)
        if fc.shape != f.shape or not np.array_equal(fc, f):
            problems.add(label, "the coherence dataset has other frequencies than the FRF")
        elif np.any(~np.isfinite(c)) or np.any((c < 0) | (c > 1)):
            problems.add(label, "coherence is NaN or outside [0, 1]")
        else:
            coherence = c
    averages = None
    for key in ("id1", "id2", "id3", "id4", "id5"):
        m = re.search(r"averages=(\d+)", str(frf.get(key, "")))
        if m:
            averages = int(m.group(1))
    problems.close_file(label)
    if len(problems.items) > n0:
        return None
    return f, H, coherence, averages


# --------------------------------------------------------------------------- time series CSV
def read_timeseries_csv(path: str | Path, drive: Mapping[str, float], *,
                        recorded: Quantity = "displacement", segment_s: float = 4.0,
                        overlap: float = 0.5, band_hz: tuple[float, float] | None = None,
                        drive_hold_s: float | None = None,
                        label: str | None = None, problems: _Problems | None = None
                        ) -> TimeSeries | None:
    """Read a time-series file (``time_s``, ``v_<actuator>`` per driven actuator,
    ``response``). Raises :class:`CampaignError` on problems unless ``problems`` collects
    them (then returns None on failure)."""
    path = Path(path)
    label = label or str(path)
    own = problems is None
    problems = _Problems() if own else problems
    n0 = len(problems.items)
    driven = [a for a, w in drive.items() if w != 0.0]
    got = _read_csv(path, label, ["time_s"] + [f"v_{a}" for a in driven] + ["response"], (),
                    problems)
    ts = None
    if got is not None and len(problems.items) == n0:
        cols, lines = got
        t = cols["time_s"]
        if t.size < 2:
            problems.add(label, "needs at least two samples")
        else:
            h = (t[-1] - t[0]) / (t.size - 1)
            if not h > 0:
                problems.add(label, "time_s must increase")
            else:
                dev = np.abs(t - (t[0] + h * np.arange(t.size)))
                bad = np.flatnonzero(dev > _UNIFORM_TOLERANCE * h)
                for k in bad[:1]:
                    problems.add(f"{label} line {int(lines[k])}",
                                 f"time_s = {t[k]:.9g} s is off the uniform grid t0 + k*{h:.6g} s "
                                 f"({bad.size} sample(s) off the grid)")
        if len(problems.items) == n0:
            ts = TimeSeries(t, {a: cols[f"v_{a}"] for a in driven}, cols["response"],
                            recorded, segment_s, overlap, band_hz, drive_hold_s)
            _, residual = ts.drive_signal(drive)
            if not any(np.any(v) for v in ts.voltages.values()):
                problems.add(label, "the drive voltages "
                                    f"({', '.join(f'v_{a}' for a in driven)}) are zero on every "
                                    "sample: no frequency response can be estimated")
                ts = None
            elif residual > _PATTERN_TOLERANCE:
                problems.add(label, f"the voltage columns are not one signal times the drive "
                                    f"weights {dict(drive)} (relative residual {residual:.3g}); "
                                    "check the signs and weights in campaign.toml")
                ts = None
            elif segment_s * ts.sample_rate_hz > t.size:
                problems.add(label, f"segment_s = {segment_s} s is longer than the record "
                                    f"({t.size / ts.sample_rate_hz:.6g} s)")
                ts = None
    if own and len(problems.items) > n0:
        raise CampaignError(problems.items, str(path))
    return ts


def _write_timeseries_csv(path: Path, test_id: str, ts: TimeSeries) -> None:
    names = list(ts.voltages)
    header = ["time_s"] + [f"v_{a}" for a in names] + ["response"]
    data = np.column_stack([ts.time_s] + [ts.voltages[a] for a in names] + [ts.response])
    with path.open("w", encoding="utf-8", newline="\n") as stream:
        stream.write(f"# avis time series, test {test_id}: voltages in V, response in "
                     f"{QUANTITY_UNITS[ts.recorded]} ({ts.recorded})\n")
        stream.write(",".join(header) + "\n")
        np.savetxt(stream, data, fmt="%.17g", delimiter=",")


# --------------------------------------------------------------------------- campaign.toml fields
def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_drive(raw: Any, where: str, table: TableDescription | None, problems: _Problems):
    if not isinstance(raw, Mapping) or not raw:
        problems.add(f"{where}.drive", "must be a table of voltage weights by actuator, "
                                       "e.g. { A1 = 1.0, A3 = -1.0 }")
        return None
    drive: dict[str, float] = {}
    ok = True
    for name, w in raw.items():
        if table is not None and name not in table.actuator_names:
            problems.add(f"{where}.drive.{name}", f"unknown actuator {name!r} "
                                                  f"(known: {', '.join(table.actuator_names)})")
            ok = False
        if not _is_number(w):
            problems.add(f"{where}.drive.{name}", f"weight {w!r} is not a finite number")
            ok = False
        else:
            drive[name] = float(w)
    if ok and not any(drive.values()):
        problems.add(f"{where}.drive", "weights are all zero")
        ok = False
    return drive if ok else None


def _check_response(raw: Any, where: str, table: TableDescription | None, problems: _Problems):
    if not isinstance(raw, Mapping):
        problems.add(f"{where}.response", 'must be a table { point = "M1", direction = "z" }')
        return None
    ok = True
    point = raw.get("point")
    if isinstance(point, str):
        known = () if table is None else (table.point_names + table.accelerometer_names
                                          + table.actuator_names)
        if table is not None and point not in known:
            problems.add(f"{where}.response.point", f"unknown point {point!r} "
                                                    f"(known: {', '.join(known)} or [x, y, z] in m)")
            ok = False
    elif isinstance(point, list) and len(point) == 3 and all(_is_number(v) for v in point):
        point = tuple(float(v) for v in point)
    else:
        problems.add(f"{where}.response.point", f"{point!r} is neither a point name nor "
                                                "[x, y, z] in metres")
        ok = False
    direction = raw.get("direction")
    accelerometers = () if table is None else table.accelerometer_names
    if direction is None:
        if not (isinstance(point, str) and point in accelerometers):
            problems.add(f"{where}.response.direction", 'missing ("x", "y", "z" or [nx, ny, nz]; '
                                                        "only a built-in accelerometer has its own axis)")
            ok = False
    elif isinstance(direction, str):
        if direction.lstrip("+-") not in _AXES or len(direction) - len(direction.lstrip("+-")) > 1:
            problems.add(f"{where}.response.direction", f"{direction!r} is not x, y or z "
                                                        "(optionally signed) or a unit vector")
            ok = False
    elif isinstance(direction, list) and len(direction) == 3 and all(_is_number(v) for v in direction):
        norm = math.sqrt(sum(float(v) ** 2 for v in direction))
        if abs(norm - 1.0) > 1e-6:
            problems.add(f"{where}.response.direction", f"{direction!r} is not a unit vector "
                                                        f"(|n| = {norm:.6g})")
            ok = False
        direction = tuple(float(v) for v in direction)
    else:
        problems.add(f"{where}.response.direction", f"{direction!r} is not x, y, z or [nx, ny, nz]")
        ok = False
    for key in raw:
        if key not in ("point", "direction"):
            problems.add(f"{where}.response.{key}", "unknown field (response has point and direction)")
            ok = False
    return (point, direction) if ok else None


def _optional_positive(test: Mapping[str, Any], key: str, where: str, problems: _Problems,
                       default: float | None, upper: float | None = None) -> float | None:
    if key not in test:
        return default
    v = test[key]
    if not _is_number(v) or v <= 0 or (upper is not None and v >= upper):
        rule = f"in (0, {upper})" if upper is not None else "positive"
        problems.add(f"{where}.{key}", f"{v!r} must be a finite number {rule}")
        return None
    return float(v)


def _load_test(raw: Any, k: int, folder: Path, toml_label: str, table: TableDescription | None,
               problems: _Problems) -> FrfTest | None:
    if not isinstance(raw, Mapping):
        problems.add(f"{toml_label}: test[{k}]", "must be a table ([[test]])")
        return None
    test_id = raw.get("id")
    where = f"{toml_label}: test[{k}]" + (f" (id {test_id!r})" if isinstance(test_id, str) else "")
    n0 = len(problems.items)
    if not isinstance(test_id, str) or not test_id:
        problems.add(f"{where}.id", f"{test_id!r}: every test needs an id string")
    drive = _check_drive(raw.get("drive"), where, table, problems)
    response = _check_response(raw.get("response"), where, table, problems)
    quantity = raw.get("quantity")
    if quantity not in QUANTITIES:
        problems.add(f"{where}.quantity", f"{quantity!r} is not one of {', '.join(QUANTITIES)}")
    level = _optional_positive(raw, "level", where, problems, None)
    has_data, has_series = "data" in raw, "timeseries" in raw
    if has_data == has_series:
        problems.add(where, "needs exactly one of data = \"<file>\" and timeseries = \"<file>\""
                     + (" (both given)" if has_data else ""))
        return None
    key = "data" if has_data else "timeseries"
    name = raw[key]
    if not isinstance(name, str) or not name:
        problems.add(f"{where}.{key}", f"{name!r} must be a file name (relative to the campaign folder)")
        return None
    if has_series:
        recorded = raw.get("recorded", quantity)
        if recorded not in QUANTITIES:
            problems.add(f"{where}.recorded", f"{recorded!r} is not one of {', '.join(QUANTITIES)}")
        segment_s = _optional_positive(raw, "segment_s", where, problems, 4.0)
        overlap = raw.get("overlap", 0.5)
        if not (_is_number(overlap) and 0.0 <= overlap < 1.0):
            problems.add(f"{where}.overlap", f"{overlap!r} must be a fraction in [0, 1)")
        band = raw.get("band_hz")
        if band is not None and not (isinstance(band, list) and len(band) == 2
                                     and all(_is_number(v) for v in band) and 0 <= band[0] < band[1]):
            problems.add(f"{where}.band_hz", f"{band!r} must be [f_lo, f_hi] in Hz with f_lo < f_hi")
        hold = raw.get("drive_hold_s")
        if hold is not None and not (_is_number(hold) and hold > 0):
            problems.add(f"{where}.drive_hold_s", f"{hold!r} must be a positive time in s")
    else:
        for key_ in ("recorded", "segment_s", "overlap", "band_hz", "drive_hold_s"):
            if key_ in raw:
                problems.add(f"{where}.{key_}", "only a timeseries test has this field")
    path = folder / name
    label = str(path)
    if not path.is_file():
        problems.add(f"{where}.{key}", f"missing file {name!r} ({path})")
        return None
    # The data file is read even when a field above is wrong, so that one error
    # lists the file's problems too.
    if has_series:
        if len(problems.items) > n0:  # the columns and the estimate depend on the fields
            return None
        ts = read_timeseries_csv(path, drive, recorded=recorded, segment_s=segment_s,
                                 overlap=float(overlap),
                                 band_hz=None if band is None else (float(band[0]), float(band[1])),
                                 drive_hold_s=None if hold is None else float(hold),
                                 label=label, problems=problems)
        if ts is None:
            return None
        try:
            est = ts.frf(drive, quantity)
        except ValueError as exc:
            problems.add(label, f"cannot estimate the FRF: {exc}")
            return None
        f, H, coherence, averages = est.frequency_hz, est.H, est.coherence, est.averages
    elif path.suffix.lower() == ".csv":
        got = _read_frf_csv(path, label, problems)
        if got is None:
            return None
        f, H, coherence, averages = got
    elif path.suffix.lower() in _UFF_SUFFIXES:
        got = _read_frf_uff(path, label, quantity, problems)
        if got is None:
            return None
        f, H, coherence, averages = got
    else:
        problems.add(f"{where}.data", f"{name!r}: unknown data file type (use .csv or "
                                      f"{', '.join(_UFF_SUFFIXES)})")
        return None
    if len(problems.items) == n0:  # values already reported line by line are not repeated
        _check_frf_values(np.asarray(f, dtype=float), np.asarray(H), label, problems)
    if len(problems.items) > n0:
        return None
    extra = {key_: v for key_, v in raw.items() if key_ not in _TEST_FIELDS}
    point, direction = response
    return FrfTest(test_id, drive, point, direction, quantity, f, H, coherence, averages,
                   level, extra)


def _check_frf_values(f: np.ndarray, H: np.ndarray, label: str, problems: _Problems) -> None:
    """An FRF a model can be compared with: finite, and non-zero at every frequency (an
    analyser never reads exactly zero; zeros are a broken channel or an empty file)."""
    if H.size == 0:
        problems.add(label, "no frequencies")
        return
    bad = np.flatnonzero(~np.isfinite(H))
    if bad.size:
        problems.add(label, f"the FRF is NaN or infinite at {bad.size} of {H.size} frequencies "
                            f"(first at {f[bad[0]]:.6g} Hz)")
    zero = np.flatnonzero(H == 0)
    if zero.size == H.size:
        problems.add(label, "the FRF is zero at every frequency (no response recorded?)")
    elif zero.size:
        problems.add(label, f"the FRF is exactly zero at {zero.size} of {H.size} frequencies "
                            f"(first at {f[zero[0]]:.6g} Hz): a broken channel?")


def load_campaign(folder_or_toml: str | Path) -> Campaign:
    """Read and check a campaign (a folder with ``campaign.toml``, or that file).

    Raises :class:`CampaignError` listing every problem found, each with its file and
    field (``campaign.toml: test[3] (id '5').drive.A9``) or line (``test_1.csv line 7``).
    """
    path = Path(folder_or_toml)
    toml_path = path / "campaign.toml" if path.is_dir() else path
    folder = toml_path.parent
    label = str(toml_path)
    problems = _Problems()
    try:
        data = tomllib.loads(toml_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CampaignError([(label, "missing file (a campaign is a folder with campaign.toml)")],
                            label) from None
    except UnicodeDecodeError as exc:
        raise CampaignError([(label, f"not a text (UTF-8) file: byte 0x{exc.object[exc.start]:02x} "
                                     f"at offset {exc.start}")], label) from None
    except OSError as exc:
        raise CampaignError([(label, f"cannot read ({exc.strerror or exc})")], label) from None
    except tomllib.TOMLDecodeError as exc:
        raise CampaignError([(label, f"not valid TOML: {exc}")], label) from None
    fmt = data.get("format")
    if fmt != FORMAT:
        problems.add(f"{label}: format", f"{fmt!r} is not {FORMAT!r}" if fmt is not None
                     else f'missing (format = "{FORMAT}")')
    name = data.get("name")
    if not isinstance(name, str) or not name:
        problems.add(f"{label}: name", f"{name!r}: the campaign needs a name string")
    description = data.get("description", "")
    if not isinstance(description, str):
        problems.add(f"{label}: description", f"{description!r} is not a string")
    table: TableDescription | None = None
    table_name = data.get("table")
    if table_name is None:
        table = reference_table()
    elif not isinstance(table_name, str):
        problems.add(f"{label}: table", f"{table_name!r} must be a file name")
    elif not (folder / table_name).is_file():
        problems.add(f"{label}: table", f"missing file {table_name!r} ({folder / table_name})")
    else:
        try:
            table = load_table(folder / table_name)
        except TableError as exc:
            problems.items += [(f"{folder / table_name}: {w}", m) for w, m in exc.problems]
    raw_tests = data.get("test")
    tests: list[FrfTest] = []
    if not isinstance(raw_tests, list) or not raw_tests:
        problems.add(f"{label}: test", "no [[test]] entries")
        raw_tests = []
    seen: dict[str, int] = {}
    for k, raw in enumerate(raw_tests):
        tid = raw.get("id") if isinstance(raw, Mapping) else None
        if isinstance(tid, str):
            if tid in seen:
                problems.add(f"{label}: test[{k}].id", f"duplicate test id {tid!r} "
                                                       f"(also test[{seen[tid]}])")
            seen.setdefault(tid, k)
        test = _load_test(raw, k, folder, label, table, problems)
        if test is not None:
            tests.append(test)
    if problems.items:
        raise CampaignError(problems.items, label)
    extra = {k: v for k, v in data.items() if k not in _TOP_FIELDS}
    return Campaign(name, description, table, tuple(tests), toml_path, extra)


# --------------------------------------------------------------------------- writing
def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_string(key)


def _toml_string(s: str) -> str:
    out = s.replace("\\", "\\\\").replace('"', '\\"')
    out = re.sub(r"[\x00-\x1f\x7f]", lambda m: f"\\u{ord(m.group()):04x}", out)
    return f'"{out}"'


def _toml_value(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(str(k))} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, Path):
        return _toml_string(str(v))
    raise TypeError(f"cannot write {type(v).__name__} {v!r} to campaign.toml")


def _file_stem(test_id: str, used: set[str]) -> str:
    stem = "test_" + (re.sub(r"[^A-Za-z0-9_.-]", "_", test_id) or "unnamed")
    candidate, n = stem, 1
    while candidate.lower() in used:
        n += 1
        candidate = f"{stem}_{n}"
    used.add(candidate.lower())
    return candidate


def _write_frf_csv(path: Path, test: FrfTest) -> None:
    cols = [np.asarray(test.frequency_hz, float), np.asarray(test.H).real, np.asarray(test.H).imag]
    names = ["frequency_hz", "real", "imag"]
    if test.coherence is not None:
        cols.append(np.asarray(test.coherence, float))
        names.append("coherence")
    fmt = ["%.17g"] * len(cols)
    if test.averages is not None:
        cols.append(np.full(len(test.frequency_hz), test.averages, dtype=float))
        names.append("averages")
        fmt.append("%d")
    unit = QUANTITY_UNITS[test.quantity]
    with path.open("w", encoding="utf-8", newline="\n") as stream:
        stream.write(f"# avis FRF, test {test.id}: {test.quantity} per volt ({unit}/V), "
                     "frequency in Hz\n")
        stream.write(",".join(names) + "\n")
        np.savetxt(stream, np.column_stack(cols), fmt=fmt, delimiter=",")


def save_campaign(campaign: Campaign, folder: str | Path, *,
                  data_format: Literal["csv", "uff"] = "csv",
                  timeseries: Mapping[str, TimeSeries] | None = None) -> Path:
    """Write ``campaign`` to ``folder``, whole or not at all; returns campaign.toml's path.

    The files are written into a temporary folder beside ``folder`` that then replaces
    it (an existing campaign there is replaced; a non-empty folder that is not a campaign
    is refused), so an error or Ctrl-C never leaves a mixed campaign.

    Each test's FRF goes to ``test_<id>.csv`` or ``test_<id>.uff`` (``data_format``); a
    test with an entry in ``timeseries`` is written as ``test_<id>_timeseries.csv``
    instead, and avis re-estimates its FRF when loading. The table description is
    written to ``table.toml`` unless it is the reference table. Extra fields of the
    campaign and of each test are written back.
    """
    if data_format not in ("csv", "uff"):
        raise ValueError(f"data_format must be 'csv' or 'uff', not {data_format!r}")
    timeseries = dict(timeseries or {})
    clashes = [f"test {t.id}: {k}" for t in campaign.tests for k in t.extra if k in _TEST_FIELDS]
    clashes += [f"campaign: {k}" for k in campaign.extra if k in _TOP_FIELDS]
    if clashes:
        raise ValueError("extra fields named like format fields cannot be written: "
                         + "; ".join(clashes))
    unknown = [k for k in timeseries if k not in {t.id for t in campaign.tests}]
    if unknown:
        raise ValueError(f"time series for unknown test id(s) {', '.join(map(repr, unknown))}")
    dest = Path(folder)
    if dest.is_dir() and any(dest.iterdir()) and not (dest / "campaign.toml").is_file():
        raise CampaignError([(str(dest), "exists, is not empty and holds no campaign.toml: "
                                         "refusing to replace it (choose a new or empty folder)")],
                            str(dest))
    with atomic_folder(dest) as folder:
        _write_campaign_files(campaign, folder, data_format, timeseries)
    return dest / "campaign.toml"


def _write_campaign_files(campaign: Campaign, folder: Path, data_format: str,
                          timeseries: Mapping[str, TimeSeries]) -> None:
    lines = [f"format = {_toml_value(FORMAT)}", f"name = {_toml_value(campaign.name)}",
             f"description = {_toml_value(campaign.description)}"]
    if campaign.table != reference_table():
        save_table(campaign.table, folder / "table.toml")
        lines.append('table = "table.toml"')
    sections = {k: v for k, v in campaign.extra.items() if isinstance(v, Mapping)}
    for k, v in campaign.extra.items():
        if k not in sections:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in sections.items():
        lines += ["", f"[{_toml_key(k)}]"]
        lines += [f"{_toml_key(str(kk))} = {_toml_value(vv)}" for kk, vv in v.items()]
    used: set[str] = set()
    for test in campaign.tests:
        stem = _file_stem(test.id, used)
        point = test.point if isinstance(test.point, str) else [float(v) for v in test.point]
        response: dict[str, Any] = {"point": point}
        if test.direction is not None:
            response["direction"] = (test.direction if isinstance(test.direction, str)
                                     else [float(v) for v in test.direction])
        lines += ["", "[[test]]", f"id = {_toml_value(test.id)}",
                  f"drive = {_toml_value({a: float(w) for a, w in test.drive.items()})}",
                  f"response = {_toml_value(response)}",
                  f"quantity = {_toml_value(test.quantity)}"]
        if test.level is not None:
            lines.append(f"level = {_toml_value(float(test.level))}")
        ts = timeseries.get(test.id)
        if ts is not None:
            name = f"{stem}_timeseries.csv"
            _write_timeseries_csv(folder / name, test.id, ts)
            lines += [f"timeseries = {_toml_value(name)}", f"recorded = {_toml_value(ts.recorded)}",
                      f"segment_s = {_toml_value(float(ts.segment_s))}",
                      f"overlap = {_toml_value(float(ts.overlap))}"]
            if ts.band_hz is not None:
                lines.append(f"band_hz = {_toml_value([float(v) for v in ts.band_hz])}")
            if ts.drive_hold_s:
                lines.append(f"drive_hold_s = {_toml_value(float(ts.drive_hold_s))}")
        elif data_format == "csv":
            name = f"{stem}.csv"
            _write_frf_csv(folder / name, test)
            lines.append(f"data = {_toml_value(name)}")
        else:
            name = f"{stem}.uff"
            _write_uff(folder / name, test, campaign.table)
            lines.append(f"data = {_toml_value(name)}")
        lines += [f"{_toml_key(str(k))} = {_toml_value(v)}" for k, v in test.extra.items()]
    (folder / "campaign.toml").write_text("\n".join(lines) + "\n", encoding="utf-8")
