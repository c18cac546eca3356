"""Model against measurement: where the model fails, and where the data is unreliable.

For every test of a campaign the model's FRF is set beside the measured one with the
measurement's standard deviation (from coherence and number of averages,
:func:`avis.identification.residuals.measurement_sigma`). Misfit is expressed in
units of that standard deviation, so that noise reads near 1 and a missing effect
stands out:

* ``z`` per point: the RMS over real and imaginary parts of (model - measured) / sigma;
* ``z_magnitude`` and ``z_phase``: the magnitude ratio |model| / |measured| - 1 and the
  phase difference arg(model / measured) (rad, in (-pi, pi]), each divided by the relative
  standard deviation sigma / |measured| (which is the standard deviation of both for a
  small error). Ratio and angle stay true for large errors: a model 3 times too high in
  antiphase is "too high" and "lags" or "leads" by about 180 degrees, never "too low".

Per test: the normalised RMS error in dB (20 log10 of ||model - measured|| /
||measured||), the fit % (100 (1 - ||model - measured|| / ||measured||)) and the
chi-square per point. Points with coherence below ``coherence_floor`` are reported
as unreliable data, never as a model failure.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..identification.campaign import Campaign, FrfTest
from ..identification.residuals import MeasurementWeights, measurement_sigma
from ..physics import TableModel

__all__ = ["TestComparison", "Region", "Comparison", "compare_campaign", "model_for_table"]


def model_for_table(table) -> TableModel:
    """The model of a table description: the rigid-body model, plus its ``[[effect]]``
    entries when it has any."""
    return TableModel(table)


def _magnitude_words(ratio: float) -> str:
    """'model too high (x3.1)' or 'model too low (x0.42)' from |model| / |measured|."""
    return f"model too {'high' if ratio > 1 else 'low'} (x{ratio:.3g})"


def _model_frf(model, test: FrfTest) -> np.ndarray:
    try:
        return model.frequency_response(test.frequency_hz, dict(test.drive), test.response,
                                        level=test.level)
    except TypeError:  # a model without amplitude-dependent effects takes no level
        return model.frequency_response(test.frequency_hz, dict(test.drive), test.response)


@dataclass(frozen=True)
class Region:
    """A contiguous frequency band of one test where the model misses the data."""

    test: str
    f_lo: float
    f_hi: float
    kind: str  # "magnitude", "phase" or "magnitude and phase"
    max_z: float
    sign: str  # "model too high", "model too low", "model leads", "model lags", or both
    magnitude_ratio: float = 1.0  # median |model| / |measured| over the region
    phase_deg: float = 0.0        # mean arg(model / measured) over the region (circular), deg

    def sentence(self) -> str:
        return (f"test {self.test}: {self.f_lo:.3g}-{self.f_hi:.3g} Hz, {self.kind} "
                f"({self.sign}) off by up to {self.max_z:.0f} standard deviations")


@dataclass(frozen=True)
class TestComparison:
    """One test: measured and model FRFs, the measurement sigma and the misfit."""

    id: str
    frequency_hz: np.ndarray
    measured: np.ndarray
    model: np.ndarray
    sigma: np.ndarray
    coherence: np.ndarray | None
    reliable: np.ndarray
    absolute: bool

    @property
    def z(self) -> np.ndarray:
        return np.abs(self.model - self.measured) / (np.sqrt(2.0) * self.sigma)

    @property
    def relative_error(self) -> np.ndarray:
        return self.model / self.measured - 1.0

    @property
    def magnitude_ratio(self) -> np.ndarray:
        return np.abs(self.model) / np.abs(self.measured)

    @property
    def phase_difference(self) -> np.ndarray:
        """arg(model / measured), rad, in (-pi, pi]."""
        return np.angle(self.model / self.measured)

    @property
    def z_magnitude(self) -> np.ndarray:
        eps = self.sigma / np.abs(self.measured)
        return (self.magnitude_ratio - 1.0) / eps

    @property
    def z_phase(self) -> np.ndarray:
        eps = self.sigma / np.abs(self.measured)
        return self.phase_difference / eps

    @property
    def nrmse_db(self) -> float:
        d = np.linalg.norm((self.model - self.measured)[self.reliable])
        return float(20.0 * np.log10(max(d, 1e-300) / np.linalg.norm(self.measured[self.reliable])))

    @property
    def fit_percent(self) -> float:
        d = np.linalg.norm((self.model - self.measured)[self.reliable])
        return float(100.0 * (1.0 - d / np.linalg.norm(self.measured[self.reliable])))

    @property
    def chi2_per_point(self) -> float:
        """Mean of z^2 over reliable points: about 1 when the model explains the data."""
        return float(np.mean(self.z[self.reliable] ** 2))


@dataclass
class Comparison:
    """The comparison of a campaign with a model, with its plain-words summary."""

    campaign: str
    tests: list[TestComparison]
    regions: list[Region]
    unreliable: list[tuple[str, float, float, float]]  # (test, f_lo, f_hi, min coherence)
    threshold: float
    coherence_floor: float
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def chi2_per_point(self) -> float:
        z2 = np.concatenate([t.z[t.reliable] ** 2 for t in self.tests])
        return float(np.mean(z2))

    @property
    def fails(self) -> bool:
        return bool(self.regions)

    def per_test(self) -> list[dict]:
        return [{"test": t.id, "nrmse_db": round(t.nrmse_db, 3), "fit_percent": round(t.fit_percent, 3),
                 "chi2_per_point": round(t.chi2_per_point, 4),
                 "max_z": round(float(np.max(t.z[t.reliable], initial=0.0)), 3)} for t in self.tests]

    def summary(self) -> str:
        """Where the model fails (tests, bands, magnitude or phase, how many standard
        deviations) and where the data is unreliable (low coherence)."""
        lines = [f"campaign {self.campaign}: {len(self.tests)} tests, chi-square per point "
                 f"{self.chi2_per_point:.2f} (about 1 when the model explains the data "
                 "within its noise)"]
        if self.regions:
            failing = sorted({r.test for r in self.regions}, key=_sort_key)
            lines.append(f"The model fails in {len(failing)} of {len(self.tests)} tests "
                         f"({', '.join(failing)}), by more than {self.threshold:g} standard "
                         "deviations:")
            lines += [f"  - {r.sentence()}" for r in self.regions]
            lo = min(r.f_lo for r in self.regions)
            hi = max(r.f_hi for r in self.regions)
            lines.append(f"  Misfit spans {lo:.3g}-{hi:.3g} Hz.")
        else:
            lines.append(f"The model explains every test within {self.threshold:g} standard "
                         "deviations of the measurement noise.")
        if self.unreliable:
            lines.append(f"Unreliable data (coherence below {self.coherence_floor:g}; a data-quality "
                         "issue such as ground motion or sensor noise, not a model failure):")
            by_test: dict[str, list[str]] = {}
            for t, a, b, c in self.unreliable:
                by_test.setdefault(t, []).append(f"{a:.3g}-{b:.3g} Hz (down to {c:.2f})")
            lines += [f"  - test {t}: {'; '.join(bands)}" for t, bands in by_test.items()]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {"campaign": self.campaign, "chi2_per_point": round(self.chi2_per_point, 4),
                "fails": self.fails, "threshold_sigma": self.threshold,
                "per_test": self.per_test(),
                "regions": [r.__dict__ for r in self.regions],
                "unreliable": [{"test": t, "f_lo": a, "f_hi": b, "min_coherence": c}
                               for t, a, b, c in self.unreliable]}


def _sort_key(test_id: str):
    return (0, int(test_id), "") if test_id.isdigit() else (1, 0, test_id)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges where mask is true."""
    runs, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        elif not m and start is not None:
            runs.append((start, i))
            start = None
    if start is not None:
        runs.append((start, len(mask)))
    return runs


def compare_campaign(campaign: Campaign, model=None, *, band: tuple[float, float] | None = None,
                     threshold: float = 4.0, coherence_floor: float = 0.8, min_points: int = 2,
                     weights: MeasurementWeights = MeasurementWeights()) -> Comparison:
    """Compare every test of ``campaign`` with ``model`` (default: the model of the
    campaign's table, effects included).

    A *region* is a run of at least ``min_points`` reliable frequencies whose misfit
    exceeds ``threshold`` standard deviations.
    """
    model = model_for_table(campaign.table) if model is None else model
    tests: list[TestComparison] = []
    regions: list[Region] = []
    unreliable: list[tuple[str, float, float, float]] = []
    for raw in campaign.tests:
        t = raw if band is None else raw.band(*band)
        if len(t.frequency_hz) == 0:
            continue
        sigma, absolute = measurement_sigma(t, weights)
        h_model = _model_frf(model, t)
        coh = None if t.coherence is None else np.asarray(t.coherence, dtype=float)
        reliable = np.ones(t.frequency_hz.shape, bool) if coh is None else coh >= coherence_floor
        tc = TestComparison(t.id, t.frequency_hz, t.H, h_model, sigma, coh, reliable, absolute)
        tests.append(tc)
        f = t.frequency_hz
        for a, b in _runs(~reliable):
            unreliable.append((t.id, float(f[a]), float(f[b - 1]), float(coh[a:b].min())))
        bad = (tc.z > threshold) & reliable
        for a, b in _runs(bad):
            if b - a < min_points:
                continue
            zm, zp = np.abs(tc.z_magnitude[a:b]).max(), np.abs(tc.z_phase[a:b]).max()
            if zm > 2 * zp:
                kind = "magnitude"
            elif zp > 2 * zm:
                kind = "phase"
            else:
                kind = "magnitude and phase"
            ratio = float(np.median(tc.magnitude_ratio[a:b]))
            # circular mean: phases near +-180 deg must not average to 0
            phase = float(np.degrees(np.angle(np.sum(np.exp(1j * tc.phase_difference[a:b])))))
            words = []
            # the dominant kind always, the other when it is large in itself
            if kind != "phase" or abs(np.log(ratio)) > np.log(1.25):
                words.append(_magnitude_words(ratio))
            if kind != "magnitude" or abs(phase) > 30.0:
                words.append(f"model {'leads' if phase > 0 else 'lags'} by {abs(phase):.0f} deg")
            regions.append(Region(t.id, float(f[a]), float(f[b - 1]), kind,
                                  float(tc.z[a:b].max()), ", ".join(words), ratio, phase))
    if not tests:
        raise ValueError(f"campaign {campaign.name!r}: no test has frequencies in the band {band}")
    return Comparison(campaign.name, tests, regions, unreliable, threshold, coherence_floor)
