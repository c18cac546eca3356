"""Where a sweep's results live: a journal while it runs, one Parquet table at the end.

* ``DIR/runs.jsonl`` -- the journal: one JSON line per finished run, appended and flushed
  as the run's result arrives, so a sweep that is killed keeps every run it finished. A
  line cut short by the kill is ignored when the journal is read back.
* ``DIR/results.parquet`` -- one row per run of the spec (in the spec's order): its key,
  index, status, inputs, outputs, elapsed time, worker and error. Written atomically (a
  temporary file renamed over the old one) from the journal; the sweep's description
  (sweep.json) is kept in the file's metadata under ``avis.sweep``.
* ``DIR/runs/<key>/`` -- per-run artefacts when asked for (``outputs.artefacts``).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from avis.physics.files import json_safe

__all__ = ["Journal", "write_results", "read_results", "FIRST_COLUMNS", "LAST_COLUMNS",
           "OUTPUT_COLUMNS"]

FIRST_COLUMNS = ("index", "key", "status")
LAST_COLUMNS = ("elapsed_s", "cpu_s", "worker", "task_runs", "finished_utc", "error_type",
                "error")
#: output columns of each metric, in table order
OUTPUT_COLUMNS = {
    "transmissibility": ("peak_transmissibility_db", "peak_frequency_hz", "coherence_at_peak"),
    "band_rms": ("rms_velocity_m_per_s", "floor_rms_velocity_m_per_s", "rms_reduction_db"),
    "vc": ("vc_class", "vc_target_met", "vc_margin_db", "vc_worst_band_hz"),
    "stability": ("stable", "max_real_pole_per_s", "spectral_radius"),
    "margins": ("gain_margin_db_min", "phase_margin_deg_min", "stability_margin_min"),
    "parameters": ("max_abs_error", "worst_parameter", "coverage_2se"),
    "fit": ("reduced_chi2", "eq4_error", "n_warnings", "fit_time_s"),
    "verdict": ("verdict", "effect", "found", "chi2_before", "chi2_after"),
}


class Journal:
    """Append-only record of finished runs (``DIR/runs.jsonl``)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def load(self) -> dict[str, dict]:
        """Rows by key (a later line for the same key wins); a torn last line is skipped."""
        rows: dict[str, dict] = {}
        try:
            lines = self.path.read_text(encoding="utf-8").splitlines()
        except FileNotFoundError:
            return rows
        for line in lines:
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # cut short by a kill
            if isinstance(row, dict) and "key" in row:
                rows[row["key"]] = row
        return rows

    def append(self, *rows: Mapping[str, Any]) -> None:
        """Write runs' rows (the runs of one task: one write) and flush them to disk before
        returning."""
        if not rows:
            return
        text = "".join(json.dumps(json_safe(row, keep_nan=True), allow_nan=True,
                                  sort_keys=True) + "\n" for row in rows)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", encoding="utf-8") as stream:
            # a torn line left by a kill must not swallow this one
            if stream.tell() > 0 and not _ends_with_newline(self.path):
                stream.write("\n")
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())


def _ends_with_newline(path: Path) -> bool:
    with open(path, "rb") as stream:
        stream.seek(-1, os.SEEK_END)
        return stream.read(1) == b"\n"


def columns_for(variables: Sequence[str], metrics: Sequence[str],
                rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """Column order: key columns, inputs, outputs by metric, run facts, then anything else."""
    cols = list(FIRST_COLUMNS) + list(variables)
    for m in metrics:
        cols += [c for c in OUTPUT_COLUMNS.get(m, ()) if c not in cols]
    extra = []
    for row in rows:
        extra += [k for k in row if k not in cols and k not in LAST_COLUMNS
                  and k not in extra and not k.startswith("_")]
    return cols + extra + list(LAST_COLUMNS)


def write_results(path: str | Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str],
                  description: Mapping[str, Any] | None = None) -> Path:
    """Write ``rows`` as a Parquet table with ``columns`` (missing values are null)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    arrays = {}
    for c in columns:
        values = [_cell(r.get(c)) for r in rows]
        arrays[c] = pa.array(values)
    table = pa.table(arrays) if rows else pa.table({c: pa.array([], pa.null()) for c in columns})
    if description is not None:
        table = table.replace_schema_metadata(
            {"avis.sweep": json.dumps(json_safe(description, keep_nan=True), default=str)})
    tmp = path.with_name(path.name + ".part")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def _cell(value: Any) -> Any:
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def read_results(path: str | Path) -> tuple[list[dict], dict]:
    """Rows (dicts) and the sweep description stored in a results.parquet."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    meta = table.schema.metadata or {}
    raw = meta.get(b"avis.sweep")
    description = json.loads(raw) if raw else {}
    return table.to_pylist(), description
