"""Add effects to a model, refit, and watch the error fall (``avis diagnose --add``).

:func:`add_effects` refits the nominal parameters with the effects added one after the
other (each addition refits everything: the effects so far and the nominal parameters)
and keeps the error after each step: the error history. :class:`Refit` holds the
comparisons before and after (per-test error, overlays, residual maps), and writes the
updated table description (fitted nominal values and ``[[effect]]`` entries) and the
plant FMU rebuilt from it.

>>> refit = add_effects(campaign, ["reaction_mass"])                  # doctest: +SKIP
>>> model = TableModel(table).with_effect("time_delay", tau=1e-3)       # doctest: +SKIP
>>> refit = add_effects(campaign, model=model)   # the model's effects, its values as starts  # doctest: +SKIP
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..identification.campaign import Campaign
from ..identification.residuals import MeasurementWeights
from ..identification.table1 import IDENTIFIED_PARAMETERS
from ..physics import TableDescription, save_table
from ..physics.effects import effects_to_table, resolve_effect
from .blas_threads import single_threaded_blas
from .compare import Comparison, compare_campaign
from .diagnose import CandidateResult, DiagnoseOptions, FitSet, candidate_result, resolve_fit_set
from .effect_fit import CampaignData, Candidate
from .engine import RefitEngine, candidate_starts
from .parameters import LengthError, MassChange, table_with_parameter_effects

__all__ = ["Refit", "RefitStep", "add_effects", "parse_effect_spec"]


def parse_effect_spec(spec: Any) -> tuple[Any, dict[str, Any]]:
    """``"misalignment[target=external]"`` -> ("misalignment", {"target": "external"});
    ``"path/file.py:Class"``, an id, an Effect or ``(effect, {options or start values})``
    pass through."""
    if isinstance(spec, (tuple, list)):
        return spec[0], dict(spec[1] or {})
    if isinstance(spec, str):
        m = re.fullmatch(r"\s*([^\[\]]+?)\s*\[(.*)\]\s*", spec)
        if m:
            opts = {}
            for part in m.group(2).split(","):
                if part.strip():
                    k, _, v = part.partition("=")
                    opts[k.strip()] = v.strip()
            return m.group(1), opts
    return spec, {}


@dataclass
class RefitStep:
    """The fit after one more effect: its label and the result (chi-square, parameters)."""
    label: str
    result: CandidateResult


@dataclass
class Refit:
    """Error before and after adding effects, and the updated table."""
    campaign: Campaign
    band_hz: tuple[float, float]
    nominal: CandidateResult
    steps: list[RefitStep]
    before: Comparison
    after: Comparison
    table: TableDescription
    notes: list[str] = field(default_factory=list)
    fit_set: FitSet | None = None

    @property
    def final(self) -> CandidateResult:
        return self.steps[-1].result if self.steps else self.nominal

    def history(self) -> list[dict[str, Any]]:
        """Chi-square per residual after each addition (first row: the nominal fit)."""
        rows = [{"model": "nominal (refitted)", "chi2_per_point": self.nominal.chi2_per_point,
                 "score": self.nominal.score}]
        rows += [{"model": s.label, "chi2_per_point": s.result.chi2_per_point,
                  "score": s.result.score} for s in self.steps]
        return rows

    def per_test(self) -> list[dict[str, Any]]:
        after = {t["test"]: t for t in self.after.per_test()}
        return [{"test": t["test"], "nrmse_db_before": t["nrmse_db"],
                 "nrmse_db_after": after[t["test"]]["nrmse_db"],
                 "chi2_before": t["chi2_per_point"], "chi2_after": after[t["test"]]["chi2_per_point"]}
                for t in self.before.per_test()]

    @property
    def error_fall(self) -> float:
        """Chi-square of the nominal fit over the chi-square with every effect."""
        return self.nominal.chi2 / max(self.final.chi2, 1e-300)

    def summary(self) -> str:
        lines = [f"Refit of campaign {self.campaign.name} with "
                 f"{', '.join(s.label.split(' + ')[-1] for s in self.steps) or 'no effect'}:"]
        for row in self.history():
            lines.append(f"  {row['model']:<45} chi-square per residual {row['chi2_per_point']:.4g}")
        lines.append(f"The error falls {self.error_fall:.3g}x.")
        if self.fit_set is not None:
            lines.append(f"Fit set: {self.fit_set.text()}.")
        for p in self.final.parameters:
            lines.append(f"  {p.effect}.{p.text()}")
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        return {"campaign": self.campaign.name, "band_hz": list(self.band_hz),
                "history": [{k: (float(v) if isinstance(v, (float, np.floating)) else v)
                             for k, v in row.items()} for row in self.history()],
                "error_fall": float(self.error_fall), "final": self.final.to_dict(),
                "fit_set": None if self.fit_set is None else self.fit_set.to_dict(),
                "per_test": self.per_test(), "notes": list(self.notes)}

    def write_table(self, path: str | Path) -> Path:

        return save_table(self.table, path)

#: ``add_effects`` names for the known-but-uncertain parameters (see :mod:`.parameters`)
PARAMETER_EFFECTS = {"mass_change": MassChange, "length_error": LengthError}


def add_effects(campaign: Campaign, effects: Sequence[Any] = (), *, model=None,
                table: TableDescription | None = None, band: tuple[float, float] | None = None,
                parameters: Sequence[str] = IDENTIFIED_PARAMETERS,
                free: Sequence[str] = (), fix: Sequence[str] = (),
                ties: Mapping[str, str] | None = None,
                options: DiagnoseOptions = DiagnoseOptions(max_nfev_refit=25),
                weights: MeasurementWeights = MeasurementWeights()) -> Refit:
    """Refit ``campaign`` with ``effects`` added one by one (ids, ``"id[option=value]"``,
    ``path.py:Class`` specs or ``(id, {options})``; also ``mass_change`` and
    ``length_error[target=L3]``, the table parameters of :mod:`.parameters`), or with
    the effects of ``model`` (an :class:`~avis.physics.TableModel`, e.g. from
    ``TableModel.with_effect``, whose values start the fit). ``parameters``, ``free``,
    ``fix`` and ``ties`` are the nominal fit set as in :func:`.diagnose.diagnose`.
    Returns a :class:`Refit`."""
    with single_threaded_blas():
        return _add_effects(campaign, effects, model, table, band, parameters, free, fix, ties,
                            options, weights)


def _resolve(effect):
    if isinstance(effect, str) and effect in PARAMETER_EFFECTS:
        return PARAMETER_EFFECTS[effect]()
    return resolve_effect(effect)


def _add_effects(campaign, effects, model, table, band, parameters, free, fix, ties, options,
                 weights) -> Refit:
    starts_given: list[dict[str, float]] = []
    specs: list[tuple[Any, dict[str, Any]]] = []
    if model is not None:
        table = model.table if table is None else table
        for eff, values in getattr(model, "effects", ()):
            opts = {o.name: values[o.name] for o in eff.options if o.name in values}
            specs.append((eff, opts))
            starts_given.append({p.name: values[p.name] for p in eff.parameters
                                 if p.fitted and not eff.is_off(values)})
    for spec in effects:
        eff, extra = parse_effect_spec(spec)
        eff = _resolve(eff)
        opts = {k: v for k, v in extra.items() if isinstance(v, str)}
        specs.append((eff, opts))
        starts_given.append({k: float(v) for k, v in extra.items() if not isinstance(v, str)})
    if not specs:
        raise ValueError("add_effects needs at least one effect (effects= or a model with effects)")
    table = campaign.table if table is None else table
    if band is None:
        measured = campaign.extra.get("measurement", {}) if isinstance(campaign.extra, Mapping) else {}
        band = tuple(measured.get("band", (0.5, 100.0))) if isinstance(measured, Mapping) else (0.5, 100.0)
    fitset = resolve_fit_set(table, parameters, free=free, fix=fix, ties=ties)
    data = CampaignData(campaign, band, weights)
    engine = RefitEngine(data, table, fitset.fitted, options, ties=fitset.ties)
    start = {n: table.parameters()[n] for n in fitset.fitted}
    nominal_fit = engine.fit_nominal(start)
    nominal = candidate_result(engine, nominal_fit, None)
    Jn = nominal_fit.jacobian[:, : nominal_fit.space.n_nominal]
    projector, _ = np.linalg.qr(Jn[:, np.linalg.norm(Jn, axis=0) > 0])
    notes: list[str] = []

    steps: list[RefitStep] = []
    previous = nominal_fit
    entries: list = []
    for (eff, opts), given in zip(specs, starts_given):
        entries.append((eff, opts))
        cand = Candidate(tuple(entries))
        # starts: the previous step's fitted effects, then this effect's starts
        prev_values = previous.space.split(previous.theta)[1] if steps else []
        own = [{**combo[0], **given} for combo in candidate_starts(Candidate(((eff, opts),)), table)]
        if given and not any(own_s == given for own_s in own):
            own = [{**own[0], **given}] + own
        starts = [list(prev_values) + [s] for s in own]
        screened = engine.screen(cand, nominal_fit, projector, nominal_fit.n_parameters,
                                 starts=starts, table_values=start,
                                 n_fitted_starts=max(options.screen_starts, 3))
        if screened is None:
            raise ValueError(f"every fit of {cand.label} failed")
        previous = engine.refit(screened)
        steps.append(RefitStep(cand.label, candidate_result(engine, previous, nominal.score)))
    final = steps[-1].result
    before = compare_campaign(campaign, nominal_fit.model, band=band, weights=weights)
    after = compare_campaign(campaign, previous.model, band=band, weights=weights)
    fitted_table = table.with_parameters(final.nominal_values)
    fitted_table, physical = table_with_parameter_effects(fitted_table, final.effect_entries)
    fitted_table = replace(effects_to_table(fitted_table, physical),
                           name=f"{table.name}-with-effects",
                           description=f"{table.description} -- nominal parameters refitted with "
                                       f"{final.label} from campaign {campaign.name!r} (avis diagnose --add)")
    return Refit(campaign, (float(band[0]), float(band[1])), nominal, steps, before, after,
                 fitted_table, notes, fitset)
