"""Result of a co-simulation run: time, named signals and the metadata to reproduce it.

A :class:`RunResult` holds the recorded communication points ``time`` [s], one float64
array per recorded variable keyed ``"component.variable"``, and JSON-serialisable
``metadata`` (FMU GUIDs and SHA-256 file hashes, parameters, step, ordering, caller's
random seeds, avis version, how the run ended). :meth:`RunResult.save` writes an ``.npz``
file (binary float64 arrays, metadata as a JSON string inside) that
:meth:`RunResult.load` reopens without loss.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> result = RunResult(np.array([0.0, 0.1]), {"plant.y": np.array([1.0, 0.5])},
...                    {"step": 0.1, "units": {"plant.y": "m"}})
>>> path = result.save(pathlib.Path(tempfile.mkdtemp()) / "run.npz")
>>> again = RunResult.load(path)
>>> bool(np.array_equal(again["plant.y"], result["plant.y"])), again.metadata["step"]
(True, 0.1)
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from avis.errors import InputError
from avis.physics.files import atomic_write, atomic_write_text, json_safe

__all__ = ["RESULT_FORMAT_VERSION", "RunResult", "sha256_of_file", "matlab_names",
           "load_run"]

#: Version of the .npz layout written by :meth:`RunResult.save`.
RESULT_FORMAT_VERSION = 1


def sha256_of_file(path: str | Path) -> str:
    """Hex SHA-256 digest of a file (e.g. an FMU), read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def matlab_names(names: list[str]) -> list[str]:
    """MATLAB variable names for signal names: letters, digits and underscores, starting
    with a letter, at most 63 characters, unique (a suffix ``_2`` .. where two clash),
    never ``time``, ``names``, ``variables``, ``units`` or ``metadata``."""

    reserved = {"time", "names", "variables", "units", "metadata"}
    out: list[str] = []
    for name in names:
        base = re.sub(r"[^0-9A-Za-z_]", "_", name)
        if not base or not base[0].isalpha():
            base = "s_" + base
        base = base[:60]
        candidate, k = base, 2
        while candidate in out or candidate in reserved:
            candidate, k = f"{base}_{k}", k + 1
        out.append(candidate)
    return out


@dataclass
class RunResult:
    """Recorded signals of a run.

    ``time`` [s] has one entry per recorded communication point; each ``signals`` array has
    the same length. ``metadata["units"]`` maps a signal name to its unit where known.
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.time = np.asarray(self.time, dtype=float)
        self.signals = {name: np.asarray(v, dtype=float) for name, v in self.signals.items()}
        for name, values in self.signals.items():
            if values.shape != self.time.shape:
                raise ValueError(f"signal {name!r} has shape {values.shape}, time has {self.time.shape}")
        self.metadata = json_safe(dict(self.metadata), keep_nan=True, strict=True)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def __len__(self) -> int:
        return len(self.time)

    @property
    def names(self) -> list[str]:
        """Recorded signal names, ``"component.variable"``, in recording order."""
        return list(self.signals)

    @property
    def completed(self) -> bool:
        """True if the run reached its stop time (False for a partial, diverged run)."""
        return self.metadata.get("status") == "completed"

    def save(self, path: str | Path) -> Path:
        """Write the result to ``path`` (``.npz``); returns the path written."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
        names = self.names
        values = np.column_stack([self.signals[n] for n in names]) if names \
            else np.empty((len(self.time), 0))
        header = {"format": "avis.RunResult", "format_version": RESULT_FORMAT_VERSION,
                  "names": names, "metadata": self.metadata}
        def write(tmp: Path) -> None:
            with open(tmp, "wb") as stream:  # a file object: savez adds no suffix of its own
                np.savez(stream, time=self.time, values=values,
                         header=np.array(json.dumps(header, allow_nan=True)))
        return atomic_write(path, write)

    @classmethod
    def load(cls, path: str | Path) -> RunResult:
        """Reopen a result written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as data:
            header = json.loads(str(data["header"][()]))
            if header.get("format") != "avis.RunResult":
                raise ValueError(f"{path}: not an avis RunResult file")
            if header.get("format_version", 0) > RESULT_FORMAT_VERSION:
                raise ValueError(f"{path}: result format version {header['format_version']} is newer "
                                 f"than this avis reads ({RESULT_FORMAT_VERSION})")
            values = data["values"]
            signals = {name: values[:, i].copy() for i, name in enumerate(header["names"])}
            return cls(data["time"].copy(), signals, header["metadata"])

    def select(self, names: list[str] | tuple[str, ...]) -> RunResult:
        """A result with only the signals ``names`` (in that order); a KeyError names
        the unknown ones and lists the recorded signals."""
        unknown = [n for n in names if n not in self.signals]
        if unknown:
            raise KeyError(f"signal(s) {', '.join(unknown)} not recorded; the run has "
                           f"{', '.join(self.names)}")
        return RunResult(self.time, {n: self.signals[n] for n in names}, self.metadata)

    def unit(self, name: str) -> str | None:
        """The unit of signal ``name`` from the metadata (None if not known)."""
        return (self.metadata.get("units") or {}).get(name)

    def to_mat(self, path: str | Path) -> Path:
        """Write a MATLAB .mat file (scipy.io.savemat, format 5): ``time`` (n x 1, s), one
        column per signal under a MATLAB-safe name (``plant.disp_M1_z`` becomes
        ``plant_disp_M1_z``), ``names`` (the original names, a cell array), ``variables``
        (the MATLAB names, same order), ``units`` (a cell array, "" where unknown) and
        ``metadata`` (the JSON text). Returns the path."""
        from scipy.io import savemat

        path = Path(path)
        variables = matlab_names(self.names)
        data: dict[str, Any] = {"time": self.time[:, None]}
        for name, variable in zip(self.names, variables):
            data[variable] = self.signals[name][:, None]
        data["names"] = np.array(self.names, dtype=object)
        data["variables"] = np.array(variables, dtype=object)
        data["units"] = np.array([self.unit(n) or "" for n in self.names], dtype=object)
        data["metadata"] = json.dumps(self.metadata, allow_nan=True)
        return atomic_write(path, lambda tmp: savemat(tmp, data, do_compression=True))

    def to_csv(self, path: str | Path | None = None) -> str:
        """CSV text (header ``time,<names>``, values with 17 significant digits); written to
        ``path`` if given. Metadata is not included: use :meth:`save` to keep it."""
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        names = self.names
        writer.writerow(["time"] + names)
        columns = [self.time] + [self.signals[n] for n in names]
        for row in zip(*columns):
            writer.writerow([format(float(v), ".17g") for v in row])
        text = buffer.getvalue()
        if path is not None:
            atomic_write_text(path, text)
        return text


def load_run(path: str | Path) -> RunResult:
    """A saved run: an ``.npz`` written by :meth:`RunResult.save`, or a folder holding
    ``result.npz`` (what ``avis cosim --out DIR`` writes). Raises
    :class:`avis.errors.InputError` naming the path."""

    path = Path(path)
    if path.is_dir():
        candidate = path / "result.npz"
        if not candidate.is_file():
            raise InputError(f"{path}: a run folder holds result.npz (avis cosim --out); "
                             "none found")
        path = candidate
    if not path.is_file():
        raise InputError(f"{path}: no such run file")
    try:
        return RunResult.load(path)
    except Exception as exc:  # noqa: BLE001 - any reader failure means a bad file
        raise InputError(f"{path}: not an avis run result ({exc})") from None
