"""Run kinds ``identify`` and ``diagnose``: one run is the identification or the diagnosis
of one campaign (docs/sweeps.md).

The campaign is either a folder (``campaign = "batch/table07"``: its files are read by the
driver and travel with the task as bytes, so workers need no shared disk) or
``"analytic"``: made in the worker from the run's table (the spec's table with the run's
``table.*`` values: the *true* plant) with random measurement error drawn with
``noise.seed``:

* identify: the twelve Table 1 tests, exact rigid-body FRFs plus the error an H1
  estimate with the given coherence model and averages has
  (:func:`avis.identification.synthetic.analytic_campaign`); the fit starts from the
  spec's table, so the parameter errors (identified / true - 1) are known;
* diagnose: the same tests on the table with the ``[[diagnose.hidden]]`` effects
  (``TableModel`` FRFs with the effects, as tests/test_diagnose.py makes them), with a constant
  relative error; ``found`` says whether the verdict names exactly the hidden effects.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from avis.diagnosis.diagnose import diagnose
from avis.diagnosis.effect_fit import FrfModel
from avis.identification.campaign import Campaign, FrfTest
from avis.identification.campaign_io import load_campaign
from avis.identification.fit import identify
from avis.identification.synthetic import SyntheticNoise, analytic_campaign
from avis.identification.table1 import IDENTIFIED_PARAMETERS, TABLE1_TESTS
from avis.physics import Response, TableModel, reference_table, table_to_toml
from avis.physics.effects import EffectError, parse_effects

from . import fields
from .designs import table_from_text

__all__ = ["IdentifySetup", "DiagnoseSetup", "parse_identify", "parse_diagnose",
           "campaign_files", "identify_run", "diagnose_run", "IDENTIFY_METRICS",
           "DIAGNOSE_METRICS", "NOISE_VARIABLES"]

IDENTIFY_METRICS = ("parameters", "fit")
DIAGNOSE_METRICS = ("verdict",)
NOISE_VARIABLES = ("seed", "averages")
_MAX_CAMPAIGN_BYTES = 200 << 20


@dataclass(frozen=True)
class IdentifySetup:
    campaign: str  # "analytic" or a path
    table_source: str
    table_text: str
    noise: Mapping[str, Any]
    method: str = "joint"
    starts: int = 4
    seed: int = 0
    band_hz: tuple[float, float] = (2.5, 20.0)
    parameters: tuple[str, ...] = ()
    kind: str = field(default="identify", init=False)

    def to_dict(self) -> dict[str, Any]:
        # a folder campaign is identified by its files' digest (in the run key), not its path
        return {"kind": "identify",
                "campaign": "analytic" if self.campaign == "analytic" else "files",
                "table_text": self.table_text,
                "noise": dict(self.noise), "method": self.method, "starts": self.starts,
                "seed": self.seed, "band_hz": list(self.band_hz),
                "parameters": list(self.parameters)}


@dataclass(frozen=True)
class DiagnoseSetup:
    campaign: str
    table_source: str
    table_text: str
    noise: Mapping[str, Any]
    hidden: tuple[Mapping[str, Any], ...] = ()
    effects: tuple[str, ...] | None = None
    pairs: bool = True
    criterion: str = "bic"
    band_hz: tuple[float, float] | None = None
    kind: str = field(default="diagnose", init=False)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "diagnose",
                "campaign": "analytic" if self.campaign == "analytic" else "files",
                "table_text": self.table_text,
                "noise": dict(self.noise), "hidden": [dict(h) for h in self.hidden],
                "effects": None if self.effects is None else list(self.effects),
                "pairs": self.pairs, "criterion": self.criterion,
                "band_hz": None if self.band_hz is None else list(self.band_hz)}


# ----------------------------------------------------------------------------- parsing
def _read_table(section: Mapping, where: str, base_dir: Path, problems: list,
                required: bool) -> tuple[str, str]:
    source = section.get("table", "reference" if required else None)
    if source is None:
        return "", ""
    if not isinstance(source, str):
        problems.append((f"{where}.table", "must be 'reference' or a table file path"))
        return "reference", table_to_toml(reference_table())
    if source == "reference":
        return "reference", table_to_toml(reference_table())
    path = base_dir / source
    try:
        return str(path), path.read_text(encoding="utf-8")
    except OSError as exc:
        problems.append((f"{where}.table", f"{path}: cannot read ({exc.strerror or exc})"))
        return str(path), ""


def _campaign(section: Mapping, where: str, base_dir: Path, problems: list) -> str:
    value = section.get("campaign", "analytic")
    if not isinstance(value, str) or not value:
        problems.append((f"{where}.campaign", "must be \"analytic\" or a campaign folder"))
        return "analytic"
    if value == "analytic":
        return value
    path = base_dir / value
    if not (path.is_dir() or path.is_file()):
        problems.append((f"{where}.campaign", f"{path}: no such campaign folder or file"))
    return str(path)


def _int(section: Mapping, key: str, where: str, default: int, minimum: int, problems: list) -> int:
    value = section.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        problems.append((f"{where}.{key}", f"{value!r} must be an integer >= {minimum}"))
        return default
    return value


def _positive(section: Mapping, key: str, where: str, default: float, problems: list) -> float:
    value = section.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            math.isfinite(value) and value > 0):
        problems.append((f"{where}.{key}", f"{value!r} must be a positive number"))
        return default
    return float(value)


def _study_inputs(section: Mapping, where: str, known, noise_known, base_dir: Path,
                  problems: list) -> tuple[str, str, str, Mapping]:
    """What an identify or a diagnose section measures: the campaign, the table (source
    and text) and the ``noise`` table (fields not yet checked but for unknown keys)."""
    fields.unknown(section, known, where, problems)
    campaign = _campaign(section, where, base_dir, problems)
    source, text = _read_table(section, where, base_dir, problems, campaign == "analytic")
    noise_section = section.get("noise", {})
    if not isinstance(noise_section, dict):
        problems.append((f"{where}.noise", "must be a table"))
        noise_section = {}
    fields.unknown(noise_section, noise_known, f"{where}.noise", problems)
    return campaign, source, text, noise_section


def parse_identify(section: Mapping, base_dir: Path, problems: list) -> IdentifySetup:
    where = "identify"
    campaign, source, text, noise_section = _study_inputs(
        section, where, ("campaign", "table", "noise", "method", "starts", "seed", "band_hz",
                         "parameters"), ("seed", "averages", "low", "f_low_hz", "floor"),
        base_dir, problems)
    noise = {"seed": _int(noise_section, "seed", f"{where}.noise", 0, 0, problems),
             "averages": _int(noise_section, "averages", f"{where}.noise", 50, 1, problems),
             "low": _positive(noise_section, "low", f"{where}.noise", 0.3, problems),
             "f_low_hz": _positive(noise_section, "f_low_hz", f"{where}.noise", 3.0, problems),
             "floor": _positive(noise_section, "floor", f"{where}.noise", 2e-3, problems)}
    method = section.get("method", "joint")
    if method not in ("joint", "paper"):
        problems.append((f"{where}.method", f"{method!r} is not joint or paper"))
        method = "joint"
    parameters = section.get("parameters", list(IDENTIFIED_PARAMETERS))
    if not isinstance(parameters, list) or not parameters or not all(
            isinstance(p, str) for p in parameters):
        problems.append((f"{where}.parameters", "must be a non-empty list of parameter names"))
        parameters = list(IDENTIFIED_PARAMETERS)
    return IdentifySetup(campaign, source or "campaign", text, noise, method,
                         _int(section, "starts", where, 4, 1, problems),
                         _int(section, "seed", where, 0, 0, problems),
                         fields.band(section, "band_hz", where, (2.5, 20.0), problems),
                         tuple(parameters))


def parse_diagnose(section: Mapping, base_dir: Path, problems: list) -> DiagnoseSetup:
    where = "diagnose"
    campaign, source, text, noise_section = _study_inputs(
        section, where, ("campaign", "table", "noise", "hidden", "effects", "pairs", "criterion",
                         "band_hz"), ("seed", "averages", "relative_error", "points"),
        base_dir, problems)
    noise = {"seed": _int(noise_section, "seed", f"{where}.noise", 0, 0, problems),
             "averages": _int(noise_section, "averages", f"{where}.noise", 5, 1, problems),
             "relative_error": _positive(noise_section, "relative_error", f"{where}.noise",
                                         0.002, problems),
             "points": _int(noise_section, "points", f"{where}.noise", 120, 10, problems)}
    hidden = section.get("hidden", [])
    if isinstance(hidden, dict):
        hidden = [hidden]
    if not isinstance(hidden, list) or not all(isinstance(h, dict) and "id" in h for h in hidden):
        problems.append((f"{where}.hidden", "must be [[diagnose.hidden]] tables with an id"))
        hidden = []
    if hidden and campaign != "analytic":
        problems.append((f"{where}.hidden", "hidden effects are for analytic campaigns only"))
    try:
        parse_effects(hidden, source=f"{where}.hidden")
    except EffectError as exc:
        problems += exc.problems
    effects = section.get("effects")
    if effects is not None and (not isinstance(effects, list) or not all(
            isinstance(e, str) for e in effects)):
        problems.append((f"{where}.effects", "must be a list of effect ids"))
        effects = None
    pairs = section.get("pairs", True)
    if not isinstance(pairs, bool):
        problems.append((f"{where}.pairs", "must be true or false"))
        pairs = True
    criterion = section.get("criterion", "bic")
    if criterion not in ("bic", "aic"):
        problems.append((f"{where}.criterion", f"{criterion!r} is not bic or aic"))
        criterion = "bic"
    return DiagnoseSetup(campaign, source or "campaign", text, noise, tuple(hidden),
                         None if effects is None else tuple(effects), pairs, criterion,
                         fields.band(section, "band_hz", where, None, problems))


def campaign_files(path: str | Path) -> dict[str, bytes]:
    """Every file of a campaign folder (or of the folder of a campaign.toml), by path
    relative to it: what travels with a task."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    files, total = {}, 0
    for p in sorted(folder.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts:
            data = p.read_bytes()
            total += len(data)
            files[p.relative_to(folder).as_posix()] = data
    if total > _MAX_CAMPAIGN_BYTES:
        raise ValueError(f"{folder}: {total / 2**20:.0f} MiB of files; a campaign that "
                         "travels with a task must stay under 200 MiB")
    if not path.is_dir():
        files["__campaign_file__"] = path.name.encode()
    return files


def files_digest(files: Mapping[str, bytes]) -> str:
    digest = hashlib.sha256()
    for name in sorted(files):
        digest.update(name.encode() + b"\0" + hashlib.sha256(files[name]).digest())
    return digest.hexdigest()


def _load_campaign_files(files: Mapping[str, bytes], tmp: Path):
    for name, data in files.items():
        if name == "__campaign_file__":
            continue
        target = tmp / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
    main = files.get("__campaign_file__")
    return load_campaign(tmp / main.decode() if main else tmp)


# ----------------------------------------------------------------------------- runs
def _run_table(setup: Mapping, values: Mapping[str, Any]):
    changes = {k[6:]: float(v) for k, v in values.items() if k.startswith("table.")}
    base = table_from_text(setup["table_text"]) if setup["table_text"] else None
    if base is None:
        if changes:
            raise ValueError("table.* variables need [identify|diagnose].table")
        return None, None
    return base, base.with_parameters(changes)


def identify_run(task, outputs: dict) -> None:
    """Identify the run's campaign; fill ``outputs`` (see the module docstring)."""

    setup, values = task.setup, task.assignment
    noise = {**setup["noise"], **{k[6:]: v for k, v in values.items() if k.startswith("noise.")}}
    campaign_path = values.get("campaign", setup["campaign"])
    nominal, truth = _run_table(setup, values)
    if campaign_path == "analytic":
        model_noise = SyntheticNoise(int(noise["averages"]), float(noise["low"]),
                                     float(noise["f_low_hz"]), float(noise["floor"]))
        campaign = analytic_campaign(truth, noise=model_noise, seed=int(noise["seed"]),
                                     start_table=nominal, name=f"analytic-{task.key}")
    else:
        with tempfile.TemporaryDirectory(prefix="avis_sweep_campaign_") as tmp:
            campaign = _load_campaign_files(task.data["campaign"], Path(tmp))
        if nominal is not None:
            campaign = replace(campaign, table=truth)
        truth = None  # unknown for a measured campaign
    result = identify(campaign, method=setup["method"], parameters=tuple(setup["parameters"]),
                      band=tuple(setup["band_hz"]), starts=int(setup["starts"]),
                      seed=int(setup["seed"]))
    metrics = task.outputs["metrics"]
    if "parameters" in metrics:
        for p in result.parameter_names:
            outputs[f"value.{p}"] = float(result.values[p])
            outputs[f"standard_error.{p}"] = float(result.standard_errors[p])
        if truth is not None:
            true = truth.parameters()
            errors = {p: result.values[p] / true[p] - 1.0 for p in result.parameter_names}
            for p, e in errors.items():
                outputs[f"error.{p}"] = float(e)
            worst = max(errors, key=lambda p: abs(errors[p]))
            outputs["max_abs_error"] = float(abs(errors[worst]))
            outputs["worst_parameter"] = worst
            inside = [abs(result.values[p] - true[p]) <= 2 * result.standard_errors[p]
                      for p in result.parameter_names]
            outputs["coverage_2se"] = float(np.mean(inside))
    if "fit" in metrics:
        outputs["reduced_chi2"] = float(result.reduced_chi2)
        outputs["eq4_error"] = float(result.eq4_error)
        outputs["n_warnings"] = len(result.warnings)
        outputs["fit_time_s"] = float(result.elapsed_s)


def _analytic_diagnose_campaign(truth, hidden, noise: Mapping, name: str):
    band = (0.5, 100.0)
    freqs = np.geomspace(band[0], band[1], int(noise["points"]))
    model = FrfModel(TableModel(truth, [dict(h) for h in hidden]), band)
    averages = int(noise["averages"])
    eps = float(noise["relative_error"])
    # the coherence whose H1 error has relative standard deviation eps per part
    coherence = 1.0 / (1.0 + 2 * averages * eps ** 2)
    rng = np.random.default_rng(int(noise["seed"]))
    tests = []
    for t in TABLE1_TESTS:
        H = model.frequency_response(freqs, dict(t.drive),
                                     Response(t.point, t.direction, "displacement"), level=1.0)
        g2 = np.full(freqs.shape, coherence)
        s = np.abs(H) * np.sqrt((1 - g2) / (2 * averages * g2))
        Hm = H + s * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape))
        tests.append(FrfTest(t.id, dict(t.drive), t.point, t.direction, "displacement", freqs,
                             Hm, g2, averages, 1.0))
    return Campaign(name, "TableModel FRFs with random error (avis sweep)", truth,
                    tuple(tests), None, {"measurement": {"band": list(band)}})


def diagnose_run(task, outputs: dict) -> None:
    """Diagnose the run's campaign; fill ``outputs`` (see the module docstring)."""

    setup, values = task.setup, task.assignment
    noise = {**setup["noise"], **{k[6:]: v for k, v in values.items() if k.startswith("noise.")}}
    hidden = [dict(h) for h in setup["hidden"]]
    for k, v in values.items():
        if k.startswith("hidden."):
            effect_id, _, param = k[7:].partition(".")
            for h in hidden:
                if h["id"] == effect_id:
                    h[param] = float(v)
    campaign_path = values.get("campaign", setup["campaign"])
    nominal, truth = _run_table(setup, values)
    if campaign_path == "analytic":
        campaign = _analytic_diagnose_campaign(truth, hidden, noise, f"analytic-{task.key}")
        model_table = nominal
    else:
        with tempfile.TemporaryDirectory(prefix="avis_sweep_campaign_") as tmp:
            campaign = _load_campaign_files(task.data["campaign"], Path(tmp))
        model_table = truth
    effects = None if setup["effects"] is None else list(setup["effects"])
    # one core per task: the sweep's workers are the parallelism (and a Dask worker's
    # process may not fork workers of its own)
    result = diagnose(campaign, table=model_table, effects=effects, pairs=bool(setup["pairs"]),
                      band=None if setup["band_hz"] is None else tuple(setup["band_hz"]),
                      criterion=setup["criterion"], jobs=1)
    outputs["verdict"] = result.verdict.kind
    outputs["effect"] = result.verdict.label
    if campaign_path == "analytic":
        wanted = sorted(h["id"] for h in hidden)
        named = sorted(result.best.effects) if (
            result.best is not None and result.verdict.kind.startswith("missing")) else []
        outputs["found"] = named == wanted
    outputs["chi2_before"] = float(result.nominal.chi2_per_point)
    outputs["chi2_after"] = (None if result.best is None
                             else float(result.best.chi2_per_point))
    if result.best is not None:
        for p in result.best.parameters:
            outputs[f"estimate.{p.effect}.{p.name}"] = float(p.value)
