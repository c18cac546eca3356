""""Measured" campaigns with a hidden effect: ground truth for :mod:`avis.diagnosis.diagnose`.

A truth model is the reference table plus one catalog effect at a random magnitude
drawn from a realistic range (:data:`REALISTIC_RANGES`). The plant FMU is built from a
temporary table file carrying that ``[[effect]]`` entry and the Table 1 tests are
measured on it by co-simulation (:func:`avis.harness.measure.measure_campaign`):
band-limited random drive over 0.5-100 Hz, accelerometer noise, optional ground
motion, H1 by Welch averaging. A few tests are repeated at a lower drive level so that
amplitude-dependent effects (friction) can be told from linear ones.

The truth is recorded in ``campaign.extra["truth"]`` (effect id, values, options,
range) for the tests to score a diagnosis; :func:`avis.diagnosis.diagnose` never reads it.

Ranges: magnitudes an engineer would meet on a table like the paper's (19.3 kg plate,
suspension modes 3-40 Hz), chosen so that each effect is visible in 0.5-100 Hz:

* ``plate_mode``: a real plate of this size has its first twist mode at a few hundred
  Hz, where its quasi-static share below 100 Hz is below the noise. The range here
  (45-90 Hz) puts the mode inside the measured band on purpose (a loaded or
  lightweight top plate); above 100 Hz the effect is not identifiable from these tests.
* ``misalignment``: the external accelerometer tilted. A tilted *actuator* is not
  observable with the Table 1 tests: its on-axis share cos(tilt) is absorbed by its
  force constant e_r, and its cross-axis force is not seen by the on-axis responses
  (measured: A7 tilted 2.9 deg changes the chi-square per residual of the refitted
  nominal model by less than 1 %, 0.667 against 0.670 for the truth; docs/diagnosis.md).
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from avis.build_scripts.build_plant import build_plant_fmu
from avis.diagnosis.diagnose import diagnose
from avis.diagnosis.effect_fit import CampaignData, FrfModel
from avis.diagnosis.refit import add_effects
from avis.harness.measure import MeasureOptions, measure_campaign
from avis.identification.campaign import Campaign
from avis.identification.table1 import TABLE1_TESTS
from avis.physics import TableModel, reference_table, save_table
from avis.physics.effects import effects_to_table, twist_values

__all__ = ["HiddenEffectOptions", "EffectRange", "REALISTIC_RANGES", "draw_truth",
           "hidden_effect_campaign", "repeated_tests"]


@dataclass(frozen=True)
class EffectRange:
    """How to draw a realistic magnitude of one effect: ``draw(rng) -> (values, options)``
    and a line saying what the range is (for reports and docs)."""
    effect: str
    description: str
    draw: Callable[[np.random.Generator], dict[str, Any]]


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _log_u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _sign(rng: np.random.Generator) -> float:
    return 1.0 if rng.random() < 0.5 else -1.0


def _reaction_mass(rng):
    m = _u(rng, 0.2, 1.0)
    f = _u(rng, 20.0, 60.0)
    zeta = _u(rng, 0.02, 0.1)
    k = m * (2 * math.pi * f) ** 2
    return {"m_a": m, "k_a": k, "d_a": 2 * zeta * math.sqrt(k * m)}


def _base_compliance(rng):
    # a frame on a floor: bounce at f (30-80 Hz), sway at 0.4-0.8 f, rocking at 1-1.8 f
    m = _u(rng, 20.0, 60.0)
    f = _u(rng, 30.0, 80.0)
    zeta = _u(rng, 0.05, 0.2)
    w = 2 * math.pi * f
    r = (0.1, 0.12, 0.15)
    sway, rock = _u(rng, 0.4, 0.8), _u(rng, 1.0, 1.8)
    return {"m_b": m, "r_x": r[0], "r_y": r[1], "r_z": r[2], "depth": 0.02,
            "k_h": m * (sway * w) ** 2, "k_z": m * w * w, "k_rx": m * (r[0] * rock * w) ** 2,
            "k_ry": m * (r[1] * rock * w) ** 2, "k_rz": m * (r[2] * w) ** 2, "h_e": 0.02,
            "beta_h": 2 * zeta / w, "beta_v": 2 * zeta / w}


def _misalignment(rng):
    # The external accelerometer (see the module docstring: an actuator's tilt is not
    # observable with the Table 1 tests).
    target = "external"
    tilt = _u(rng, 0.02, 0.06)
    angle = _u(rng, 0.0, 2 * math.pi)
    return {"tilt_a": tilt * math.cos(angle), "tilt_b": tilt * math.sin(angle), "target": target}


def _mount_damping(rng):
    # 3-D dashpots at the four mounts, each 40-100 % of its share of the reference
    # translational damping (d1, d2, d3 over four mounts)
    return {f"c_{axis}{i}": _u(rng, 0.4, 1.0) * {"x": 279.0, "y": 279.0, "z": 275.0}[axis] / 4
            for i in range(1, 5) for axis in "xyz"}


def _plate_mode(rng):
    # the twist of a uniform plate of this size (mass-normalised), 45-90 Hz

    return {"f_p": _u(rng, 45.0, 90.0), "zeta_p": _u(rng, 0.01, 0.05),
            **twist_values(reference_table())}


#: Realistic ranges per catalog effect (see the module docstring).
REALISTIC_RANGES: Mapping[str, EffectRange] = {r.effect: r for r in (
    EffectRange("sensor_highpass", "f_hp 0.5-2 Hz, Butterworth (zeta 0.707)",
                lambda rng: {"f_hp": _u(rng, 0.5, 2.0), "zeta_hp": 0.7071067811865476}),
    EffectRange("reaction_mass", "m_a 0.2-1 kg per actuator, k_a for 20-60 Hz, 2-10 % damping",
                _reaction_mass),
    EffectRange("actuator_lag", "tau 0.3-2 ms (corner 80-530 Hz)",
                lambda rng: {"tau": _log_u(rng, 3e-4, 2e-3)}),
    EffectRange("time_delay", "tau 0.5-3 ms", lambda rng: {"tau": _u(rng, 5e-4, 3e-3)}),
    EffectRange("cm_offset", "dx, dy 3-15 mm each, random signs",
                lambda rng: {"dx": _sign(rng) * _u(rng, 3e-3, 15e-3),
                             "dy": _sign(rng) * _u(rng, 3e-3, 15e-3)}),
    EffectRange("mount_damping", "3-D dashpots at the mounts, each 40-100 % of its share of "
                "the reference damping", _mount_damping),
    EffectRange("friction", "F_c 0.2-1 N at each actuator contact",
                lambda rng: {"F_c": _u(rng, 0.2, 1.0)}),
    EffectRange("base_compliance", "m_b 20-60 kg, bounce on the floor 30-80 Hz, 5-20 % damping",
                _base_compliance),
    EffectRange("plate_mode", "the twist, f_p 45-90 Hz (inside the band, see above), zeta 1-5 %",
                _plate_mode),
    EffectRange("misalignment", "the external accelerometer tilted 1-3.5 deg",
                _misalignment),
    EffectRange("back_emf", "back-EMF constant 2-8 V s/m on every actuator (dashpots e kappa)",
                lambda rng: {"kappa": _u(rng, 2.0, 8.0)}),
)}


@dataclass(frozen=True)
class HiddenEffectOptions:
    """How a hidden-effect campaign is measured (SI units).

    ``level_v`` is the drive rms of the twelve Table 1 tests; ``repeated`` lists the
    tests measured again at each of ``repeat_levels_v`` (ids ``"8@0.3V"``), so that
    amplitude-dependent effects show. ``sensor_noise`` is white accelerometer noise
    (m/s^2 rms); ``ground_noise`` a :class:`~avis.harness.measure.GroundNoise`
    or None.
    """
    duration_s: float = 24.0
    settle_s: float = 1.0
    segment_s: float = 8.0
    step_s: float = 1e-3
    band: tuple[float, float] = (0.5, 100.0)
    level_v: float = 1.0
    repeated: tuple[str, ...] = ("1", "8", "12")
    repeat_levels_v: tuple[float, ...] = (0.3,)
    sensor_noise: float = 1e-3
    ground_noise: Any = None


def repeated_tests(ids: Sequence[str], level_v: float):
    """Table 1 tests ``ids`` renamed ``"<id>@<level>V"`` (drive, point, axis unchanged)."""
    known = {t.id: t for t in TABLE1_TESTS}
    return tuple(replace(known[i], id=f"{i}@{level_v:g}V") for i in ids)


def draw_truth(effect: str | None, seed: int) -> dict[str, Any]:
    """The truth of a case: ``{"effect": id or None, "values": {...}, "options": {...},
    "range": text}``, drawn from :data:`REALISTIC_RANGES` with ``seed``."""
    if effect is None:
        return {"effect": None, "values": {}, "options": {}, "range": "", "seed": seed}
    if effect not in REALISTIC_RANGES:
        raise KeyError(f"no realistic range for effect {effect!r} (known: {', '.join(REALISTIC_RANGES)})")
    rng = np.random.default_rng(np.random.SeedSequence([seed, sum(map(ord, effect))]))
    drawn = REALISTIC_RANGES[effect].draw(rng)
    values = {k: float(v) for k, v in drawn.items() if not isinstance(v, str)}
    options = {k: v for k, v in drawn.items() if isinstance(v, str)}
    return {"effect": effect, "values": values, "options": options,
            "range": REALISTIC_RANGES[effect].description, "seed": seed}


def hidden_effect_campaign(effect: str | None, seed: int,
                           options: HiddenEffectOptions = HiddenEffectOptions(), *,
                           table=None, workdir: str | Path | None = None,
                           truth: Mapping[str, Any] | None = None,
                           progress: Callable[[str], None] | None = None):
    """Measure a campaign on the reference table (or ``table``) with one hidden effect.

    ``effect`` is a catalog id or None (no hidden effect); its magnitude is drawn with
    ``seed`` unless ``truth`` (as :func:`draw_truth` returns it) is given. The plant FMU
    is built in ``workdir`` (default: a temporary folder, removed afterwards). Returns
    the :class:`~avis.identification.campaign.Campaign` with the truth in
    ``extra["truth"]``.
    """
    truth = dict(truth) if truth is not None else draw_truth(effect, seed)
    base = reference_table() if table is None else table
    entries = [] if truth["effect"] is None else [
        (truth["effect"], {**truth["values"], **truth["options"]})]
    truth_table = effects_to_table(base, entries)
    quiet = progress if progress is not None else (lambda s: None)

    def run(folder: Path):
        table_path = save_table(truth_table, folder / "truth_table.toml")
        fmu = build_plant_fmu(table_path, folder / "TruthPlant.fmu")
        common = dict(duration_s=options.duration_s, settle_s=options.settle_s,
                      step_s=options.step_s, band=options.band, sensor_noise=options.sensor_noise,
                      ground_noise=options.ground_noise, segment_s=options.segment_s)
        main, _ = measure_campaign(fmu, TABLE1_TESTS, MeasureOptions(
            drive_rms_v=options.level_v, seed=seed, **common), progress=quiet)
        tests = list(main.tests)
        for k, level in enumerate(options.repeat_levels_v):
            extra, _ = measure_campaign(fmu, repeated_tests(options.repeated, level), MeasureOptions(
                drive_rms_v=level, seed=seed + 7919 * (k + 1), **common), progress=quiet)
            tests += list(extra.tests)
        return main, tests

    if workdir is None:
        with tempfile.TemporaryDirectory(prefix="avis_hidden_") as tmp:
            main, tests = run(Path(tmp))
    else:
        workdir = Path(workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        main, tests = run(workdir)
    label = truth["effect"] or "none"
    return Campaign(f"hidden-{label}-{seed}",
                    f"{main.description}; hidden effect recorded in extra['truth']",
                    base, tuple(tests), None,
                    {**main.extra, "truth": truth})


def truth_model(campaign):
    """The model the campaign was measured on (for scoring only: the noise floor)."""
    truth = campaign.extra["truth"]
    entries = [] if truth["effect"] is None else [
        (truth["effect"], {**truth["values"], **truth["options"]})]
    band = tuple(campaign.extra.get("measurement", {}).get("band", (0.5, 100.0)))
    return FrfModel(TableModel(campaign.table, entries), band)


def run_case(effect: str | None, seed: int, options: HiddenEffectOptions = HiddenEffectOptions(),
             label: str | None = None) -> dict[str, Any]:
    """Generate a campaign, diagnose it, add the hidden effect, and score: the summary a
    test or a report needs (plain data). ``noise_floor`` is the chi-square per residual of
    the truth model itself; ``chi2_after_add`` that of the nominal parameters refitted
    with the hidden effect added."""
    t0 = time.perf_counter()
    campaign = hidden_effect_campaign(effect, seed, options)
    t1 = time.perf_counter()
    diagnosis = diagnose(campaign)
    t2 = time.perf_counter()
    truth = campaign.extra["truth"]
    data = CampaignData(campaign, diagnosis.band_hz)
    r = data.residuals(truth_model(campaign))
    floor = float(r @ r / data.n_residuals)
    target = None
    if effect is not None:
        target = effect if not truth["options"] else \
            f"{effect}[{', '.join(f'{k}={v}' for k, v in truth['options'].items())}]"
    named_first = diagnosis.best is not None and target in diagnosis.best.label.split(" + ")
    in_set = any(target in lbl.split(" + ") for lbl in diagnosis.near_equivalent)
    after = None
    if effect is not None:
        fitted = [c for c in diagnosis.ranking if c.label == target and c.stage == "refit"]
        if fitted:
            after = fitted[0].chi2_per_point
        else:
            spec = (effect, dict(truth["options"]))
            after = add_effects(campaign, [spec]).final.chi2_per_point
    t3 = time.perf_counter()
    return {
        "case": label or f"{effect or 'none'}-{seed}", "effect": effect, "seed": seed,
        "truth": {k: v for k, v in truth.items()}, "target": target,
        "verdict": diagnosis.verdict.kind, "verdict_label": diagnosis.verdict.label,
        "verdict_text": diagnosis.verdict.text,
        "ranked_first": bool(named_first), "in_near_equivalent_set": bool(in_set),
        "near_equivalent": list(diagnosis.near_equivalent),
        "top": [(c.label, c.delta, c.chi2_per_point) for c in diagnosis.ranking[:3]],
        "chi2_nominal": diagnosis.nominal.chi2_per_point, "chi2_after_add": after,
        "noise_floor": floor, "data_quality": list(diagnosis.data_quality),
        "summary": diagnosis.summary(),
        "seconds": {"measure": t1 - t0, "diagnose": t2 - t1, "add": t3 - t2},
    }
