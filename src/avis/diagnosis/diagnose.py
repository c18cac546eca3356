"""Find the physical effect a table model is missing, from a measured campaign.

:func:`diagnose` refits the nominal parameters (the paper's 20 unknowns by default)
together with each candidate effect of the catalog (:mod:`avis.physics.effects`), and
pairs of effects where no single one explains the data, and ranks them by an
information criterion that penalises the added parameters. With the measurement
weighting the cost is a chi-square, so

    BIC = chi2 + k ln N,    AIC = chi2 + 2 k

(N real residuals, k parameters the data see). The steps:

1. *nominal*: the 20 nominal parameters fitted alone (no effect);
2. *screen*: every candidate's effect parameters fitted against the misfit the nominal
   parameters cannot remove (the residual projected off the nominal fit's Jacobian, a
   linearised profile), from several starts where the likelihood is multimodal
   (delays, resonance frequencies, signs of offsets and tilts);
3. *refit*: the best few candidates fitted again with every nominal parameter free;
4. *pairs*: when the best single candidate leaves the chi-square per residual above
   ``explained_chi2``, pairs of the best singles are screened and refitted the same way.

Verdicts (:class:`Verdict`): ``"missing_effect"`` (one effect, or ``"missing_effects"``
for a pair) when it lowers the criterion by at least ``significance`` *and* the
chi-square by at least ``min_improvement`` (a relative fall: a statistically
significant but negligible gain is not a finding); ``"no_missing_effect"`` when
nothing does and the nominal model already explains the data; ``"unexplained"`` when
even the best candidate leaves the misfit well above the noise. Near-equivalent
alternatives are candidates within ``near_equivalent`` of the best score, or whose
fitted responses differ from the best's by less than that chi-square. Low coherence is
data quality (the weighting already discounts those points) and is reported as such.
Amplitude-dependent effects (friction) are fitted with the random-drive equivalent
linearisation at each test's level; only tests repeated at several levels can tell
them from a linear damping.

Example
-------
>>> from avis.diagnosis import diagnose             # doctest: +SKIP
>>> result = diagnose(campaign)                     # doctest: +SKIP
>>> print(result.summary())                         # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from ..identification.campaign import Campaign
from ..identification.residuals import MeasurementWeights
from ..identification.table1 import IDENTIFIED_PARAMETERS
from ..physics import TableDescription
from ..physics.effects import available_effects, resolve_effect
from .blas_threads import single_threaded_blas
from .compare import Comparison, compare_campaign
from .effect_fit import (Candidate, CampaignData, FitOutcome, ParameterSpace, fit_parameters)

__all__ = ["DiagnoseOptions", "FittedParameter", "CandidateResult", "Verdict", "Diagnosis",
           "diagnose", "default_candidates", "START_VALUES"]


@dataclass(frozen=True)
class DiagnoseOptions:
    """Settings of :func:`diagnose`.

    criterion        ``"bic"`` or ``"aic"``
    significance     a candidate must lower the criterion by at least this much
    min_improvement  ... and the chi-square by at least this fraction
    explained_chi2   chi-square per real residual at or below which a model explains the
                     data (1 is the noise; the coherence-based sigma of a few averages is
                     itself uncertain, hence the margin)
    near_equivalent  score difference (and response-difference chi-square) within which
                     candidates are near-equivalent
    refit_top        candidates refitted with every nominal parameter after screening
    pair_top         best singles combined into pairs
    max_nfev_*       iteration limits of the least-squares fits (scipy's max_nfev: the
                     finite-difference Jacobians are not counted)
    most_of_misfit   a candidate that removes at least this share of the nominal fit's
                     excess chi-square (above one per residual) is named even when the
                     rest stays above the noise (an approximate model of the effect, e.g.
                     friction's linearisation, or a second, smaller effect)
    """

    criterion: str = "bic"
    significance: float = 10.0
    min_improvement: float = 0.05
    explained_chi2: float = 1.5
    near_equivalent: float = 10.0
    refit_top: int = 3
    pair_top: int = 4
    max_nfev_nominal: int = 40
    max_nfev_screen: int = 15
    max_nfev_refit: int = 12
    coherence_floor: float = 0.8
    most_of_misfit: float = 0.9

    def __post_init__(self) -> None:
        if self.criterion not in ("bic", "aic"):
            raise ValueError(f"criterion must be 'bic' or 'aic', got {self.criterion!r}")


#: Starts of the screening fits where one start is not enough (SI values per start).
START_VALUES: Mapping[str, tuple[Mapping[str, float], ...]] = {
    "time_delay": tuple({"tau": t} for t in (2e-4, 6e-4, 1.5e-3, 3e-3, 6e-3)),
    "actuator_lag": tuple({"tau": t} for t in (1e-4, 4e-4, 1.5e-3, 5e-3)),
    "sensor_highpass": tuple({"f_hp": f, "zeta_hp": 0.707} for f in (0.3, 1.0, 3.0)),
    "plate_mode": tuple({"f_p": f, "zeta_p": 0.02} for f in (30.0, 50.0, 80.0, 130.0, 250.0)),
    "reaction_mass": tuple({"m_a": 0.3, "k_a": 0.3 * (2 * math.pi * f) ** 2, "d_a": 0.6 * f / 10}
                           for f in (12.0, 25.0, 45.0, 80.0, 150.0)),
    "base_compliance": tuple({"m_b": 40.0, "k_f": 40.0 * (2 * math.pi * f) ** 2, "c_f": 20.0 * f}
                             for f in (20.0, 40.0, 70.0, 130.0)),
    "cm_offset": tuple({"dx": sx * 5e-3, "dy": sy * 5e-3} for sx in (1, -1) for sy in (1, -1)),
    "misalignment": tuple({"tilt_a": a, "tilt_b": b} for a, b in
                          ((0.02, 0.0), (-0.02, 0.0), (0.0, 0.02), (0.0, -0.02))),
    "friction": tuple({"F_c": f} for f in (0.15, 1.0)),
    "back_emf": tuple({"resistance": r} for r in (0.5, 2.0, 8.0)),
    "mount_damping": ({"c_s": 70.0, "c_t": 280.0, "c_r": 5.0},
                      {"c_s": 20.0, "c_t": 80.0, "c_r": 2.0}),
}


def default_candidates(table: TableDescription, effects: Sequence[Any] | None = None) -> list[Candidate]:
    """The candidates of a diagnosis: every catalog effect (or ``effects``: ids, specs
    ``path.py:Class`` or Effects); a misalignment once per actuator and once for the
    external accelerometer (the option is not fitted, so each target is a candidate)."""
    chosen = list(available_effects().values()) if effects is None else [resolve_effect(e) for e in effects]
    out: list[Candidate] = []
    for eff in chosen:
        if eff.id == "misalignment":
            for target in list(table.actuator_names) + ["external"]:
                out.append(Candidate(((eff, {"target": target}),)))
        else:
            out.append(Candidate(((eff, {}),)))
    return out


@dataclass(frozen=True)
class FittedParameter:
    """One fitted parameter (SI) with its standard error."""

    effect: str | None  # None: a nominal (table) parameter
    name: str
    unit: str
    value: float
    standard_error: float

    def text(self) -> str:
        se = self.standard_error
        err = f" +- {se:.2g}" if math.isfinite(se) else " (not determined)"
        return f"{self.name} = {self.value:.4g}{err} {self.unit}".rstrip()


@dataclass
class CandidateResult:
    """A candidate after its fit: chi-square on every point, parameters the data see,
    the criterion's score and its difference to the nominal fit."""

    label: str
    effects: tuple[str, ...]
    options: tuple[Mapping[str, str], ...]
    stage: str
    chi2: float
    chi2_per_point: float
    n_parameters: int
    score: float
    delta: float
    parameters: list[FittedParameter]
    nominal_values: dict[str, float]
    per_test_chi2: list[float]
    outcome: FitOutcome | None = field(default=None, repr=False)

    @property
    def model(self):
        return None if self.outcome is None else self.outcome.model

    @property
    def effect_entries(self) -> list[tuple[str, dict[str, Any]]]:
        """``[(effect_id, {param: value, option: value})]`` for TableModel/effects_to_table."""
        out = []
        for eid, opts in zip(self.effects, self.options):
            values = {p.name: p.value for p in self.parameters if p.effect == eid}
            out.append((eid, {**values, **opts}))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "effects": list(self.effects),
                "options": [dict(o) for o in self.options], "stage": self.stage,
                "score": _num(self.score), "delta": _num(self.delta), "chi2": _num(self.chi2),
                "chi2_per_point": _num(self.chi2_per_point), "n_parameters": self.n_parameters,
                "parameters": [{"effect": p.effect, "name": p.name, "unit": p.unit,
                                "value": _num(p.value), "standard_error": _num(p.standard_error)}
                               for p in self.parameters]}


@dataclass(frozen=True)
class Verdict:
    """``kind``: ``missing_effect``, ``missing_effects``, ``no_missing_effect`` or
    ``unexplained``; ``effects`` the candidate label(s) found; ``text`` one paragraph."""

    kind: str
    label: str | None
    text: str


@dataclass
class Diagnosis:
    """The result of :func:`diagnose`."""

    campaign: str
    band_hz: tuple[float, float]
    criterion: str
    n_points: int
    n_residuals: int
    nominal: CandidateResult
    ranking: list[CandidateResult]
    best: CandidateResult | None
    verdict: Verdict
    near_equivalent: list[str]
    explained: list[str]
    remaining: list[str]
    data_quality: list[str]
    notes: list[str]
    elapsed_s: float
    before: Comparison
    after: Comparison | None

    def summary(self) -> str:
        """The diagnosis in plain words."""
        n = self.nominal
        lines = [f"Diagnosis of campaign {self.campaign}: {self.n_points} points in "
                 f"{self.band_hz[0]:g}-{self.band_hz[1]:g} Hz, {len(self.ranking)} candidates, "
                 f"criterion {self.criterion.upper()}, {self.elapsed_s:.1f} s.",
                 f"Nominal model refitted ({len(n.nominal_values)} parameters, no effect): "
                 f"chi-square per residual {n.chi2_per_point:.3g} (about 1, or below, when the "
                 "model explains the data within its noise).",
                 "", f"Verdict: {self.verdict.text}"]
        if self.near_equivalent:
            lines.append("Near-equivalent alternatives (the data cannot tell them apart from "
                         f"the best): {', '.join(self.near_equivalent)}.")
        if self.explained:
            lines += ["", "What it explains (misfit regions of the nominal fit that vanish):"]
            lines += [f"  - {r}" for r in self.explained]
        if self.remaining:
            lines += ["", "Misfit that remains:"] + [f"  - {r}" for r in self.remaining]
        if self.data_quality:
            lines += ["", "Data quality (low coherence: not a model failure, the weighting "
                      "discounts these points):"] + [f"  - {d}" for d in self.data_quality]
        lines += ["", f"Ranking (score = {self.criterion.upper()}; delta against the nominal fit, "
                  "negative is better):",
                  f"  {'candidate':<34}{'delta':>12}{'chi2/res':>10}{'k':>4}  {'stage':<9} parameters"]
        for c in self.ranking[:12]:
            params = "; ".join(p.text() for p in c.parameters)
            lines.append(f"  {c.label:<34}{c.delta:>12.1f}{c.chi2_per_point:>10.3g}"
                         f"{c.n_parameters:>4}  {c.stage:<9} {params}")
        if len(self.ranking) > 12:
            lines.append(f"  ... {len(self.ranking) - 12} more")
        if self.notes:
            lines += ["", "Notes:"] + [f"  - {x}" for x in self.notes]
        return "\n".join(lines)

    def per_test(self) -> list[dict[str, Any]]:
        """Error per test before (nominal fit) and after (best candidate)."""
        after = {t["test"]: t for t in (self.after.per_test() if self.after else [])}
        rows = []
        for t in self.before.per_test():
            a = after.get(t["test"], {})
            rows.append({"test": t["test"], "nrmse_db_before": t["nrmse_db"],
                         "nrmse_db_after": a.get("nrmse_db"),
                         "chi2_before": t["chi2_per_point"], "chi2_after": a.get("chi2_per_point")})
        return rows

    def to_dict(self) -> dict[str, Any]:
        return {
            "campaign": self.campaign, "band_hz": list(self.band_hz), "criterion": self.criterion,
            "n_points": self.n_points, "n_residuals": self.n_residuals,
            "verdict": {"kind": self.verdict.kind, "label": self.verdict.label,
                        "text": self.verdict.text},
            "best": None if self.best is None else self.best.to_dict(),
            "near_equivalent": list(self.near_equivalent),
            "error_before": {"chi2_per_point": _num(self.nominal.chi2_per_point),
                             "score": _num(self.nominal.score)},
            "error_after": None if self.best is None else {
                "chi2_per_point": _num(self.best.chi2_per_point), "score": _num(self.best.score)},
            "nominal": self.nominal.to_dict(),
            "ranking": [c.to_dict() for c in self.ranking],
            "explained": list(self.explained), "remaining": list(self.remaining),
            "data_quality": list(self.data_quality), "per_test": self.per_test(),
            "notes": list(self.notes), "elapsed_s": self.elapsed_s,
        }

    def to_json(self, **kwargs: Any) -> str:
        return json.dumps(self.to_dict(), **kwargs)


def _num(x):
    return None if x is None or not math.isfinite(float(x)) else float(x)


# ----------------------------------------------------------------------------- engine
class RefitEngine:
    def __init__(self, data: CampaignData, table: TableDescription, nominal: Sequence[str],
                 options: DiagnoseOptions):
        self.data, self.table, self.nominal_names, self.options = data, table, tuple(nominal), options
        self.log_n = math.log(data.n_residuals)

    def score(self, chi2: float, k: int) -> float:
        return chi2 + k * (self.log_n if self.options.criterion == "bic" else 2.0)

    def space(self, candidate: Candidate, reference: Mapping[str, float]) -> ParameterSpace:
        return ParameterSpace(self.table, self.nominal_names, candidate, reference)

    def result(self, outcome: FitOutcome, nominal_score: float | None) -> CandidateResult:
        space = outcome.space
        se = outcome.standard_errors(self.data.n_residuals)
        params, nominal_values = [], {}
        for k, p in enumerate(space.params):
            value = space.value(k, float(outcome.theta[k]))
            s = se[k] * space.derivative(k, float(outcome.theta[k]))
            if p.kind == "nominal":
                nominal_values[p.name] = value
            else:
                params.append(FittedParameter(space.candidate.entries[p.entry][0].id, p.name,
                                              p.unit, value, float(s)))
        score = self.score(outcome.chi2, outcome.n_parameters)
        cand = space.candidate
        return CandidateResult(cand.label, cand.ids, tuple(dict(o) for _, o in cand.entries),
                               outcome.stage, outcome.chi2, outcome.chi2 / self.data.n_residuals,
                               outcome.n_parameters, score,
                               score - (nominal_score if nominal_score is not None else score),
                               params, nominal_values, self.data.chi2_per_test(outcome.model),
                               outcome)

    # -- steps -----------------------------------------------------------------------------
    def fit_nominal(self, start: Mapping[str, float]) -> FitOutcome:
        space = self.space(Candidate(()), start)
        return fit_parameters(self.data, space, np.zeros(len(space.params)),
                              max_nfev=self.options.max_nfev_nominal)

    def screen(self, candidate: Candidate, nominal: FitOutcome, projector: np.ndarray,
               nominal_k: int, starts: Sequence[Sequence[Mapping[str, float]]] | None = None,
               table_values: Mapping[str, float] | None = None) -> FitOutcome | None:
        """Fit the candidate's effect parameters with the nominal ones held (projected
        residual), from each start and from two nominal bases: the nominal fit (which
        may have bent to mimic the effect) and the table's own values (right when the
        effect adds to them, e.g. back-EMF damping on top of the mounts' damping)."""
        nominal_values, _ = nominal.space.split(nominal.theta)
        space = self.space(candidate, nominal_values)
        free = np.array([p.kind == "effect" for p in space.params])
        best: FitOutcome | None = None
        best_start = None

        def run(base, start):
            theta0 = space.start(base, start)
            try:
                out = fit_parameters(self.data, space, theta0, free=free, projector=projector,
                                     max_nfev=self.options.max_nfev_screen, stage="screened")
            except (ValueError, np.linalg.LinAlgError):
                return None
            # The projected fit ignores how the nominal parameters would move; take the
            # linearised step of the nominal parameters too when it lowers the chi-square.
            out = self._with_nominal_step(out, nominal)
            out.n_parameters = nominal_k + int(free.sum())
            return out

        for start in starts or candidate_starts(candidate):
            out = run(nominal_values, start)
            if out is not None and (best is None or out.chi2 < best.chi2):
                best, best_start = out, start
        if table_values and best_start is not None:
            # the table's values as the base, from the best start only (half the cost)
            out = run(dict(table_values), best_start)
            if out is not None and out.chi2 < best.chi2:
                best = out
        return best

    def _with_nominal_step(self, out: FitOutcome, nominal: FitOutcome) -> FitOutcome:
        J = nominal.jacobian[:, : nominal.space.n_nominal]
        r = self.data.residuals(out.model, subset=True)
        step, *_ = np.linalg.lstsq(J, -r, rcond=1e-10)
        theta = out.theta.copy()
        n = nominal.space.n_nominal
        theta[:n] = np.clip(theta[:n] + step, out.space.lower[:n], out.space.upper[:n])
        try:
            model = out.space.model(theta, self.data.drive_band)
            rf = self.data.residuals(model)
        except (ValueError, np.linalg.LinAlgError):
            return out
        chi2 = float(rf @ rf)
        if np.isfinite(chi2) and chi2 < out.chi2:
            out.theta, out.chi2, out.model = theta, chi2, model
        return out

    def refit(self, screened: FitOutcome) -> FitOutcome:
        out = fit_parameters(self.data, screened.space, screened.theta,
                             max_nfev=self.options.max_nfev_refit)
        if out.chi2 > screened.chi2:  # keep the better point, with the refit's Jacobian
            out.theta, out.chi2, out.model = screened.theta, screened.chi2, screened.model
        return out


def candidate_starts(candidate: Candidate) -> list[list[dict[str, float]]]:
    """Start values per entry: the effect's START_VALUES, else its typical values;
    for a pair the product of the two lists, capped."""
    per_entry = []
    for eff, _ in candidate.entries:
        listed = START_VALUES.get(eff.id)
        typical = {p.name: (p.typical if p.typical is not None else
                            (p.default if p.bounds[0] <= p.default <= p.bounds[1] and p.default
                             else math.sqrt(max(p.bounds[0], 1e-12) * p.bounds[1])))
                   for p in eff.parameters if p.fitted}
        if listed:
            per_entry.append([{**typical, **s} for s in listed])
        else:
            per_entry.append([typical])
    combos: list[list[dict[str, float]]] = [[]]
    for starts in per_entry:
        combos = [c + [s] for c in combos for s in starts]
    return combos[:12]


def _response_difference(data: CampaignData, a, b) -> float:
    """Chi-square of the difference of two models' responses over the data's sigma."""
    ra, rb = data.residuals(a), data.residuals(b)
    d = ra - rb
    return float(d @ d)


def _regions_text(comparison: Comparison) -> list[str]:
    return [r.sentence() for r in comparison.regions]


def _vanished(before: Comparison, after: Comparison) -> tuple[list[str], list[str]]:
    """Regions of ``before`` with no overlapping region of the same test ``after``, and
    the regions left after."""
    left = {}
    for r in after.regions:
        left.setdefault(r.test, []).append(r)
    gone = [r.sentence() for r in before.regions
            if not any(o.f_lo <= r.f_hi and o.f_hi >= r.f_lo for o in left.get(r.test, []))]
    return gone, [r.sentence() for r in after.regions]


# ----------------------------------------------------------------------------- entry point
def diagnose(campaign: Campaign, *, table: TableDescription | None = None,
             effects: Sequence[Any] | None = None, candidates: Sequence[Candidate] | None = None,
             pairs: bool = True, band: tuple[float, float] | None = None,
             criterion: str | None = None, parameters: Sequence[str] = IDENTIFIED_PARAMETERS,
             options: DiagnoseOptions = DiagnoseOptions(),
             weights: MeasurementWeights = MeasurementWeights()) -> Diagnosis:
    """Rank candidate missing effects for ``campaign`` (see the module docstring).

    Parameters
    ----------
    campaign : measured tests (coherence and averages give the weights).
    table : the model's table (default ``campaign.table``); its values start the fit.
    effects : effect ids, ``path.py:Class`` specs or Effects (default: the catalog).
    candidates : explicit :class:`Candidate` list (overrides ``effects``).
    pairs : also try pairs when no single effect explains the data.
    band : Hz; default the campaign's measured band, else 0.5-100 Hz.
    criterion : ``"bic"`` (default) or ``"aic"``; overrides ``options.criterion``.
    parameters : nominal parameters refitted with every candidate.
    """
    with single_threaded_blas():
        return _diagnose(campaign, table, effects, candidates, pairs, band, criterion,
                         parameters, options, weights)


def _diagnose(campaign, table, effects, candidates, pairs, band, criterion, parameters,
              options, weights) -> Diagnosis:
    t0 = time.perf_counter()
    if criterion is not None:
        options = DiagnoseOptions(**{**options.__dict__, "criterion": criterion})
    table = campaign.table if table is None else table
    if band is None:
        measured = campaign.extra.get("measurement", {}) if isinstance(campaign.extra, Mapping) else {}
        band = tuple(measured.get("band", (0.5, 100.0))) if isinstance(measured, Mapping) else (0.5, 100.0)
    data = CampaignData(campaign, band, weights)
    engine = RefitEngine(data, table, parameters, options)
    notes: list[str] = []

    # 1. nominal
    start = {n: table.parameters()[n] for n in parameters}
    nominal_fit = engine.fit_nominal(start)
    nominal = engine.result(nominal_fit, None)
    nominal_k = nominal_fit.n_parameters
    Jn = nominal_fit.jacobian[:, : nominal_fit.space.n_nominal]
    live = np.linalg.norm(Jn, axis=0) > 0
    projector, _ = np.linalg.qr(Jn[:, live])

    # 2. screen
    cands = list(candidates) if candidates is not None else default_candidates(table, effects)
    if not data.has_levels:
        dropped = [c.label for c in cands if c.amplitude_dependent]
        cands = [c for c in cands if not c.amplitude_dependent]
        if dropped:
            notes.append(f"{', '.join(dropped)} not tried: the tests carry no drive level")
    elif data.n_levels < 2 and any(c.amplitude_dependent for c in cands):
        notes.append("every test was driven at one level: an amplitude-dependent effect "
                     "(friction) cannot be told from a linear damping")
    screened: dict[str, FitOutcome] = {}
    for cand in cands:
        out = engine.screen(cand, nominal_fit, projector, nominal_k, table_values=start)
        if out is not None:
            screened[cand.label] = out
        else:
            notes.append(f"{cand.label}: every fit failed")

    # 3. refit the best
    order = sorted(screened, key=lambda k: engine.score(screened[k].chi2, screened[k].n_parameters))
    final: dict[str, FitOutcome] = dict(screened)
    for label in order[: options.refit_top]:
        final[label] = engine.refit(screened[label])

    def ranked():
        return sorted(final, key=lambda k: engine.score(final[k].chi2, final[k].n_parameters))

    # 4. pairs
    best_label = ranked()[0] if final else None
    explained_chi2 = options.explained_chi2
    if (pairs and best_label is not None
            and final[best_label].chi2 / data.n_residuals > explained_chi2):
        singles = [lbl for lbl in ranked() if " + " not in lbl][: options.pair_top]
        by_label = {c.label: c for c in cands}
        pair_out = {}
        for i, a in enumerate(singles):
            for b in singles[i + 1:]:
                ca, cb = by_label[a], by_label[b]
                if set(ca.ids) & set(cb.ids):
                    continue  # two variants of one effect (misalignment targets)
                cand = ca.combined(cb)
                sa, sb = final[a].space.split(final[a].theta)[1], final[b].space.split(final[b].theta)[1]
                out = engine.screen(cand, nominal_fit, projector, nominal_k, starts=[sa + sb])
                if out is not None:
                    pair_out[cand.label] = out
        for label in sorted(pair_out, key=lambda k: engine.score(pair_out[k].chi2,
                                                                 pair_out[k].n_parameters))[:2]:
            pair_out[label] = engine.refit(pair_out[label])
        final.update(pair_out)

    results = [engine.result(final[k], nominal.score) for k in ranked()]
    best = results[0] if results else None
    if best is not None and len(best.effects) > 1:
        # A pair is the finding only if it removes at least half of the misfit its best
        # single member leaves above the noise; otherwise the second effect is fitting
        # the first one's model error.
        singles = [r for r in results if len(r.effects) == 1 and set(r.effects) <= set(best.effects)]
        if singles:
            single = singles[0]
            excess = max(single.chi2 - data.n_residuals, 1e-300)
            if (single.chi2 - best.chi2) < 0.5 * excess:
                best = single
                notes.append(f"{results[0].label} scores best but removes less than half of the "
                             f"misfit {single.label} leaves: {single.label} is the finding")

    # verdict
    before = compare_campaign(campaign, nominal_fit.model, band=band,
                              coherence_floor=options.coherence_floor, weights=weights)
    data_quality = [f"test {t}: coherence below {options.coherence_floor:g} in {a:.3g}-{b:.3g} Hz "
                    f"(down to {c:.2f})" for t, a, b, c in before.unreliable]
    significant = (best is not None and best.delta <= -options.significance
                   and (nominal.chi2 - best.chi2) >= options.min_improvement * nominal.chi2)
    after = None
    explained, remaining = [], _regions_text(before)
    near: list[str] = []
    if significant:
        after = compare_campaign(campaign, best.model, band=band,
                                 coherence_floor=options.coherence_floor, weights=weights)
        explained, remaining = _vanished(before, after)
        for c in results[1:]:
            close = c.score - best.score <= options.near_equivalent
            if not close and c.stage == "refit":
                close = _response_difference(data, best.model, c.model) <= options.near_equivalent
            if close:
                near.append(c.label)
        params = "; ".join(p.text() for p in best.parameters)
        fall = nominal.chi2 / max(best.chi2, 1e-300)
        what = (f"chi-square per residual falls from {nominal.chi2_per_point:.3g} to "
                f"{best.chi2_per_point:.3g} ({fall:.3g}x), {options.criterion.upper()} by "
                f"{-best.delta:.4g}")
        excess = max(nominal.chi2 - data.n_residuals, 1e-300)
        share = (nominal.chi2 - best.chi2) / excess
        if best.chi2_per_point <= explained_chi2 or share >= options.most_of_misfit:
            kind = "missing_effects" if len(best.effects) > 1 else "missing_effect"
            text = (f"missing effect{'s' if len(best.effects) > 1 else ''}: {best.label} "
                    f"({params}); {what}.")
            if best.chi2_per_point <= explained_chi2:
                text += " It explains the data within the noise."
            else:
                text += (f" It removes {100 * share:.3g} % of the misfit above the noise, but "
                         f"the chi-square per residual stays at {best.chi2_per_point:.3g} "
                         f"(> {explained_chi2:g}): part of the misfit remains (the effect's "
                         "model may be approximate, or a second effect is present).")
        else:
            kind = "unexplained"
            text = (f"no catalog effect explains this: the best candidate, {best.label} "
                    f"({params}), removes part of the misfit ({what}) but leaves it "
                    f"well above the noise (chi-square per residual {best.chi2_per_point:.3g} > "
                    f"{explained_chi2:g}); see the remaining misfit.")
        if best.stage != "refit":
            notes.append(f"{best.label} was ranked from its screening fit only")
    elif nominal.chi2_per_point <= explained_chi2:
        kind = "no_missing_effect"
        top = f" (best candidate {best.label}: {options.criterion.upper()} {best.delta:+.1f}, chi-square " \
              f"{100 * (nominal.chi2 - best.chi2) / nominal.chi2:.2g} % lower)" if best else ""
        text = (f"no missing effect: the nominal model explains the data (chi-square per residual "
                f"{nominal.chi2_per_point:.3g}) and no candidate improves it significantly{top}.")
        if data_quality:
            text += (" Low coherence in some bands is data quality (ground motion or sensor "
                     "noise), not a model failure.")
    else:
        kind = "unexplained"
        text = (f"no catalog effect explains this: the nominal model misses the data (chi-square "
                f"per residual {nominal.chi2_per_point:.3g}) and no candidate improves it "
                f"significantly; see where it fails.")
    label = best.label if kind in ("missing_effect", "missing_effects") else (
        best.label if (kind == "unexplained" and significant) else None)
    return Diagnosis(campaign.name, (float(band[0]), float(band[1])), options.criterion,
                     data.n_points, data.n_residuals, nominal, results, best if significant else None,
                     Verdict(kind, label, text), near, explained, remaining, data_quality,
                     list(dict.fromkeys(notes)), time.perf_counter() - t0, before, after)
