"""The main job (``avis main``, ``python3 tasks.py main``): what a newcomer runs first.

1. Build the plant FMU of the reference table (dist/IsolationTable.fmu) and print its modes.
2. Co-simulate the passive table under random vertical base motion; estimate the
   transmissibility Z2/Z1 (H1) and compare it with the model.
3. The paper's Figures 9 and 10: passive, SISO and MIMO controller FMUs in the loop
   (:mod:`avis.paper_figures`), with each design's stability reported first.
4. The paper's identification (section 3): the twelve actuator-drive tests measured on
   the plant FMU by co-simulation with ground and sensor noise (``avis measure``), the
   unknowns fitted (``avis identify``), Table 1 beside the paper's, Figures 4-7.
5. A hidden-effect demonstration: a campaign measured on a plant FMU whose table has an
   effect the nominal model lacks (the actuators' reaction mass, the paper's Fig. 2);
   compare, diagnose, add the effect found and watch the error fall, in one HTML report.

Everything is written to the output folder: PNG figures, the run results (.npz),
the SSP files of the systems (each with its floor inside: a floor-motion source FMU) and
``summary.json`` with every figure quoted.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import zipfile
from pathlib import Path

import numpy as np

from avis.build_scripts.build_plant import build_plant_fmu, default_plant_path
from avis.build_scripts.native import fmu_platforms
from avis.controllers.build import build_controller_fmu, default_controller_path
from avis.controllers.design import mimo_design, passive_design, siso_design
from avis.controllers.sampled_loop import sampled_transmissibility
from avis.diagnosis.diagnose import diagnose
from avis.diagnosis.refit import add_effects
from avis.diagnosis.report import write_diagnosis_report
from avis.errors import RunInterrupted
from avis.harness.hidden_effect import HiddenEffectOptions, hidden_effect_campaign
from avis.harness.measure import GroundNoise, MeasureOptions, measure_campaign
from avis.harness.transmissibility import (
    closed_loop_system,
    cosimulate_transmissibility,
    vertical_test_motion,
)
from avis.identification.campaign_io import save_campaign
from avis.identification.figures import write_figures
from avis.identification.fit import identify
from avis.identification.table1 import IDENTIFIED_PARAMETERS, PAPER_VALUES
from avis.paper_figures import compare_controllers
from avis.physics import TableModel, reference_table, save_table
from avis.physics.files import atomic_write_text, write_json
from avis.plots import Curve, bode_figure

__all__ = ["run_main_job", "install_outputs"]


def _in_output(path: Path, stage_out: Path) -> str:
    """``path`` of a stage (whose folder is ``stage_out``) as it will be named in the
    output folder: the job works in ``<out>.partial/`` and moves it to ``<out>/`` only when
    every stage is done, so a printed path names the final place."""
    return f"<output folder>/{Path(path).relative_to(stage_out.parent)}"


def _say(message: str) -> None:
    print(message, flush=True)


def _db(x: np.ndarray) -> np.ndarray:
    return 20.0 * np.log10(np.abs(x))


def _identification(plant_fmu: Path, out: Path, quick: bool) -> dict:
    """Measure the Table 1 campaign by co-simulation (ground and sensor noise, as on a
    real floor), fit the paper's unknowns from starts 30 % off, write Table 1 and Figs 4-7."""

    options = MeasureOptions(duration_s=32.0 if quick else 64.0, sensor_noise=1e-3,
                             ground_noise=GroundNoise(), seed=20261213)
    campaign, _ = measure_campaign(plant_fmu, options=options, name="table1_cosimulated",
                                   progress=lambda line: _say("      " + line))
    save_campaign(campaign, out / "campaign")
    signs = np.where(np.arange(len(IDENTIFIED_PARAMETERS)) % 2 == 0, 1.3, 0.7)
    start = {p: PAPER_VALUES[p] * k for p, k in zip(IDENTIFIED_PARAMETERS, signs)}
    result = identify(campaign, method="joint", start=start, starts=4, seed=1)
    atomic_write_text(out / "report.txt", result.report() + "\n")
    write_json(out / "result.json", result.to_dict())
    save_table(result.table, out / "identified_table.toml")
    figures = write_figures(result, campaign, out / "figures")
    errors = {p: 100.0 * (result.values[p] / PAPER_VALUES[p] - 1.0) for p in IDENTIFIED_PARAMETERS}
    worst = max(errors, key=lambda p: abs(errors[p]))
    _say(f"      identified {len(errors)} parameters from starts 30 % off; largest difference to "
         f"Table 1: {worst} {errors[worst]:+.2f} %; reduced chi^2 {result.reduced_chi2:.2f}")
    _say(f"      Table 1 beside the paper: {_in_output(out / 'report.txt', out)}; Figures 4-7: "
         f"{_in_output(out / 'figures', out)}")
    return {"parameters_percent_vs_paper": {p: round(e, 4) for p, e in errors.items()},
            "reduced_chi2": float(result.reduced_chi2),
            "warnings": [str(w) for w in result.warnings],
            "figures": {k: str(v) for k, v in figures.items()},
            "measurement": campaign.extra.get("measurement")}


def _hidden_effect_demo(out: Path, effect: str = "reaction_mass", seed: int = 1) -> dict:
    """Measure a campaign on a plant FMU built with a hidden effect (magnitude drawn from
    its realistic range), then compare, diagnose, add the effect found, rebuild the FMU."""

    out.mkdir(parents=True, exist_ok=True)
    campaign = hidden_effect_campaign(effect, seed, HiddenEffectOptions(), workdir=out / "truth")
    truth = campaign.extra["truth"]
    save_campaign(campaign, out / "campaign")
    diagnosis = diagnose(campaign)
    _say(f"      verdict: {diagnosis.verdict.kind} {diagnosis.verdict.label or ''} "
         f"(chi-square per residual of the refitted nominal model "
         f"{diagnosis.nominal.chi2_per_point:.4g})")
    result = {"truth": truth, "verdict": diagnosis.verdict.kind, "found": diagnosis.verdict.label,
              "chi2_nominal": diagnosis.nominal.chi2_per_point}
    refit = None
    if diagnosis.best is not None and diagnosis.verdict.kind.startswith("missing"):
        refit = add_effects(campaign, diagnosis.best.label.split(" + "))
        table_path = refit.write_table(out / "table_with_effects.toml")
        fmu = build_plant_fmu(table_path, out / "IsolationTable_with_effects.fmu")
        result.update({"chi2_after": refit.final.chi2_per_point, "error_fall": refit.error_fall,
                       "fitted": [p.text() for p in refit.final.parameters],
                       "table": str(table_path), "fmu": str(fmu)})
        _say(f"      added {diagnosis.best.label}: chi-square per residual "
             f"{diagnosis.nominal.chi2_per_point:.4g} -> {refit.final.chi2_per_point:.4g} "
             f"({refit.error_fall:.0f}x lower); fitted {', '.join(result['fitted'])}; truth "
             + ", ".join(f"{k} = {v:.4g}" for k, v in truth["values"].items()))
    files = write_diagnosis_report(out, f"Hidden effect: compare, diagnose, add ({campaign.name})",
                                   diagnosis, refit, extra_files={"truth (hidden from diagnose)": truth})
    result["report"] = str(files["html"])
    _say(f"      report: {_in_output(files['html'], out)}")
    return result


def _build_native_fmus(dist: Path, model) -> dict:
    """The plant and the passive, SISO and MIMO controllers as native FMUs, FMI 2.0 and
    3.0, in ``dist``; pythonfmu FMUs left there by earlier runs are removed, so that dist/
    holds only FMUs that load in any FMI host."""

    dist.mkdir(parents=True, exist_ok=True)
    built = []
    for version in (2, 3):
        built.append(build_plant_fmu(None, dist / default_plant_path(version).name,
                                     fmi_version=version))
        for name, design in (("PassiveController", passive_design(model)),
                             ("SisoController", siso_design(model)),
                             ("MimoController", mimo_design(model))):
            built.append(build_controller_fmu(
                design, dist / default_controller_path(name, version).name, fmi_version=version))
    for stale in sorted(dist.glob("*.fmu")):
        with zipfile.ZipFile(stale) as zf:
            if "resources/slavemodule.txt" in zf.namelist():  # a pythonfmu FMU
                stale.unlink()
                _say(f"      removed {stale} (a pythonfmu FMU: it needs Python in the host)")
    out = {}
    for path in built:
        out[path.name] = {"path": str(path), "binaries": fmu_platforms(path)}
        _say(f"      {path}: {', '.join(out[path.name]['binaries'])}")
    return out


def _previous_outputs(out: Path) -> set[str]:
    """The entries of ``out`` the last complete run wrote (its summary.json's
    ``entries``; plain names only), or none."""
    try:
        listed = json.loads((out / "summary.json").read_text(encoding="utf-8")).get("entries", [])
    except (OSError, ValueError, AttributeError):
        return set()
    return {n for n in listed if isinstance(n, str) and n and n not in (".", "..")
            and "/" not in n and "\\" not in n}


def install_outputs(work: Path, out: Path) -> None:
    """Move a complete run's entries from ``work`` into ``out``, replacing the same
    names and the entries the last run wrote (:func:`_previous_outputs`), and nothing
    else: what other commands wrote into ``out`` (``avis diagnose``'s out/diagnose, a
    user's files) stays. ``work`` is removed."""
    out.mkdir(parents=True, exist_ok=True)
    new = sorted(p.name for p in work.iterdir())
    old = out.parent / f".{out.name}.old"
    if old.exists():
        shutil.rmtree(old)
    old.mkdir()
    for name in sorted(_previous_outputs(out) | set(new)):
        if os.path.lexists(out / name):
            os.replace(out / name, old / name)
    for name in new:
        os.replace(work / name, out / name)
    work.rmdir()
    shutil.rmtree(old, ignore_errors=True)


def run_main_job(out: Path, quick: bool = False) -> int:
    """Run the main job into ``out``, whole or not at all; returns 0 on success.

    The job writes into ``<out>.partial/`` and only a complete run replaces its outputs
    in ``out`` (:func:`install_outputs`: the entries it wrote, listed in summary.json's
    ``entries``; the rest of ``out`` stays); a failed or interrupted run leaves ``out``
    as it was and its work in ``<out>.partial/``, whose summary.json says ``"status":
    "interrupted"`` or ``"failed"`` and at which stage.
    """
    out = Path(out)
    work = out.parent / f"{out.name}.partial"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    stage = {"now": "starting"}
    try:
        summary = _main_job(work, quick, stage)
    except BaseException as exc:
        interrupted = isinstance(exc, (KeyboardInterrupt, RunInterrupted))
        status = "interrupted" if interrupted else "failed"
        write_json(work / "summary.json", {"status": status, "stage": stage["now"],
                                           "error": f"{type(exc).__name__}: {exc}"})
        note = (f"{status} during {stage['now']}; {out}/ is as it was, what was done is in "
                f"{work}/ (its summary.json says {status})")
        if interrupted:
            raise RunInterrupted(note) from None
        _say(f"avis main: {note}")
        raise
    summary = json.loads(json.dumps(summary).replace(str(work), str(out)))  # final paths
    entries = sorted({p.name for p in work.iterdir()} | {"summary.json"})
    write_json(work / "summary.json", {"status": "complete", **summary, "entries": entries})
    install_outputs(work, out)
    _say(f"wrote {out}/ (summary.json, PNG figures, run results) in {summary['wall_time_s']} s")
    if report := summary.get("hidden_effect", {}).get("report"):
        _say(f"the hidden-effect report: {report}")
    return 0


def _main_job(out: Path, quick: bool, stage: dict) -> dict:
    """The job's five stages into ``out``; returns the summary."""

    started = time.perf_counter()
    summary: dict = {"outputs": {}}
    step = 1e-3
    duration = 40.0 if quick else 120.0
    segment = 4.0 if quick else 8.0

    stage["now"] = "stage 1/5"
    _say("[1/5] building the native FMUs of the reference table (plant and controllers, "
         "FMI 2.0 and 3.0)")
    table = reference_table()
    model = TableModel(table)
    summary["fmus"] = _build_native_fmus(Path("dist"), model)
    plant_fmu = Path(summary["fmus"]["IsolationTable.fmu"]["path"])
    modes = model.modes()
    summary["plant_fmu"] = str(plant_fmu)
    summary["modes"] = [{"undamped_hz": round(float(f), 4), "damping_ratio": round(float(z), 4)}
                        for f, z in zip(modes.undamped_hz, modes.damping_ratios)]
    _say("      undamped modes (Hz): " + ", ".join(f"{f:.3f}" for f in modes.undamped_hz))

    stage["now"] = "stage 2/5"
    _say(f"[2/5] passive table under random vertical base motion ({duration:.0f} s at "
         f"{step * 1e3:g} ms)")
    motion = vertical_test_motion(duration, step, seed=20261213)
    system = closed_loop_system(plant_fmu)
    # the floor goes inside passive.ssp (a floor-motion source FMU): libcosim and other SSP
    # tools run the disturbed test from the archive alone
    run = cosimulate_transmissibility(system, motion, segment_s=segment,
                                      ssp_path=out / "passive.ssp", floor_inside=True)
    run.result.save(out / "passive_run.npz")
    est = run.estimate.band(1.0, 100.0)
    f = est.frequency_hz
    continuous = model.transmissibility(f, point="M1", axis="z")
    sampled = sampled_transmissibility(model, passive_design(model), step, f, base_rate=run.base_rate)
    band = f <= 50.0
    err_sampled = np.abs(_db(est.H[band]) - _db(sampled[band]))
    err_cont = np.abs(_db(est.H[band]) - _db(continuous[band]))
    peak = int(np.argmax(np.abs(est.H)))
    summary["passive"] = {
        "duration_s": duration, "step_s": step, "seed": motion.metadata.get("seed"),
        "h1_segment_s": segment, "averages": est.averages,
        "peak_hz": float(f[peak]), "peak_db": float(_db(est.H[peak])),
        "max_error_vs_sampled_model_db_1_50hz": float(err_sampled.max()),
        "max_error_vs_continuous_model_db_1_50hz": float(err_cont.max()),
        "min_coherence_1_50hz": float(est.coherence[band].min()),
    }
    bode_figure([Curve(f, est.H, "co-simulation (H1)", "-", 2.0),
                 Curve(f, continuous, "model, continuous time", "--"),
                 Curve(f, sampled, "model, sampled as co-simulated (1 ms)", ":")],
                out / "transmissibility_passive.png",
                title="Passive vertical transmissibility Z2/Z1 at M1", magnitude_label="|Z2/Z1| (dB)")
    summary["outputs"]["transmissibility_passive"] = str(out / "transmissibility_passive.png")
    _say(f"      peak {summary['passive']['peak_db']:.2f} dB at {f[peak]:.2f} Hz; co-simulation vs "
         f"sampled model max {err_sampled.max():.3f} dB, vs continuous model max "
         f"{err_cont.max():.3f} dB (1-50 Hz)")

    stage["now"] = "stage 3/5"
    _say("[3/5] the paper's Figures 9 and 10: passive, SISO and MIMO controller FMUs in the loop")
    comparison = compare_controllers(out, duration=duration, segment_s=segment, say=_say,
                                     plant_fmu=plant_fmu)
    summary["controllers"] = {"step_s": comparison.step_s, "duration_s": comparison.duration_s,
                              "ordering": comparison.ordering, "seed": comparison.seed,
                              "peaks": comparison.peak_table()}
    summary["outputs"].update({k: str(v) for k, v in comparison.pngs.items()})
    for row in comparison.peak_table():
        extra = (f", {row['peak_below_passive_db']:.1f} dB below passive, within "
                 f"{row['max_dev_from_passive_above_50hz_db']:.2f} dB of passive above 50 Hz"
                 if "peak_below_passive_db" in row else "")
        _say(f"      {row['design']:>7}: peak {row['peak_db']:.2f} dB at {row['peak_hz']:.2f} Hz{extra}; "
             f"vs sampled model {row['max_dev_vs_sampled_db_1_50hz']:.3f} dB, vs continuous "
             f"{row['max_dev_vs_continuous_db_1_50hz']:.3f} dB (1-50 Hz)")

    stage["now"] = "stage 4/5"
    _say("[4/5] identification: the twelve Table 1 tests measured on the plant FMU, then fitted")
    summary["identification"] = _identification(plant_fmu, out / "identification", quick)

    stage["now"] = "stage 5/5"
    _say("[5/5] hidden effect: diagnose a campaign measured on a table with an unmodelled effect")
    summary["hidden_effect"] = _hidden_effect_demo(out / "hidden_effect")

    summary["wall_time_s"] = round(time.perf_counter() - started, 2)
    return summary
