"""`avis compare`: figures, summary and HTML report of a campaign against a model."""

from __future__ import annotations

import json
from pathlib import Path

from ..identification.campaign_io import load_campaign
from ..physics import load_table
from ..physics.files import atomic_write_text, json_safe, write_json
from .compare import Comparison, compare_campaign, model_for_table
from .figures import overlay_figure, residual_map_figure
from .html_report import Section, write_html_report

__all__ = ["write_comparison", "run_compare"]


def write_comparison(comparison: Comparison, out: Path, *, title: str, stem: str = "compare"
                     ) -> dict[str, Path]:
    """Overlay and residual-map PNGs, the summary as text and JSON, and the HTML report."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "overlay": overlay_figure(comparison.tests, out / f"{stem}_overlay.png",
                                  title=f"{title}: measured vs model"),
        "residual_map": residual_map_figure(comparison, out / f"{stem}_residual_map.png",
                                            title=f"{title}: misfit in standard deviations"),
    }
    atomic_write_text(out / f"{stem}_summary.txt", comparison.summary() + "\n")
    write_json(out / f"{stem}.json", comparison.to_dict())
    files["html"] = write_html_report(out / f"{stem}.html", title, [
        Section("Where the model fails", comparison.summary(), preformatted=True),
        Section("Error per test", "nrmse_db: 20 log10(||model - measured|| / ||measured||); "
                "fit_percent: 100 (1 - ||model - measured|| / ||measured||); chi2_per_point: "
                "mean squared misfit in standard deviations (about 1 for noise); points with "
                "low coherence excluded.", tables=[comparison.per_test()]),
        Section("Residual map", figures=[files["residual_map"]]),
        Section("Measured and model FRFs", figures=[files["overlay"]]),
    ])
    return files


def run_compare(campaign_path: Path, table_path: Path | None, out: Path, as_json: bool,
                band: tuple[float, float] | None = None) -> int:

    campaign = load_campaign(campaign_path)
    table = campaign.table if table_path is None else load_table(table_path)
    comparison = compare_campaign(campaign, model_for_table(table), band=band)
    files = write_comparison(comparison, out, title=f"{campaign.name} vs {table.name}")
    if as_json:
        print(json.dumps(json_safe({**comparison.to_dict(),
                                    "files": {k: str(v) for k, v in files.items()}}),
                         indent=2, allow_nan=False))
    else:
        print(comparison.summary())
        print(f"report: {files['html']}")
    return 0
