"""The diagnosis report: figures and one self-contained HTML page of a diagnosis or refit.

Outputs in the folder given: ``diagnose.html``, the PNG figures (residual maps before
and after, overlays, the error history of a refit).
"""

from __future__ import annotations

from pathlib import Path

from .figures import overlay_figure, residual_map_figure
from .html_report import Section, write_html_report

__all__ = ["write_diagnosis_report"]


def _history_figure(history: list[dict], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    labels = [h["model"] for h in history]
    values = [h["chi2_per_point"] for h in history]
    ax.semilogy(range(len(values)), values, "o-")
    ax.axhline(1.0, color="0.5", ls="--", lw=1, label="noise (1 per residual)")
    ax.set_xticks(range(len(values)), [lbl.split(" + ")[-1] if i else lbl
                                       for i, lbl in enumerate(labels)], rotation=20, fontsize=8)
    ax.set_ylabel("chi-square per residual")
    ax.set_title("error over successive additions")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def write_diagnosis_report(out: Path, title: str, diagnosis=None, refit=None,
                           extra_files: dict | None = None) -> dict[str, Path]:
    """Figures and the HTML report of a diagnosis and/or a refit; returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    sections = []
    source = refit if refit is not None else diagnosis
    before, after = source.before, source.after
    if diagnosis is not None:
        sections.append(Section("Verdict", diagnosis.summary(), preformatted=True))
    if refit is not None:
        sections.append(Section("Effects added: the error falls", refit.summary(), preformatted=True))
    sections.append(Section("Compare: where the nominal model fails", before.summary(),
                            preformatted=True))
    if diagnosis is not None:
        rows = [{"rank": i + 1, "candidate": c.label, "score": c.score, "delta": c.delta,
                 "chi2_per_residual": c.chi2_per_point, "k": c.n_parameters, "stage": c.stage,
                 "parameters": "; ".join(p.text() for p in c.parameters)}
                for i, c in enumerate(diagnosis.ranking)]
        sections.append(Section(f"Ranking ({diagnosis.criterion.upper()}; delta against the "
                                f"refitted nominal model, chi-square per residual {diagnosis.nominal.chi2_per_point:.4g})",
                                tables=[rows]))
    files["residual_map_before"] = residual_map_figure(before, out / "residual_map_before.png",
                                                       title="nominal model: misfit in standard deviations")
    figs = [files["residual_map_before"]]
    if after is not None:
        label = refit.final.label if refit is not None else diagnosis.best.label
        files["residual_map_after"] = residual_map_figure(after, out / "residual_map_after.png",
                                                          title=f"with {label}: misfit in standard deviations")
        figs.append(files["residual_map_after"])
        files["overlay"] = overlay_figure(before.tests, out / "overlay_before_after.png",
                                          title="measured, nominal model and with the effect",
                                          others=[(f"with {label}", after.tests)])
        per_test = (refit or diagnosis).per_test()
        sections.append(Section("Error per test, before and after",
                                "nrmse_db: 20 log10(||model - measured|| / ||measured||); chi2: "
                                "mean squared misfit in standard deviations (low-coherence points "
                                "excluded).", tables=[per_test]))
    else:
        files["overlay"] = overlay_figure(before.tests, out / "overlay_before.png",
                                          title="measured and nominal model")
    sections.append(Section("Residual maps", figures=figs))
    sections.append(Section("Measured and model FRFs", figures=[files["overlay"]]))
    if refit is not None:
        files["history"] = _history_figure(refit.history(), out / "error_history.png")
        sections.append(Section("Error history", tables=[refit.history()], figures=[files["history"]]))
    if extra_files:
        sections.append(Section("Files", "\n".join(f"{k}: {v}" for k, v in extra_files.items()),
                                preformatted=True))
    files["html"] = write_html_report(out / "diagnose.html", title, sections)
    return files
