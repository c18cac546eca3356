"""Figures people look at: transmissibility and FRF overlays, saved as PNG (matplotlib, Agg)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from .physics.files import atomic_write

__all__ = ["Curve", "bode_figure", "save_figure", "signals_figure"]


def save_figure(fig, path: str | Path, dpi: int = 100) -> Path:
    """Write a matplotlib figure as PNG (creating the folder; atomically, so an error leaves no
    partial PNG), close it, return the path."""
    import matplotlib.pyplot as plt

    try:
        path = atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    finally:
        plt.close(fig)
    return path


@dataclass(frozen=True)
class Curve:
    """One curve of a Bode plot: frequencies (Hz), complex values, a label and a style."""

    frequency_hz: np.ndarray
    values: np.ndarray
    label: str
    style: str = "-"
    width: float = 1.5


def bode_figure(curves: Sequence[Curve], path: str | Path, *, title: str,
                magnitude_label: str = "magnitude (dB)", db: bool = True,
                f_range: tuple[float, float] | None = None, phase: bool = True) -> Path:
    """Magnitude (dB, or linear if ``db`` is False) and phase (deg) against log frequency."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = 2 if phase else 1
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(8, 6 if phase else 4), squeeze=False)
    mag_ax = axes[0, 0]
    for c in curves:
        mag = 20 * np.log10(np.abs(c.values)) if db else np.abs(c.values)
        mag_ax.semilogx(c.frequency_hz, mag, c.style, lw=c.width, label=c.label)
        if phase:
            axes[1, 0].semilogx(c.frequency_hz, np.degrees(np.unwrap(np.angle(c.values))), c.style,
                                lw=c.width, label=c.label)
    mag_ax.set_ylabel(magnitude_label)
    mag_ax.set_title(title)
    mag_ax.grid(True, which="both", alpha=0.3)
    mag_ax.legend(fontsize=8)
    if phase:
        axes[1, 0].set_ylabel("phase (deg)")
        axes[1, 0].grid(True, which="both", alpha=0.3)
    axes[-1, 0].set_xlabel("frequency (Hz)")
    if f_range:
        mag_ax.set_xlim(*f_range)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)


def signals_figure(result, path: str | Path, *, start: float | None = None,
                   stop: float | None = None, title: str = "") -> Path:
    """One panel per signal of a run result against time (s), units from its metadata;
    ``start``/``stop`` (s) limit the time shown."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = result.names
    keep = np.ones(len(result.time), dtype=bool)
    if start is not None:
        keep &= result.time >= start
    if stop is not None:
        keep &= result.time <= stop
    fig, axes = plt.subplots(len(names), 1, sharex=True, squeeze=False,
                             figsize=(9, 1.6 + 1.5 * len(names)))
    for ax, name in zip(axes[:, 0], names):
        unit = result.unit(name)
        ax.plot(result.time[keep], result[name][keep], lw=0.8)
        ax.set_ylabel(f"{name}\n({unit})" if unit else name, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("time (s)")
    if title:
        axes[0, 0].set_title(title)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
