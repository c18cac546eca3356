"""Find the physical effect a table model is missing, from a measured campaign.

:func:`diagnose` refits the nominal parameters (the paper's unknowns by default, d2
tied to d1 as the paper assumes; the fit set is the user's: ``free``, ``fix``,
``ties``) together with each candidate: every effect of the catalog
(:mod:`avis.physics.effects`), a few variants (a first-order sensor high-pass, a
reaction mass at one actuator), the known-but-uncertain table parameters (the mass,
the lengths L1..L5: :mod:`.parameters`) and pairs of effects where no single one
explains the data. It ranks them by an information criterion that penalises the added
parameters; with the measurement weighting the cost is a chi-square, so

    BIC = chi2 + k ln N,    AIC = chi2 + 2 k

(N real residuals, k parameters the data see). The steps (:mod:`.engine`):

1. *nominal*: the nominal parameters fitted alone (no effect);
2. *screen*: every candidate's effect parameters fitted against the misfit the nominal
   parameters cannot remove (the residual projected off the nominal fit's Jacobian),
   from the most promising of several starts;
3. *refit*: the best candidates fitted again with every nominal parameter free, and
   further ones while none of the refitted may be claimed;
4. *pairs*: when the best single candidate leaves the chi-square per residual above
   ``pair_above``, a second effect is screened on top of it and the best pairs are
   refitted the same way; the single is refitted again from the best pair's values (a
   pair is judged against its first member at its optimum), and each pair's second
   member must pass the pair rule (:mod:`.pair_rule`: standard errors robust to the
   correlated misfit its first member leaves, and a look-elsewhere correction for every
   second member tried).

A candidate is **claimed** only when it is significant -- it lowers the criterion by
at least ``significance`` *and* the chi-square by at least ``min_improvement`` -- and
physical (:mod:`.claims`: refitted, no fitted parameter on a bound other than its off
value, each claim group at least 3 standard errors from off, nothing implausible).
The verdict (:class:`Verdict`) is

* ``missing_effect`` / ``missing_effects`` (a pair; the report says how sure each
  member is: how much the criterion rises without it), or ``parameter_off`` (a table
  parameter the fit held is off: "the mass is 3 % high");
* ``no_missing_effect`` when nothing is claimed and the nominal model explains the data;
* ``unexplained`` when nothing is claimed and the misfit stays, or the claimed effect
  removes only part of it; the text says what was tried and why nothing was claimed.

Near-equivalent alternatives are candidates within ``near_equivalent`` of the claimed
one's score, or whose fitted responses differ from it by less than that chi-square.
Low coherence is data quality (the weighting already discounts those points) and is
reported as such. Amplitude-dependent effects (friction) are fitted with the
random-drive equivalent linearisation at each test's level; only tests repeated at
several levels can tell them from a linear damping.

Example
-------
>>> from avis.diagnosis import diagnose             # doctest: +SKIP
>>> result = diagnose(campaign, fix=["e1", "e2"])   # doctest: +SKIP
>>> print(result.summary())                         # doctest: +SKIP
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np

from ..identification.campaign import Campaign
from ..identification.fit import fit_set
from ..identification.residuals import MeasurementWeights
from ..identification.table1 import IDENTIFIED_PARAMETERS
from ..physics import TableDescription
from ..progress import Progress
from .blas_threads import single_threaded_blas
from .claims import ClaimCheck, check_claim, counted_parameters
from .compare import Comparison, compare_campaign
from .effect_fit import Candidate, CampaignData, FitOutcome, fit_parameters
from .engine import (REFINE_DIRECTIONS, RefitEngine, START_VALUES, StartFamily, candidate_starts,
                     default_candidates, weak_mode, misfit_peaks, plate_mode_starts,
                     start_families)
from .pair_rule import check_second_member
from .parameters import describe as describe_parameter, is_parameter_effect
from .workers import ordered_map, resolve_jobs

__all__ = ["DiagnoseOptions", "FittedParameter", "CandidateResult", "Verdict", "Diagnosis",
           "FitSet", "diagnose", "default_candidates", "candidate_starts", "START_VALUES",
           "RefitEngine", "resolve_fit_set"]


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
    refit_max        ... and at most this many while none of the refitted may be claimed
    pair_leads       first members pairs are searched from (the best claimable single,
                     then the next; else the best significant ones)
    pair_refit_top   pairs refitted with every parameter after screening ...
    pair_refit_max   ... and at most this many while none of the refitted is a finding
    screen_starts    starts fitted per candidate (of the listed starts, the best by one
                     evaluation each)
    probe_nfev       evaluations of the brief fits from a lightly damped resonance's
                     starts at the misfit's peaks (engine.PROBED)
    polish_top       screened candidates (best by the misfit they remove beyond the
                     nominal parameters, the projected chi-square) fitted a few more
                     iterations with every parameter free before the ranking ...
    polish_nfev      ... for this many evaluations
    max_nfev_*       iteration limits of the least-squares fits (scipy's max_nfev: the
                     finite-difference Jacobians are not counted)
    most_of_misfit   a claimed candidate that removes at least this share of the nominal
                     fit's excess chi-square (above one per residual) is named even when
                     the rest stays above the noise (an approximate model of the effect,
                     e.g. friction's linearisation, or a second, smaller effect)
    pair_gain        a pair is the finding only if it removes at least this share of the
                     misfit its best member leaves above the noise
    pair_above       pairs are searched on a first member that leaves more than this
                     chi-square per residual (a second effect is then judged by the
                     pair rule and ``pair_gain``)
    hot_sigma        frequencies where the nominal fit misses some test by more than this
                     many standard deviations join the fit subset (a lightly damped
                     resonance can fall between thinned points) ...
    hot_share        ... at most this share of the thinned subset, the worst first
    """

    criterion: str = "bic"
    significance: float = 10.0
    min_improvement: float = 0.05
    explained_chi2: float = 1.5
    near_equivalent: float = 10.0
    refit_top: int = 3
    refit_max: int = 7
    pair_leads: int = 2
    pair_refit_top: int = 2
    pair_refit_max: int = 5
    screen_starts: int = 3
    probe_nfev: int = 4
    polish_top: int = 6
    polish_nfev: int = 4
    max_nfev_nominal: int = 40
    max_nfev_screen: int = 15
    max_nfev_refit: int = 12
    coherence_floor: float = 0.8
    most_of_misfit: float = 0.9
    pair_gain: float = 0.5
    pair_above: float = 1.15
    hot_sigma: float = 5.0
    hot_share: float = 0.5

    def __post_init__(self) -> None:
        if self.criterion not in ("bic", "aic"):
            raise ValueError(f"criterion must be 'bic' or 'aic', got {self.criterion!r}")


@dataclass(frozen=True)
class FitSet:
    """The nominal parameters a diagnosis fits, the ties ``{tied: source}`` and the
    parameters held at the table's values (``fixed``, SI)."""

    fitted: tuple[str, ...]
    ties: Mapping[str, str]
    fixed: Mapping[str, float]

    def text(self) -> str:
        ties = ", ".join(f"{k} = {v}" for k, v in self.ties.items()) or "none"
        fixed = ", ".join(f"{k} = {v:.4g}" for k, v in self.fixed.items()) or "none"
        return (f"fitted: {', '.join(self.fitted)}; tied: {ties}; held at the table's values: "
                f"{fixed}")

    def to_dict(self) -> dict[str, Any]:
        return {"fitted": list(self.fitted), "ties": dict(self.ties),
                "fixed": {k: float(v) for k, v in self.fixed.items()}}


def resolve_fit_set(table: TableDescription, parameters: Sequence[str] = IDENTIFIED_PARAMETERS,
                    free: Sequence[str] = (), fix: Sequence[str] = (),
                    ties: Mapping[str, str] | None = None) -> FitSet:
    """The :class:`FitSet` of ``table`` (see :func:`avis.identification.fit.fit_set`)."""
    names, tied = fit_set(table, parameters, free=free, fix=fix, ties=ties)
    fixed = {k: v for k, v in table.parameters().items() if k not in names and k not in tied}
    return FitSet(tuple(names), dict(tied), fixed)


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
    the criterion's score and its difference to the nominal fit, and whether it may be
    claimed (``claim``)."""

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
    claim: ClaimCheck | None = None

    @property
    def model(self):
        return None if self.outcome is None else self.outcome.model

    @property
    def is_parameter(self) -> bool:
        """True for a known-but-uncertain table parameter (not a physical effect)."""
        return self.outcome is not None and all(
            is_parameter_effect(e) for e, _ in self.outcome.space.candidate.entries)

    @property
    def effect_entries(self) -> list[tuple[Any, dict[str, Any]]]:
        """``[(effect, {param: value, option: value})]`` for TableModel/effects_to_table."""
        entries = (self.outcome.space.candidate.entries if self.outcome is not None
                   else [(eid, {}) for eid in self.effects])
        out = []
        for (eff, _), eid, opts in zip(entries, self.effects, self.options):
            values = {p.name: p.value for p in self.parameters if p.effect == eid}
            out.append((eff, {**values, **opts}))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "effects": list(self.effects),
                "options": [dict(o) for o in self.options], "stage": self.stage,
                "kind": "parameter" if self.is_parameter else "effect",
                "score": _num(self.score), "delta": _num(self.delta), "chi2": _num(self.chi2),
                "chi2_per_point": _num(self.chi2_per_point), "n_parameters": self.n_parameters,
                "parameters": [{"effect": p.effect, "name": p.name, "unit": p.unit,
                                "value": _num(p.value), "standard_error": _num(p.standard_error)}
                               for p in self.parameters],
                "claim": None if self.claim is None else self.claim.to_dict()}


@dataclass(frozen=True)
class Verdict:
    """``kind``: ``missing_effect``, ``missing_effects``, ``parameter_off``,
    ``no_missing_effect`` or ``unexplained``; ``label`` the candidate claimed (or, when
    unexplained, the best one that removes part of the misfit); ``text`` one paragraph."""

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
    fit_set: FitSet | None = None
    not_claimed: list[tuple[str, list[str]]] = field(default_factory=list)
    pair_support: list[str] = field(default_factory=list)
    within_noise: list[str] = field(default_factory=list)

    def summary(self) -> str:
        """The diagnosis in plain words."""
        n = self.nominal
        lines = [f"Diagnosis of campaign {self.campaign}: {self.n_points} points in "
                 f"{self.band_hz[0]:g}-{self.band_hz[1]:g} Hz, {len(self.ranking)} candidates, "
                 f"criterion {self.criterion.upper()}, {self.elapsed_s:.1f} s.",
                 f"Nominal model refitted ({len(self.fit_set.fitted) if self.fit_set else len(n.nominal_values)} "
                 f"parameters, no effect): chi-square per residual {n.chi2_per_point:.3g} "
                 "(about 1, or below, when the model explains the data within its noise)."]
        if self.fit_set is not None:
            lines.append(f"Fit set: {self.fit_set.text()}.")
        lines += ["", f"Verdict: {self.verdict.text}"]
        if self.pair_support:
            lines += ["How sure each member of the pair is:"] + [f"  - {s}" for s in self.pair_support]
        if self.near_equivalent:
            lines.append("Near-equivalent alternatives (the data cannot tell them apart from "
                         f"the claimed one): {', '.join(self.near_equivalent)}.")
        if self.within_noise:
            lines.append("Other physics that also explains the data within the noise (its "
                         "score is worse, but the tests do not rule it out; a test the two "
                         f"predict differently decides): {'; '.join(self.within_noise)}.")
        if self.not_claimed:
            lines += ["", "Candidates that scored well but were not claimed:"]
            lines += [f"  - {label}: {'; '.join(reasons)}" for label, reasons in self.not_claimed]
        if self.explained:
            lines += ["", "What it explains (misfit regions of the nominal fit that vanish):"]
            lines += [f"  - {r}" for r in self.explained]
        if self.remaining:
            lines += ["", "Misfit that remains:"] + [f"  - {r}" for r in self.remaining[:20]]
            if len(self.remaining) > 20:
                lines.append(f"  ... {len(self.remaining) - 20} more regions")
        if self.data_quality:
            lines += ["", "Data quality (low coherence: not a model failure, the weighting "
                      "discounts these points):"] + [f"  - {d}" for d in self.data_quality]
        lines += ["", f"Ranking (score = {self.criterion.upper()}; delta against the nominal fit, "
                  "negative is better; claim: may the fit be claimed as physical):",
                  f"  {'candidate':<36}{'delta':>12}{'chi2/res':>10}{'k':>4}  {'stage':<9}"
                  f"{'claim':<6} parameters"]
        for c in self.ranking[:14]:
            params = "; ".join(p.text() for p in c.parameters)
            claim = "-" if c.claim is None else ("yes" if c.claim.claimable else "no")
            lines.append(f"  {c.label:<36}{c.delta:>12.1f}{c.chi2_per_point:>10.3g}"
                         f"{c.n_parameters:>4}  {c.stage:<9}{claim:<6} {params}")
        if len(self.ranking) > 14:
            lines.append(f"  ... {len(self.ranking) - 14} more")
        if self.notes:
            lines += ["", "Notes:"] + [f"  - {x}" for x in self.notes]
        return "\n".join(lines)

    def per_test(self) -> list[dict[str, Any]]:
        """Error per test before (nominal fit) and after (the claimed candidate)."""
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
            "fit_set": None if self.fit_set is None else self.fit_set.to_dict(),
            "verdict": {"kind": self.verdict.kind, "label": self.verdict.label,
                        "text": self.verdict.text},
            "best": None if self.best is None else self.best.to_dict(),
            "pair_support": list(self.pair_support),
            "near_equivalent": list(self.near_equivalent),
            "within_noise": list(self.within_noise),
            "not_claimed": [{"label": lbl, "objections": list(r)} for lbl, r in self.not_claimed],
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


# ----------------------------------------------------------------------------- results
def candidate_result(engine: RefitEngine, outcome: FitOutcome,
                     nominal_score: float | None) -> CandidateResult:
    """A :class:`CandidateResult` of a fit (parameters in SI with standard errors)."""
    space = outcome.space
    se = outcome.standard_errors(engine.data.n_residuals)
    params, nominal_values = [], {}
    for k, p in enumerate(space.params):
        value = space.value(k, float(outcome.theta[k]))
        s = se[k] * space.derivative(k, float(outcome.theta[k]))
        if p.kind == "nominal":
            nominal_values[p.name] = value
        else:
            params.append(FittedParameter(space.candidate.entries[p.entry][0].id, p.name,
                                          p.unit, value, float(s)))
    for tied, source in space.ties.items():
        if source in nominal_values:
            nominal_values[tied] = nominal_values[source]
    k = counted_parameters(outcome)
    score = engine.score(outcome.chi2, k)
    cand = space.candidate
    claim = (check_claim(outcome, engine.data.n_residuals, engine.table)
             if cand.entries and outcome.stage == "refit" else None)
    return CandidateResult(cand.label, cand.ids, tuple(dict(o) for _, o in cand.entries),
                           outcome.stage, outcome.chi2, outcome.chi2 / engine.data.n_residuals,
                           k, score,
                           score - (nominal_score if nominal_score is not None else score),
                           params, nominal_values, engine.data.chi2_per_test(outcome.model),
                           outcome, claim)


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


def _support_words(delta: float) -> str:
    """Kass and Raftery's scale for a BIC difference."""
    if delta > 10:
        return "very strong"
    if delta > 6:
        return "strong"
    if delta > 2:
        return "positive"
    return "weak"


# ----------------------------------------------------------------------------- entry point
def diagnose(campaign: Campaign, *, table: TableDescription | None = None,
             effects: Sequence[Any] | None = None, candidates: Sequence[Candidate] | None = None,
             pairs: bool = True, band: tuple[float, float] | None = None,
             criterion: str | None = None, parameters: Sequence[str] = IDENTIFIED_PARAMETERS,
             free: Sequence[str] = (), fix: Sequence[str] = (),
             ties: Mapping[str, str] | None = None, uncertain: bool = True,
             options: DiagnoseOptions = DiagnoseOptions(),
             weights: MeasurementWeights = MeasurementWeights(),
             jobs: int | None = None) -> Diagnosis:
    """Rank candidate missing effects for ``campaign`` (see the module docstring).

    Parameters
    ----------
    campaign : measured tests (coherence and averages give the weights).
    table : the model's table (default ``campaign.table``); its values start the fit.
    effects : effect ids, ``path.py:Class`` specs, Effects or ``(effect, {options})``
        (default: the catalog, with the variants of :func:`default_candidates`).
    candidates : explicit :class:`Candidate` list (overrides ``effects`` and ``uncertain``).
    pairs : also try pairs when no single effect explains the data.
    band : Hz; default the campaign's measured band, else 0.5-100 Hz.
    criterion : ``"bic"`` (default) or ``"aic"``; overrides ``options.criterion``.
    parameters, free, fix, ties : the nominal fit set (:func:`resolve_fit_set`): the
        paper's unknowns with d2 tied to d1 by default; ``free`` adds parameters (a tied
        one is then fitted on its own), ``fix`` holds them at the table's values,
        ``ties={}`` unties d2 (it is then held).
    uncertain : also rank the known-but-uncertain parameters the fit holds (the mass,
        L1..L5) as candidates.
    jobs : worker processes for the independent fits (:mod:`.workers`; default
        ``AVIS_JOBS`` or the cores this process may use). The result does not depend on
        it: the same fits are made and decided on in the same order.
    """
    jobs = resolve_jobs(jobs)
    with single_threaded_blas():
        return _diagnose(campaign, table, effects, candidates, pairs, band, criterion,
                         parameters, free, fix, ties, uncertain, options, weights, jobs)


def _campaign_band(campaign: Campaign, band):
    if band is not None:
        return band
    measured = campaign.extra.get("measurement", {}) if isinstance(campaign.extra, Mapping) else {}
    return tuple(measured.get("band", (0.5, 100.0))) if isinstance(measured, Mapping) else (0.5, 100.0)


def _diagnose(campaign, table, effects, candidates, pairs, band, criterion, parameters, free,
              fix, ties, uncertain, options, weights, jobs) -> Diagnosis:
    t0 = time.perf_counter()
    if criterion is not None:
        options = replace(options, criterion=criterion)
    table = campaign.table if table is None else table
    band = _campaign_band(campaign, band)
    fitset = resolve_fit_set(table, parameters, free=free, fix=fix, ties=ties)
    data = CampaignData(campaign, band, weights)
    engine = RefitEngine(data, table, fitset.fitted, options, ties=fitset.ties)
    notes: list[str] = []

    start = {n: table.parameters()[n] for n in fitset.fitted}
    nominal_fit, projector, peaks = _fit_nominal(engine, start, notes)
    search = _Search(engine, candidate_result(engine, nominal_fit, None), jobs)
    cands = _usable(candidates if candidates is not None else
                    default_candidates(table, effects, fitted=fitset.fitted, uncertain=uncertain),
                    data, notes)
    search.screen(cands, nominal_fit, projector, start, peaks, notes)
    search.refit_best()
    pair_labels = search.pairs(cands, peaks, start) if pairs else []
    ranking = search.ranking()
    finding_label, pair_support = search.finding(notes)
    best = search.results.get(finding_label) if finding_label else None
    not_claimed = _not_claimed(ranking, best, options)

    before = compare_campaign(campaign, nominal_fit.model, band=band,
                              coherence_floor=options.coherence_floor, weights=weights)
    data_quality = [f"test {t}: coherence below {options.coherence_floor:g} in {a:.3g}-{b:.3g} Hz "
                    f"(down to {c:.2f})" for t, a, b, c in before.unreliable]
    after, explained, remaining, near, within = None, [], _regions_text(before), [], []
    if best is not None:
        after = compare_campaign(campaign, best.model, band=band,
                                 coherence_floor=options.coherence_floor, weights=weights)
        explained, remaining = _vanished(before, after)
        near = _near_equivalent(data, ranking, best, options)
        within = _within_noise(ranking, best, near, options)
    tried = (f"{len(cands)} candidates tried ({len(search.results)} refitted with every "
             f"parameter{', and pairs' if pair_labels else ''})")
    verdict = _verdict(search.nominal, best, ranking, not_claimed, tried, bool(data_quality),
                       data.n_residuals, table, options)
    return Diagnosis(campaign.name, (float(band[0]), float(band[1])), options.criterion,
                     data.n_points, data.n_residuals, search.nominal, ranking, best, verdict,
                     near, explained, remaining, data_quality, list(dict.fromkeys(notes)),
                     time.perf_counter() - t0, before, after, fitset, not_claimed, pair_support,
                     within)


# ----------------------------------------------------------------------------- phases
RELAXED_DAMPING = (0.3, 0.1)


def _relaxed_damping(candidate: Candidate, values) -> list[list[dict[str, float]]]:
    """``values`` (one dict per entry of ``candidate``) with every ``dissipative``
    parameter times each of :data:`RELAXED_DAMPING` (kept within its bounds); empty
    when the candidate has no dissipative parameter."""
    out = []
    for share in RELAXED_DAMPING:
        changed, entries = False, []
        for (eff, _), vals in zip(candidate.entries, values):
            entry = dict(vals)
            for spec in eff.parameters:
                if spec.dissipative and entry.get(spec.name, 0.0) > 0.0:
                    lo, hi = spec.bounds
                    entry[spec.name] = min(max(entry[spec.name] * share, lo), hi)
                    changed = True
            entries.append(entry)
        if changed:
            out.append(entries)
    return out


def _reshaped_modes(candidate: Candidate, values, table: TableDescription
                    ) -> list[list[dict[str, float]]]:
    """For a single plate mode: its textbook shapes at its fitted frequency, lightly
    damped (:func:`engine.plate_mode_starts`); empty for any other candidate. A mode that
    took a dissipation's damping fitted alone bent its shape with it (held-out seed 42,
    pair 1: fitted at 55 Hz with a damping ratio of 0.24 and its x-edge node at -0.15,
    for the truth's bending about y at 54 Hz, 0.014 and +0.51), and cutting only its
    damping leaves that shape."""
    if len(candidate.entries) != 1 or candidate.entries[0][0].id != "plate_mode":
        return []
    return [[s] for s in plate_mode_starts(table, frequencies=(values[0]["f_p"],))]


def _nominal_projector(fit: FitOutcome) -> np.ndarray:
    """An orthonormal basis of the nominal fit's (live) Jacobian columns."""
    Jn = fit.jacobian[:, : fit.space.n_nominal]
    return np.linalg.qr(Jn[:, np.linalg.norm(Jn, axis=0) > 0])[0]


def _fit_nominal(engine: RefitEngine, start: Mapping[str, float],
                 notes: list[str]) -> tuple[FitOutcome, np.ndarray, list[float]]:
    """Phase 1: the nominal parameters alone. Where the nominal model misses most, those
    points join the fit subset (and the fit continues on it); the misfit's peaks start
    the candidates' resonances. Returns the fit, its projector and the peaks."""
    data, options = engine.data, engine.options
    fit = engine.fit_nominal(start)
    notes += [f"nominal fit: {n}" for n in fit.notes]
    misfit = data.misfit_by_frequency(fit.model)
    subset = {float(f) for t, idx in zip(data.tests, data.fit_index)
              for f in np.round(t.frequency_hz[idx], 9)}
    hot = sorted(((m, f) for f, (m, _, _) in misfit.items()
                  if m > options.hot_sigma and f not in subset), reverse=True)
    hot = [f for _, f in hot[: int(options.hot_share * len(subset))]]
    if hot and data.augment(hot):
        fit = engine.fit_nominal(start, theta0=fit.theta,
                                 max_nfev=max(3, options.max_nfev_nominal // 4))
    return fit, _nominal_projector(fit), misfit_peaks(misfit, len(data.tests))


def _usable(cands: Sequence[Candidate], data: CampaignData, notes: list[str]) -> list[Candidate]:
    """The candidates the campaign can test: amplitude-dependent ones need tests at two
    drive levels or more (else they cannot be told from a linear damping)."""
    cands = list(cands)
    dropped = [c.label for c in cands if c.amplitude_dependent]
    if not dropped or (data.has_levels and data.n_levels >= 2):
        return cands
    if not data.has_levels:
        notes.append(f"{', '.join(dropped)} not tried: the tests carry no drive level")
    else:
        notes.append(f"every test was driven at one level: {', '.join(dropped)} (amplitude "
                     "dependent) cannot be told from a linear damping, so it was not tried; "
                     "repeat some tests at another drive level")
    return [c for c in cands if not c.amplitude_dependent]


#: Effects a model may carry twice (a second elastic mode of the plate).
REPEATABLE = frozenset({"plate_mode"})

#: Second members of one physics, a lag in the drive path growing with frequency (a pure
#: delay; a first-order lag on every coil, or one per coil): when a pair with one of them
#: is refitted, the pairs with the others are too. Screened beside a first member held
#: at its single fit, which bent to mimic part of the lag, they misjudge each other:
#: held-out seed 48, pair 0 (a 4.8 kg frame beside a lag per coil at 181-217 Hz): beside
#: the frame, the delay screened at 149 per residual and refitted to 11.3 and was named;
#: the lag on every coil screened at 229 and refits to 4.40; the lag per coil screened
#: at 214, seventh, and refits to 1.07.
DRIVE_LAGS = frozenset({"time_delay", "actuator_lag"})


def _screen_cost(candidate: Candidate, engine: RefitEngine, peaks) -> float:
    """A rough cost of screening ``candidate`` (its starts; a refined effect's are moved
    some two hundred evaluations each; friction's solve a linearisation per
    evaluation), to start the dearest first on the workers."""
    starts = sum(len(f) for f in start_families(candidate, engine.table, peaks=peaks))
    refined = any(REFINE_DIRECTIONS.get(e.id) for e, _ in candidate.entries)
    return starts * (50.0 if refined else 1.0) * (20.0 if candidate.amplitude_dependent else 1.0)


class _Search:
    """The candidates of one diagnosis through its phases: ``final`` holds each label's
    latest fit, ``results`` the refitted ones as :class:`CandidateResult`."""

    def __init__(self, engine: RefitEngine, nominal: CandidateResult, jobs: int = 1):
        self.engine, self.options, self.nominal, self.jobs = engine, engine.options, nominal, jobs
        # refits made ahead on idle workers: label -> (the fit refitted, its refit)
        self.ahead: dict[str, tuple[FitOutcome, tuple]] = {}
        self.final: dict[str, FitOutcome] = {}
        self.results: dict[str, CandidateResult] = {}
        self.by_label: dict[str, Candidate] = {}
        self.tried_pairs: set[frozenset[str]] = set()
        self.pair_findings: set[str] = set()  # refitted pairs that explains_more

    def score(self, out: FitOutcome) -> float:
        return self.engine.score(out.chi2, counted_parameters(out))

    def ranked(self, pool: Mapping[str, FitOutcome] | None = None) -> list[str]:
        pool = self.final if pool is None else pool
        return sorted(pool, key=lambda k: self.score(pool[k]))

    def significant(self, out: FitOutcome) -> bool:
        """Lowers the criterion by ``significance`` and the chi-square by ``min_improvement``."""
        o = self.options
        return (self.score(out) - self.nominal.score <= -o.significance
                and self.nominal.chi2 - out.chi2 >= o.min_improvement * self.nominal.chi2)

    def claimable(self, label: str) -> bool:
        r = self.results.get(label)
        return (r is not None and self.significant(self.final[label]) and r.claim is not None
                and r.claim.claimable)

    def explains_more(self, pair: str, first: str) -> bool:
        """The refitted ``pair`` may be claimed and removes at least ``pair_gain`` of the
        misfit its ``first`` member leaves above the noise (what a pair must do to be
        the finding)."""
        if not self.claimable(pair):
            return False
        single = self.final[first].chi2
        excess = max(single - self.engine.data.n_residuals, 1e-300)
        return single - self.final[pair].chi2 >= self.options.pair_gain * excess

    def best_claimable(self, labels) -> str | None:
        return next((lbl for lbl in sorted(labels, key=lambda k: self.score(self.final[k]))
                     if self.claimable(lbl)), None)

    def map(self, fn, items, what: str = "", cost=None) -> list:
        """``[fn(item) for item in items]`` on the workers (:func:`.workers.ordered_map`),
        with progress on stderr under ``what`` when it takes a while."""
        progress = Progress(len(items), f"diagnose: {what}", unit="fits") if what else None
        try:
            return ordered_map(fn, items, self.jobs, cost=cost,
                               done=progress.update if progress else None)
        finally:
            if progress is not None:
                progress.close()

    def refit(self, label: str, ahead: Sequence[tuple[str, FitOutcome]] = ()) -> CandidateResult:
        """``label``'s fit refitted with every parameter free. ``ahead``: the (label, fit)
        refits that may be asked for next, made beside it on idle workers; one is used
        only if it is asked for with the very fit it was made from."""
        made = self.ahead.pop(label, None)
        if made is None or made[0] is not self.final[label]:
            batch = [(label, self.final[label])] + [
                (lbl, fit) for lbl, fit in ahead
                if lbl != label and lbl not in self.results][: self.jobs - 1]
            for (lbl, fit), out in zip(batch, self.map(self._attempt_refit,
                                                       [fit for _, fit in batch])):
                self.ahead[lbl] = (fit, out)
            made = self.ahead.pop(label)
        refitted, error = made[1]
        if error is not None:  # raised only for a refit asked for, not one made ahead
            raise error
        self.final[label] = refitted
        self.results[label] = candidate_result(self.engine, self.final[label], self.nominal.score)
        return self.results[label]

    def _attempt_refit(self, fit: FitOutcome) -> tuple[FitOutcome | None, Exception | None]:
        try:
            return self.engine.refit(fit), None
        except Exception as exc:  # noqa: BLE001 - raised by refit() if this one is asked for
            return None, exc

    def screen(self, cands, nominal_fit: FitOutcome, projector, start, peaks, notes) -> None:
        """Phase 2: every candidate's effect parameters against the projected misfit; the
        most promising by what they explain beyond the nominal parameters (the projected
        chi-square) get a few free iterations (engine.polish)."""
        engine = self.engine
        screened: dict[str, FitOutcome] = {}
        outs = self.map(lambda cand: engine.screen(
            cand, nominal_fit, projector, nominal_fit.n_parameters, table_values=start,
            peaks=peaks), cands, "screening", cost=lambda cand: _screen_cost(cand, engine, peaks))
        for cand, out in zip(cands, outs):
            self.by_label[cand.label] = cand
            if out is not None:
                screened[cand.label] = out
            else:
                notes.append(f"{cand.label}: every fit failed")
        scale = engine.data.n_residuals / engine.data.n_fit_residuals
        by_projection = sorted(screened, key=lambda k: engine.score(
            scale * screened[k].fit_cost, counted_parameters(screened[k])))
        top = by_projection[: self.options.polish_top]
        for label, out in zip(top, self.map(engine.polish, [screened[k] for k in top])):
            screened[label] = out
        self.final = dict(screened)

    def refit_best(self) -> None:
        """Phase 3: the ``refit_top`` best refitted with every parameter free, and further
        ones (up to ``refit_max``) while none of the refitted may be claimed and the next
        is significant."""
        o = self.options
        screened = dict(self.final)
        order = self.ranked(screened)
        for n, label in enumerate(order):
            if n >= o.refit_max:
                break
            if n >= o.refit_top and (any(self.claimable(lbl) for lbl in self.results)
                                     or not self.significant(screened[label])):
                break
            self.refit(label, ahead=[(lbl, screened[lbl]) for lbl in order[n + 1: o.refit_max]])

    def pairs(self, cands, peaks, table_values: Mapping[str, float]) -> list[str]:
        """Phase 4: pairs from up to ``pair_leads`` first members (:meth:`pair_lead`), each
        by :meth:`pairs_on`. A second first member because the best single can be the
        wrong variant of the right physics (held-out seed 12: a reaction mass on every
        actuator, claimable when the pairs began, where the truth had one on A8 beside a
        sensor high-pass; the pair of the high-pass and the A8 mass was never tried)."""
        labels: list[str] = []
        used: set[str] = set()
        for _ in range(self.options.pair_leads):
            lead = self.pair_lead(used)
            if lead is None:
                break
            used.add(lead)
            labels += [lbl for lbl in self.pairs_on(lead, cands, peaks, table_values)
                       if lbl not in labels]
        return labels

    def pair_lead(self, used: set[str]) -> str | None:
        """The best refitted single not in ``used`` that may be claimed, else the best
        significant one; None when there is none or it leaves the chi-square at or below
        ``pair_above`` (nothing left for a second effect)."""
        singles = [lbl for lbl in self.ranked() if lbl in self.results and " + " not in lbl
                   and lbl not in used]
        lead = self.best_claimable(singles) or next(
            (lbl for lbl in singles if self.significant(self.final[lbl])), None)
        if (lead is None or self.final[lead].jacobian is None
                or self.final[lead].chi2 / self.engine.data.n_residuals <= self.options.pair_above):
            return None
        return lead

    def pairs_on(self, lead: str, cands, peaks, table_values: Mapping[str, float]) -> list[str]:
        """A second effect on top of ``lead`` (forward selection: each candidate fitted
        against the misfit the lead's refit leaves); the best ``pair_refit_top`` pairs are
        refitted, and further ones (up to ``pair_refit_max``) while none of the refitted
        would be the finding (:meth:`explains_more`; once a pair of another first member
        is, while none may be claimed) and the next screens significantly better than
        the first member alone; each refitted pair's second member is also refitted alone."""
        engine, o = self.engine, self.options
        lead_fit, lead_cand = self.final[lead], self.by_label[lead]
        Jl = lead_fit.jacobian
        projector, _ = np.linalg.qr(Jl[:, np.linalg.norm(Jl, axis=0) > 0])
        pair_out = {}
        todo = []
        for cand in cands:
            repeated = set(cand.ids) & set(lead_cand.ids)
            # a second plate mode is physics (any plate has many); two variants of
            # another effect are not; a pair tried from its other member is not tried again
            if (repeated and not repeated <= REPEATABLE) or all(
                    is_parameter_effect(e) for e, _ in cand.entries) or (
                    frozenset((lead, cand.label)) in self.tried_pairs):
                continue
            self.tried_pairs.add(frozenset((lead, cand.label)))
            todo.append(cand)
        outs = self.map(lambda cand: self._screen_pair(lead_fit, lead_cand, projector, cand,
                                                       peaks, table_values),
                        todo, f"pairs on {lead}",
                        cost=lambda cand: _screen_cost(cand, engine, peaks))
        for cand, out in zip(todo, outs):
            if out is not None:
                combo = lead_cand.combined(cand)
                pair_out[combo.label] = out
                self.by_label[combo.label] = combo
        labels: list[str] = []

        def second_kind(label: str) -> str:
            return self.by_label[label].entries[-1][0].id

        def alone(label: str) -> list[tuple[str, FitOutcome]]:
            second = label.split(" + ", 1)[1]
            return ([(second, self.final[second])]
                    if second in self.final and second not in self.results else [])

        def refit_pair(label: str, then: Sequence[str] = ()) -> None:
            """``then``: the pairs that may be refitted next (made ahead on idle workers)."""
            labels.append(label)
            self.final[label] = pair_out[label]
            nexts = [item for lbl in then for item in [(lbl, pair_out[lbl])] + alone(lbl)]
            self.refit(label, ahead=alone(label) + nexts)
            self.judge_second(label, len(lead_cand.entries), len(pair_out))
            if self.explains_more(label, lead):
                self.pair_findings.add(label)
            for second, _ in alone(label):
                self.refit(second, ahead=nexts)  # alone, it says how much the first one adds

        # a refit with an amplitude-dependent member solves a linearisation per test and
        # level at every evaluation: friction's pairs stop at the best pair_refit_top
        most = o.pair_refit_top if lead_cand.amplitude_dependent else o.pair_refit_max
        order = self.ranked(pair_out)
        for n, label in enumerate(order):
            # a claimable pair that removes too little of what the first member leaves
            # is no finding, and does not end the refits (held-out seed 30, pair 1: a
            # high-pass with a lag per coil beside it, claimable at 106 per residual from
            # the high-pass's 140, stopped them; the high-pass with the base frame of the
            # truth, screened sixth at 131, refits to 1.09), unless a pair from another
            # first member is a finding already
            if len(labels) >= most or (
                    len(labels) >= o.pair_refit_top
                    and (any(self.claimable(lbl) if self.pair_findings else
                             self.explains_more(lbl, lead) for lbl in labels)
                         or not self.score(pair_out[label]) <= self.score(lead_fit) - o.significance)):
                break
            # beyond the best pair_refit_top, one pair per kind of second member: where a
            # reaction mass on one actuator beside the first effect was refused, the same
            # on another actuator says nothing new (held-out seed 9: five reaction masses
            # beside mount damping refused, the back-EMF of the truth never refitted)
            if len(labels) >= o.pair_refit_top and second_kind(label) in map(second_kind, labels):
                continue
            refit_pair(label, then=order[n + 1:])
        # a second mode of one kind is always refitted: its screening (the first mode
        # moving too) ends short, and a single mode fitted to two may be neither; and
        # beside a refitted drive lag, the other forms of it (DRIVE_LAGS)
        lags = any(second_kind(lbl) in DRIVE_LAGS for lbl in labels)
        forced = [lbl for lbl in pair_out
                  if lbl not in labels and (second_kind(lbl) in lead_cand.ids or (
                      lags and second_kind(lbl) in DRIVE_LAGS))]
        for n, label in enumerate(forced):
            refit_pair(label, then=forced[n + 1:])
        if labels:
            self.reconverge(lead, min(labels, key=lambda k: self.score(self.final[k])))
        for label, out in pair_out.items():
            self.final.setdefault(label, out)
        return labels

    def _screen_pair(self, lead_fit: FitOutcome, lead_cand: Candidate, projector: np.ndarray,
                     cand: Candidate, peaks, table_values: Mapping[str, float]) -> FitOutcome | None:
        """The screening of ``cand`` as a second member beside ``lead_cand`` (its refit
        ``lead_fit``; ``projector``: an orthonormal basis of that refit's Jacobian):
        :meth:`pairs_on`'s one independent fit per second member (on a worker)."""
        engine = self.engine
        lead_values = lead_fit.space.split(lead_fit.theta)[1]
        repeated = set(cand.ids) & set(lead_cand.ids)
        combo = lead_cand.combined(cand)
        grouped = start_families(cand, engine.table, peaks=peaks, modes=False)
        listed = grouped[0]  # the candidate's own starts (candidate_starts)
        if repeated:
            # A second mode of one kind is screened with the first one free too, and
            # from a weak second mode (the pair starts where the single ended): a single
            # mode fitted to two (two modes above the band seen by their static
            # compliance, a rank-two term) sits at a frequency and shape neither has,
            # and a second mode added to it with the first held fits nothing (held-out
            # seed 9: one mode at 515 Hz for the truth's 198 and 231 Hz; the pair
            # screened at 1449 per residual against the single's 3.6). The misfit is
            # projected off the nominal parameters only: off the first mode's own
            # columns too, the first mode could wander along them freely.
            listed = [[weak_mode(s[0])] for s in listed] + listed
            starts = [list(lead_values) + [s[0]] for s in listed]
            n_lead = sum(p.kind == "effect" for p in lead_fit.space.params)
            out = engine.screen(combo, lead_fit, _nominal_projector(lead_fit),
                                lead_fit.n_parameters - n_lead, starts=starts)
        else:
            families = [StartFamily([list(lead_values) + [s[0]] for s in family],
                                    family.moved) for family in grouped]
            out = engine.screen(combo, lead_fit, projector, lead_fit.n_parameters,
                                families=families, free_from_entry=len(lead_cand.entries))
            relaxed = _relaxed_damping(lead_cand, lead_values)
            if relaxed and cand.entries[-1][0].adds_damping and not combo.amplitude_dependent:
                # A dissipation beside a first member that has a damping of its own:
                # fitted alone, the first took the second's damping (held-out seed 31:
                # a plate mode's damping ratio 0.30 where the truth's is 0.045, beside
                # mount dashpots; held there the dashpots fit nothing, the pair from
                # the truth's values refits to 1.10 per residual). The pair is
                # screened once more with the first member's damping cut and both
                # members free, the misfit projected off the nominal parameters only.
                # (Seed 33's reaction masses, fitted alone at 40 Hz without a contact
                # damper for the truth's 45 Hz with one, are not reached so: the pair
                # still screens at 604; from the first member's own starts, 3339.)
                # A plate mode first also restarts from its textbook shapes at its
                # frequency (_reshaped_modes), a family of its own beside the cut
                # one, and both start from the table's own values too (held-out seed
                # 42, pair 1: a mode and dashpots screened from the single's nominal
                # values only, cut or reshaped, at 236 per residual for the single's
                # 80.8; reshaped from the table's, 14.3, refitted 5.58).
                n_lead = sum(p.kind == "effect" for p in lead_fit.space.params)
                again = engine.screen(
                    combo, lead_fit, _nominal_projector(lead_fit),
                    lead_fit.n_parameters - n_lead, table_values=table_values,
                    families=[[r + [s[0]] for r in group for s in listed] for group in
                              (relaxed, _reshaped_modes(lead_cand, lead_values, engine.table))])
                if again is not None and (out is None or again.chi2 < out.chi2):
                    out = again
        return out

    def reconverge(self, lead: str, pair_label: str) -> None:
        """The first member refitted alone from the pair's values of its parameters (the
        second removed), kept when it fits better than its own refit. A pair is judged
        against its first member (``pair_gain``, the support of each member), and a
        nested comparison must compare optima: the single's refit starts from its
        screening point and can stop short where the pair's, starting from the single's
        end point, goes on (held-out seed 8: a reaction mass alone at chi-square per
        residual 1021, with a back-EMF of 0.016 V s/m beside it at 1.10, the back-EMF
        taking the credit for the reaction mass's further convergence)."""
        pair, single = self.final[pair_label], self.final[lead]
        nominal, effects = pair.space.split(pair.theta)
        space = single.space
        theta0 = space.start(nominal, effects[: len(space.candidate.entries)])
        try:
            out = fit_parameters(self.engine.data, space, theta0,
                                 max_nfev=self.options.max_nfev_refit)
        except (ValueError, np.linalg.LinAlgError):
            return
        if out.chi2 < single.chi2:
            self.final[lead] = out
            self.results[lead] = candidate_result(self.engine, out, self.nominal.score)

    def judge_second(self, label: str, entry: int, tried: int) -> None:
        """The second member of a refitted pair judged against the misfit its first
        member leaves (:mod:`.pair_rule`: standard errors robust to that misfit's
        correlation along frequency, and the look-elsewhere correction for the
        ``tried`` second members); its objections join the pair's claim check."""
        r, out = self.results[label], self.final[label]
        if r.claim is None or out.jacobian is None:
            return
        data = self.engine.data
        check = check_second_member(out, data.residuals(out.model, subset=True),
                                    data.fit_rows_per_test, data.n_residuals, tried, entry=entry)
        known = len(r.claim.evidence_entries) == len(r.claim.evidence)
        r.claim = ClaimCheck(r.claim.objections + check.objections,
                             r.claim.evidence + check.evidence, r.claim.significance,
                             r.claim.evidence_entries + (entry,) * len(check.evidence)
                             if known else ())

    def ranking(self) -> list[CandidateResult]:
        return [self.results.get(k) or candidate_result(self.engine, self.final[k],
                                                        self.nominal.score)
                for k in self.ranked()]

    def finding(self, notes: list[str]) -> tuple[str | None, list[str]]:
        """Phase 5: the best significant candidate that may be claimed; a pair only when
        it removes ``pair_gain`` of the misfit its first member leaves. Returns its label
        and, for a pair, how sure each member is."""
        o = self.options
        label = self.best_claimable(self.results)
        if label is None or " + " not in label:
            return label, []
        pair = self.results[label]
        first, second = label.split(" + ", 1)
        if first in self.results and not self.explains_more(label, first):
            notes.append(f"{label} scores best but removes less than "
                         f"{100 * o.pair_gain:g} % of the misfit {first} leaves: the "
                         "second effect would only be fitting the first one's model error")
            return self.best_claimable([k for k in self.results if " + " not in k]), []
        support = []
        lead, both = self.by_label.get(first), self.by_label.get(label)
        n_first = len(lead.entries) if lead is not None else 1
        n_all = len(both.entries) if both is not None else n_first + 1
        for span, (member, other) in zip((range(n_first), range(n_first, n_all)),
                                         ((first, second), (second, first))):
            alone = self.results.get(other)
            lines = pair.claim.evidence_of(span) or tuple(
                e for e in pair.claim.evidence if e.startswith(member.split("[")[0] + ":"))
            mine = "; ".join(lines)
            if alone is not None:
                d = alone.score - pair.score
                support.append(f"{member}: without it the {o.criterion.upper()} rises by "
                               f"{d:.4g} ({_support_words(d)} evidence); {mine}")
            else:
                support.append(f"{member}: {mine}")
        return label, support


def _not_claimed(ranking, best, options, most: int = 6) -> list[tuple[str, list[str]]]:
    """Candidates that scored better than the finding (or than nothing, significantly)
    but were not claimed, with the objections."""
    out: list[tuple[str, list[str]]] = []
    for r in ranking:
        if (best is not None and r.score >= best.score) or r.delta > -options.significance:
            break
        if r.claim is not None and not r.claim.claimable:
            out.append((r.label, list(r.claim.objections)))
        elif r.claim is None:
            out.append((r.label, ["ranked from its screening fit only"]))
        if len(out) >= most:
            break
    return out


def _near_equivalent(data, ranking, best, options) -> list[str]:
    """Labels within ``near_equivalent`` of the finding's score, or whose refitted
    responses differ from it by less than that chi-square."""
    near = []
    for c in ranking:
        if c.label == best.label:
            continue
        close = abs(c.score - best.score) <= options.near_equivalent
        if not close and c.stage == "refit" and c.model is not None:
            close = _response_difference(data, best.model, c.model) <= options.near_equivalent
        if close:
            near.append(c.label)
    return near


def _within_noise(ranking, best, near, options) -> list[str]:
    """Refitted, claimable candidates of other physics (no effect in common with the
    finding) that also explain the data within the noise (``explained_chi2``), with
    their chi-square and score: the criterion prefers the finding, but where two models
    both fit within the noise the weights' accuracy decides, not the physics (held-out
    seed 11, single effects only: a sensor high-pass at 1.19 per residual, 15 worse in
    BIC than the inertial reaction masses named at 1.18; see docs/diagnosis.md, Limits)."""
    mine = set(best.effects)
    out = []
    for c in ranking:
        if (c.label == best.label or c.label in near or c.stage != "refit"
                or c.claim is None or not c.claim.claimable or set(c.effects) & mine
                or c.chi2_per_point > options.explained_chi2):
            continue
        out.append(f"{c.label} (chi-square per residual {c.chi2_per_point:.3g}, "
                   f"{options.criterion.upper()} {c.score - best.score:+.3g})")
    return out


# ----------------------------------------------------------------------------- the verdict
def _verdict(nominal, best, ranking, not_claimed, tried, low_coherence, n_residuals, table,
             options) -> Verdict:
    why = "; ".join(f"{lbl}: {r[0]}" + (f" (and {len(r) - 1} more)" if len(r) > 1 else "")
                    for lbl, r in not_claimed[:3])
    if best is not None:
        return _claimed_verdict(nominal, best, why, tried, n_residuals, table, options)
    if nominal.chi2_per_point <= options.explained_chi2:
        return Verdict("no_missing_effect", None,
                       _no_missing_text(nominal, ranking, tried, low_coherence, options))
    text = (f"no catalog effect explains this: the nominal model misses the data (chi-square "
            f"per residual {nominal.chi2_per_point:.3g}); {tried}, none claimed"
            + (f": {why}." if why else ": none improves it significantly.")
            + " See where it fails.")
    return Verdict("unexplained", None, text)


def _claimed_verdict(nominal, best, why, tried, n_residuals, table, options) -> Verdict:
    """A claimed candidate: the missing effect(s) or a table parameter that is off when it
    explains the data (or most of the misfit), else "unexplained" with it as the best."""
    crit = options.criterion.upper()
    params = "; ".join(p.text() for p in best.parameters)
    fall = nominal.chi2 / max(best.chi2, 1e-300)
    what = (f"chi-square per residual falls from {nominal.chi2_per_point:.3g} to "
            f"{best.chi2_per_point:.3g} ({fall:.3g}x), {crit} by {-best.delta:.4g}")
    share = (nominal.chi2 - best.chi2) / max(nominal.chi2 - n_residuals, 1e-300)
    explained = best.chi2_per_point <= options.explained_chi2
    if not explained and share < options.most_of_misfit:
        text = (f"no catalog effect explains this: the best candidate that may be claimed, "
                f"{best.label} ({params}), removes part of the misfit ({what}) but leaves it "
                f"well above the noise (chi-square per residual {best.chi2_per_point:.3g} > "
                f"{options.explained_chi2:g}); {tried}; see the remaining misfit.")
        if why:
            text += f" Better-scoring candidates not claimed: {why}."
        return Verdict("unexplained", best.label, text)
    if best.is_parameter:
        kind = "parameter_off"
        words = "; ".join(describe_parameter(e, v, table) for e, v in best.effect_entries)
        text = (f"a table parameter the fit held is off: {words} ({params}); {what}. "
                f"Not a physical effect: correct the table.")
    else:
        many = len(best.effects) > 1
        kind = "missing_effects" if many else "missing_effect"
        sure = "; ".join(best.claim.evidence) if best.claim else ""
        text = f"missing effect{'s' if many else ''}: {best.label} ({params}); {what}; {sure}."
    if explained:
        text += " It explains the data within the noise."
    else:
        text += (f" It removes {100 * share:.3g} % of the misfit above the noise, but the "
                 f"chi-square per residual stays at {best.chi2_per_point:.3g} "
                 f"(> {options.explained_chi2:g}): part of the misfit remains (the effect's "
                 "model may be approximate, or a second effect is present).")
    return Verdict(kind, best.label, text)


def _no_missing_text(nominal, ranking, tried, low_coherence, options) -> str:
    text = (f"no missing effect: the nominal model explains the data (chi-square per residual "
            f"{nominal.chi2_per_point:.3g}); {tried}, none claimed")
    top = ranking[0] if ranking else None
    if top is not None:
        objections = (f"; not claimed: {'; '.join(top.claim.objections)}"
                      if top.claim is not None and not top.claim.claimable
                      and top.delta <= -options.significance else "")
        text += (f" (best {top.label}: {options.criterion.upper()} {top.delta:+.1f}, chi-square "
                 f"{100 * (nominal.chi2 - top.chi2) / nominal.chi2:.2g} % lower{objections})")
    text += "."
    if low_coherence:
        text += (" Low coherence in some bands is data quality (ground motion or sensor "
                 "noise), not a model failure.")
    return text
