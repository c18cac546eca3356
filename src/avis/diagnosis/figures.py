"""Figures of a comparison: overlays with the measurement's uncertainty band and the
residual map (tests x frequency, in standard deviations). PNG, matplotlib Agg."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..plots import save_figure
from .compare import Comparison, TestComparison

__all__ = ["overlay_figure", "make_overlay_figure", "residual_map_figure"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def overlay_figure(tests: Sequence[TestComparison], path: str | Path, *, title: str,
                   others: Sequence[tuple[str, Sequence[TestComparison]]] = (),
                   columns: int = 3) -> Path:
    """Measured (with a +-2 sigma band) and model magnitude and phase, one panel pair
    per test; ``others`` adds further models (e.g. after an effect was added). Saved as
    PNG (see :func:`make_overlay_figure`)."""
    return save_figure(make_overlay_figure(tests, title=title, others=others, columns=columns),
                       path)


def make_overlay_figure(tests: Sequence[TestComparison], *, title: str,
                        others: Sequence[tuple[str, Sequence[TestComparison]]] = (),
                        columns: int = 3):
    """The matplotlib figure of :func:`overlay_figure`. Laid out by matplotlib's
    constrained layout, which (unlike ``tight_layout``) makes room for the figure title
    above the panel titles, so no title overlaps another or a panel."""
    plt = _plt()
    n = len(tests)
    cols = min(columns, n)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(2 * rows, cols, figsize=(4.2 * cols, 4.4 * rows + 0.4),
                             squeeze=False, sharex=True, layout="constrained")
    for k, t in enumerate(tests):
        r, c = divmod(k, cols)
        am, ap = axes[2 * r, c], axes[2 * r + 1, c]
        f = t.frequency_hz
        mag = np.abs(t.measured)
        band = 2.0 * t.sigma * np.sqrt(2.0)
        lo = np.maximum(mag - band, mag * 1e-3)
        am.fill_between(f, 20 * np.log10(lo), 20 * np.log10(mag + band), color="0.8",
                        label="measured +- 2 sigma")
        am.semilogx(f, 20 * np.log10(mag), "k-", lw=1.2, label="measured")
        am.semilogx(f, 20 * np.log10(np.abs(t.model)), "r--", lw=1.2, label="model")
        ap.semilogx(f, np.degrees(np.angle(t.measured)), "k-", lw=1.2)
        ap.semilogx(f, np.degrees(np.angle(t.model)), "r--", lw=1.2)
        for (label, alt), style in zip(others, ("b-.", "g:", "m-.")):
            a = {x.id: x for x in alt}.get(t.id)
            if a is not None:
                am.semilogx(a.frequency_hz, 20 * np.log10(np.abs(a.model)), style, lw=1.2, label=label)
                ap.semilogx(a.frequency_hz, np.degrees(np.angle(a.model)), style, lw=1.2)
        if t.coherence is not None:
            weak = ~t.reliable
            if np.any(weak):
                am.semilogx(f[weak], 20 * np.log10(mag[weak]), "y.", ms=3, label="low coherence")
        am.set_title(f"test {t.id}", fontsize=9)
        am.grid(True, which="both", alpha=0.3)
        ap.grid(True, which="both", alpha=0.3)
        if c == 0:
            am.set_ylabel("|H| (dB re 1 unit/V)")
            ap.set_ylabel("phase (deg)")
        if k == 0:
            am.legend(fontsize=6)
    for k in range(n, rows * cols):
        r, c = divmod(k, cols)
        axes[2 * r, c].axis("off")
        axes[2 * r + 1, c].axis("off")
    for c in range(cols):
        axes[-1, c].set_xlabel("frequency (Hz)")
    fig.suptitle(title, wrap=True)
    return fig


def residual_map_figure(comparison: Comparison, path: str | Path, *, title: str,
                        vmax: float | None = None) -> Path:
    """Misfit z (standard deviations) for every test (rows) and frequency (columns);
    grey where the data is unreliable (low coherence). The colour scale is logarithmic
    from 0.1 to ``vmax`` (default: 20, or the 99th percentile of the misfit if larger,
    so that a gross misfit still shows its structure)."""
    plt = _plt()
    from matplotlib.colors import LogNorm

    tests = comparison.tests
    if vmax is None:
        z_all = np.concatenate([t.z[t.reliable] for t in tests])
        vmax = max(20.0, float(np.percentile(z_all, 99))) if z_all.size else 20.0
    f_all = np.unique(np.concatenate([t.frequency_hz for t in tests]))
    Z = np.full((len(tests), f_all.size), np.nan)
    for i, t in enumerate(tests):
        idx = np.searchsorted(f_all, t.frequency_hz)
        z = np.where(t.reliable, t.z, np.nan)
        Z[i, idx] = np.clip(z, 0.1, vmax)
    fig, ax = plt.subplots(figsize=(9, 0.35 * len(tests) + 1.8))
    ax.set_facecolor("0.85")
    edges = np.concatenate([[f_all[0] * 0.98], 0.5 * (f_all[1:] + f_all[:-1]), [f_all[-1] * 1.02]])
    mesh = ax.pcolormesh(edges, np.arange(len(tests) + 1), np.ma.masked_invalid(Z),
                         norm=LogNorm(0.1, vmax), cmap="magma_r", shading="flat")
    ax.set_xscale("log")
    ax.set_yticks(np.arange(len(tests)) + 0.5, [f"test {t.id}" for t in tests], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("frequency (Hz)")
    cb = fig.colorbar(mesh, ax=ax)
    cb.set_label("misfit (standard deviations); grey: low coherence")
    ax.set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)
