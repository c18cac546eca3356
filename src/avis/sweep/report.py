"""``avis sweep --report DIR``: the plots of a sweep in one HTML page (PNG embedded).

From DIR/results.parquet (and the sweep's description in it):

* a 2-D grid: one heat map per output over the two grid axes (cells that failed are
  grey; with cases or draws on top of the grid, each cell is their mean);
* a 1-D grid: each output against the axis (mean, and the range of any draws);
* Monte Carlo draws: a histogram and the empirical CDF of each output, and the share of
  draws that are stable or meet the VC target;
* always: counts by status and every failed run with its error.

The PNGs are also written to DIR/report/.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from avis.diagnosis.html_report import Section, write_html_report
from avis.plots import save_figure

from .store import OUTPUT_COLUMNS, read_results

__all__ = ["write_report", "numeric_outputs"]

_LABELS = {
    "peak_transmissibility_db": "peak transmissibility (dB)",
    "peak_frequency_hz": "frequency of the peak (Hz)",
    "coherence_at_peak": "coherence at the peak",
    "rms_velocity_m_per_s": "table-top rms velocity (m/s)",
    "floor_rms_velocity_m_per_s": "floor rms velocity (m/s)",
    "rms_reduction_db": "rms velocity reduction (dB)",
    "vc_margin_db": "margin to the VC target (dB)",
    "vc_worst_band_hz": "worst third-octave band (Hz)",
    "max_real_pole_per_s": "max Re(pole), continuous (1/s)",
    "spectral_radius": "spectral radius, sampled loop",
    "gain_margin_db_min": "least gain margin (dB)",
    "phase_margin_deg_min": "least phase margin (deg)",
    "stability_margin_min": "least |1 + L|",
    "vc_class_index": "VC class met (0 none, 1 VC-A .. 5 VC-E)",
}
_VC = ("none", "VC-A", "VC-B", "VC-C", "VC-D", "VC-E")


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def numeric_outputs(rows: Sequence[dict], metrics: Sequence[str]) -> list[str]:
    """Output columns with at least one finite number (the VC class as its index)."""
    names = []
    for m in metrics:
        for c in OUTPUT_COLUMNS.get(m, ()):
            if c == "vc_class":
                names.append("vc_class_index")
                continue
            values = [r.get(c) for r in rows]
            if any(isinstance(v, (int, float)) and not isinstance(v, bool)
                   and math.isfinite(v) for v in values):
                names.append(c)
    return names


def _value(row: dict, name: str) -> float:
    if name == "vc_class_index":
        v = row.get("vc_class")
        return float(_VC.index(v)) if v in _VC else math.nan
    v = row.get(name)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or row.get("status") != "ok":
        return math.nan
    return float(v)


def _heat_maps(rows, grid, outputs, folder: Path) -> list[Path]:
    plt = _pyplot()
    (ya, yv), (xa, xv) = [(a["variable"], a["values"]) for a in grid]
    paths = []
    for name in outputs:
        cells = np.full((len(yv), len(xv)), np.nan)
        for i, y in enumerate(yv):
            for j, x in enumerate(xv):
                vals = [_value(r, name) for r in rows if r.get(ya) == y and r.get(xa) == x]
                vals = [v for v in vals if math.isfinite(v)]
                if vals:
                    cells[i, j] = float(np.mean(vals))
        fig, ax = plt.subplots(figsize=(6.5, 5))
        cmap = plt.get_cmap("viridis").with_extremes(bad="#bbbbbb")
        image = ax.imshow(np.ma.masked_invalid(cells), origin="lower", cmap=cmap, aspect="auto")
        ax.set_xticks(range(len(xv)), [f"{v:g}" for v in xv])
        ax.set_yticks(range(len(yv)), [f"{v:g}" for v in yv])
        ax.set_xlabel(xa)
        ax.set_ylabel(ya)
        for i in range(len(yv)):
            for j in range(len(xv)):
                text = "failed" if not math.isfinite(cells[i, j]) else f"{cells[i, j]:.3g}"
                ax.text(j, i, text, ha="center", va="center", fontsize=8,
                        color="w" if math.isfinite(cells[i, j]) else "k")
        fig.colorbar(image, ax=ax, label=_LABELS.get(name, name))
        ax.set_title(_LABELS.get(name, name))
        fig.tight_layout()
        paths.append(save_figure(fig, folder / f"heatmap_{name}.png", dpi=110))
    return paths


def _line_plots(rows, axis, outputs, folder: Path) -> list[Path]:
    plt = _pyplot()
    var, values = axis["variable"], axis["values"]
    paths = []
    for name in outputs:
        mean, lo, hi = [], [], []
        for v in values:
            vals = [x for x in (_value(r, name) for r in rows if r.get(var) == v)
                    if math.isfinite(x)]
            mean.append(np.mean(vals) if vals else np.nan)
            lo.append(np.min(vals) if vals else np.nan)
            hi.append(np.max(vals) if vals else np.nan)
        fig, ax = plt.subplots(figsize=(6.5, 4))
        ax.plot(values, mean, "o-", label="mean")
        if any(a != b for a, b in zip(lo, hi) if math.isfinite(a)):
            ax.fill_between(values, lo, hi, alpha=0.25, label="range")
            ax.legend()
        ax.set_xlabel(var)
        ax.set_ylabel(_LABELS.get(name, name))
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        paths.append(save_figure(fig, folder / f"line_{name}.png", dpi=110))
    return paths


def _distributions(rows, outputs, folder: Path) -> tuple[list[Path], list[dict]]:
    """Histogram + CDF figures, and the outputs that do not vary (one value for all)."""
    plt = _pyplot()
    paths, constant = [], []
    for name in outputs:
        vals = np.array([v for v in (_value(r, name) for r in rows) if math.isfinite(v)])
        if vals.size == 0:
            continue
        if np.ptp(vals) <= 1e-12 * max(float(np.max(np.abs(vals))), 1e-300):
            constant.append({"output": name, "value (every run)": float(vals[0])})
            continue
        fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8))
        bins = min(30, max(5, int(np.sqrt(vals.size)) * 2))
        left.hist(vals, bins=bins, color="tab:blue", edgecolor="k", alpha=0.8)
        left.set_xlabel(_LABELS.get(name, name))
        left.set_ylabel("runs")
        left.set_title(f"histogram ({vals.size} runs)")
        ordered = np.sort(vals)
        right.step(ordered, np.arange(1, ordered.size + 1) / ordered.size, where="post")
        right.set_xlabel(_LABELS.get(name, name))
        right.set_ylabel("fraction of runs <= x")
        right.set_title("empirical CDF")
        right.set_ylim(0, 1.02)
        for ax in (left, right):
            ax.grid(True, alpha=0.3)
        fig.tight_layout()
        paths.append(save_figure(fig, folder / f"distribution_{name}.png", dpi=110))
    return paths, constant


def _short(text: Any, n: int = 300) -> str:
    text = "" if text is None else str(text)
    return text if len(text) <= n else text[:n] + " ..."


def write_report(out: str | Path) -> Path:
    """Write DIR/report.html (and DIR/report/*.png) from DIR/results.parquet."""
    out = Path(out)
    rows, description = read_results(out / "results.parquet")
    folder = out / "report"
    folder.mkdir(parents=True, exist_ok=True)
    for old in folder.glob("*.png"):
        old.unlink()
    metrics = description.get("metrics", list(OUTPUT_COLUMNS))
    grid = description.get("grid", [])
    random = description.get("random")
    outputs = numeric_outputs(rows, metrics)
    status = Counter(r.get("status") for r in rows)
    total = description.get("runs", len(rows))
    sections = [Section(
        "Summary",
        f"{description.get('description', '')}\n\n"
        f"Spec {description.get('source', '?')}: {total} runs; {len(rows)} in the results "
        f"({', '.join(f'{n} {s}' for s, n in sorted(status.items()))})."
        + (f"\n\nVaried: {', '.join(description.get('variables', []))}." if rows else ""),
        tables=[[{"status": s, "runs": n} for s, n in sorted(status.items())]])]
    ok = [r for r in rows if r.get("status") == "ok"]
    shares = []
    if ok and "stable" in ok[0]:
        shares.append({"quantity": "stable (analytic, sampled loop)",
                       "runs": f"{sum(bool(r.get('stable')) for r in ok)} of {len(ok)}"})
    if ok and "vc_target_met" in ok[0]:
        target = (description.get("spec", {}).get("outputs", {}) or {}).get("vc_target", "VC-E")
        shares.append({"quantity": f"VC target {target} met",
                       "runs": f"{sum(bool(r.get('vc_target_met')) for r in ok)} of {len(ok)}"})
    if ok and "found" in ok[0]:
        shares.append({"quantity": "diagnosis names exactly the hidden effect(s)",
                       "runs": f"{sum(bool(r.get('found')) for r in ok)} of {len(ok)}"})
    if ok and "verdict" in ok[0]:
        verdicts = Counter(f"{r.get('verdict')}: {r.get('effect')}" for r in ok)
        shares += [{"quantity": f"verdict {v}", "runs": f"{n} of {len(ok)}"}
                   for v, n in sorted(verdicts.items())]
    if ok and "coverage_2se" in ok[0]:
        shares.append({"quantity": "identified within 2 standard errors of the truth (mean "
                                   "share of the parameters)",
                       "runs": f"{np.mean([r['coverage_2se'] for r in ok]):.3f}"})
    if ok and "vc_class" in ok[0]:
        classes = Counter(r.get("vc_class") for r in ok)
        shares += [{"quantity": f"best VC class {c}", "runs": f"{classes[c]} of {len(ok)}"}
                   for c in _VC if classes.get(c)]
    if shares:
        sections.append(Section("Shares of the runs that completed", tables=[shares]))
    figures: list[Path] = []
    if len(grid) == 2:
        figures += _heat_maps(rows, grid, outputs, folder)
        note = ("Heat maps over the grid" + (" (mean over the cases and draws of each cell)"
                                              if random or description.get("cases") else "")
                + "; grey cells had no completed run.")
        sections.append(Section("Grid", note, figures=list(figures)))
    elif len(grid) == 1:
        figures += _line_plots(rows, grid[0], outputs, folder)
        sections.append(Section("Grid", "Each output against the grid axis.",
                                figures=list(figures)))
    if random:
        dist, constant = _distributions(ok, outputs, folder)
        figures += dist
        sections.append(Section(
            "Monte Carlo", f"{random['draws']} draws (seed {random['seed']}) of "
            f"{', '.join(random['variables'])}: histogram and empirical CDF of each output "
            "over the runs that completed" + ("; the outputs in the table are the same in "
                                               "every run." if constant else "."),
            tables=[constant] if constant else [], figures=dist))
    failed = [r for r in rows if r.get("status") != "ok"]
    if failed:
        sections.append(Section(f"Failed runs ({len(failed)})", tables=[[
            {"index": r.get("index"), "key": r.get("key"), "status": r.get("status"),
             "error type": r.get("error_type"), "error": _short(r.get("error"))}
            for r in failed]]))
    shown = description.get("variables", [])
    table_rows = []
    for r in rows[:200]:
        entry = {"index": r.get("index"), "status": r.get("status")}
        entry.update({v: r.get(v) for v in shown})
        entry.update({c: r.get(c) for c in ("peak_transmissibility_db", "rms_reduction_db",
                                             "vc_class", "stable", "max_abs_error",
                                             "worst_parameter", "reduced_chi2", "verdict",
                                             "effect", "found") if c in r})
        entry["elapsed (s)"] = r.get("elapsed_s")
        table_rows.append(entry)
    sections.append(Section("Runs" + (" (first 200)" if len(rows) > 200 else ""),
                            tables=[table_rows]))
    return write_html_report(out / "report.html",
                             f"avis sweep: {description.get('name', out.name)}", sections)
