"""The paper's control results reproduced by co-simulation: Figures 9 and 10.

For each design (passive, SISO, MIMO) the plant FMU and the controller FMU are
co-simulated under random vertical base motion and the transmissibility Z2/Z1 at
M1 is the H1 estimate, as the paper measured it (Fig. 8). Each curve is set
beside two analytic closed loops: the continuous-time one, and the sampled one
that includes exactly what the master introduces (zero-order hold of the
voltages, the base ramp, one step of delay through each FMU;
:mod:`avis.controllers.sampled_loop`).

Before any run, each design's stability is reported from the analytic model
(continuous and sampled closed-loop poles, SISO loop margins), and an unstable
design is not run.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from avis.build_scripts.build_plant import build_plant_fmu
from avis.controllers.build import build_controller_fmu
from avis.controllers.design import (
    closed_loop_transmissibility,
    mimo_design,
    passive_design,
    siso_design,
    stability_report,
)
from avis.controllers.sampled_loop import sampled_transmissibility
from avis.harness.transmissibility import (
    closed_loop_system,
    cosimulate_transmissibility,
    vertical_test_motion,
)
from avis.physics import TableModel, reference_table
from avis.physics.files import atomic_write_text
from avis.plots import Curve, bode_figure

__all__ = ["DesignResult", "ControlComparison", "compare_controllers"]


def _db(x: np.ndarray) -> np.ndarray:
    return 20.0 * np.log10(np.abs(x))


@dataclass
class DesignResult:
    """One design's co-simulated and analytic transmissibility and its figures (dB)."""

    name: str
    frequency_hz: np.ndarray
    cosimulated: np.ndarray
    coherence: np.ndarray
    continuous: np.ndarray
    sampled: np.ndarray
    stability: str
    figures: dict = field(default_factory=dict)


@dataclass
class ControlComparison:
    """Passive, SISO and MIMO results with the settings they were produced with."""

    step_s: float
    duration_s: float
    ordering: str
    seed: int
    results: dict[str, DesignResult]
    pngs: dict[str, Path] = field(default_factory=dict)

    def peak_table(self) -> list[dict]:
        """Peak transmissibility (1-50 Hz) and high-frequency deviation per design."""
        rows = []
        passive = self.results.get("passive")
        for name, r in self.results.items():
            rows.append({"design": name, **{k: round(float(v), 4) for k, v in r.figures.items()}})
            if passive is not None and name != "passive":
                rows[-1]["peak_below_passive_db"] = round(
                    passive.figures["peak_db"] - r.figures["peak_db"], 4)
        return rows


def _figures(f, cosim, cont, sampled, passive_cosim=None) -> dict:
    band = (f >= 1.0) & (f <= 50.0)
    peak = int(np.argmax(np.where(band, np.abs(cosim), -np.inf)))
    out = {
        "peak_db": float(_db(cosim[peak])), "peak_hz": float(f[peak]),
        "max_dev_vs_sampled_db_1_50hz": float(np.max(np.abs(_db(cosim[band]) - _db(sampled[band])))),
        "max_dev_vs_continuous_db_1_50hz": float(np.max(np.abs(_db(cosim[band]) - _db(cont[band])))),
        "continuous_peak_db": float(np.max(_db(cont[band]))),
    }
    if passive_cosim is not None:
        high = f > 50.0
        out["max_dev_from_passive_above_50hz_db"] = float(
            np.max(np.abs(_db(cosim[high]) - _db(passive_cosim[high]))))
    return out


def compare_controllers(out: Path, *, step: float = 5e-4, duration: float = 120.0,
                        segment_s: float = 8.0, ordering: str = "jacobi", seed: int = 20261213,
                        dist: Path = Path("dist"), say: Callable[[str], None] = print,
                        plant_fmu: Path | None = None) -> ControlComparison:
    """Build the controller FMUs, report stability, co-simulate each design and write
    Figure 9 (passive vs SISO) and Figure 10 (passive, SISO, MIMO) to ``out``."""

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    model = TableModel(reference_table())
    plant = plant_fmu or build_plant_fmu(None, Path(dist) / "IsolationTable.fmu")
    designs = {"passive": passive_design(model), "siso": siso_design(model),
               "mimo": mimo_design(model)}
    motion = vertical_test_motion(duration, step, seed=seed)
    results: dict[str, DesignResult] = {}
    for name, design in designs.items():
        report = stability_report(model, design, h=step, ordering=ordering)
        say(f"      {name}: {'stable' if report.stable else 'UNSTABLE'} (continuous max Re(s) = "
            f"{max(report.continuous_poles.real):.3f} 1/s; sampled at {step * 1e3:g} ms max |z| = "
            f"{report.spectral_radius:.6f})")
        if not report.stable:
            raise ValueError(f"design {name!r} is unstable (see the report above); not run")
        controller = None if name == "passive" else build_controller_fmu(
            design, Path(dist) / f"{name.capitalize()}Controller.fmu")
        system = closed_loop_system(plant, controller, name=f"table_{name}")
        say(f"      co-simulating {name} ({duration:.0f} s at {step * 1e3:g} ms, {ordering})")
        run = cosimulate_transmissibility(system, motion, ordering=ordering, segment_s=segment_s,
                                          ssp_path=out / f"table_{name}.ssp", floor_inside=True)
        run.result.save(out / f"run_{name}.npz")
        est = run.estimate.band(1.0, 100.0)
        f = est.frequency_hz
        cont = closed_loop_transmissibility(model, design, f)
        sampled = sampled_transmissibility(model, design, step, f, ordering=ordering,
                                           base_rate=run.base_rate)
        passive = results.get("passive")
        figs = _figures(f, est.H, cont, sampled, None if passive is None else passive.cosimulated)
        results[name] = DesignResult(name, f, est.H, est.coherence, cont, sampled, str(report), figs)

    pngs = {}
    colours = {"passive": "k", "siso": "b", "mimo": "r"}

    def curves(names):
        cs = []
        for n in names:
            r = results[n]
            c = colours[n]
            cs.append(Curve(r.frequency_hz, r.cosimulated, f"{n}: co-simulation (H1)", f"{c}-", 2.0))
            cs.append(Curve(r.frequency_hz, r.continuous, f"{n}: analytic, continuous", f"{c}--", 1.0))
        return cs

    pngs["figure9"] = bode_figure(curves(["passive", "siso"]), out / "figure9_transmissibility_siso.png",
                                  title="Fig. 9: vertical transmissibility Z2/Z1, passive vs SISO",
                                  magnitude_label="|Z2/Z1| (dB)")
    pngs["figure10"] = bode_figure(curves(["passive", "siso", "mimo"]),
                                   out / "figure10_transmissibility_controllers.png",
                                   title="Fig. 10: vertical transmissibility, passive, SISO, MIMO",
                                   magnitude_label="|Z2/Z1| (dB)")
    comparison = ControlComparison(step, duration, ordering, seed, results, pngs)
    atomic_write_text(out / "stability.txt",
                      "\n\n".join(r.stability for r in results.values()) + "\n")
    rows = comparison.peak_table()
    keys = sorted({k for r in rows for k in r}, key=lambda k: (k != "design", k))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=keys, lineterminator="\r\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(out / "transmissibility_peaks.csv", buffer.getvalue())
    return comparison
