"""``avis diagnose CAMPAIGN``: rank missing effects, add them, write the HTML report.

Outputs in ``--out`` (default ``out/diagnose``): ``diagnose.html`` (one self-contained
file), ``diagnosis.json``, the PNG figures, and with ``--add``: ``table_with_effects.toml``
and ``IsolationTable_with_effects.fmu`` (rebuilt plant; an effect loaded from a user's
file cannot be built into the plant FMU, which then says so, and the report and the
refitted table are written all the same).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "diagnose"
HELP = "find the missing physical effect: rank catalog effects, --add to refit"


def _names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("campaign", type=Path, metavar="CAMPAIGN",
                        help="campaign folder or campaign.toml")
    parser.add_argument("--table", type=Path, default=None,
                        help="table description of the model (default: the campaign's)")
    parser.add_argument("--add", action="append", default=[], metavar="EFFECT",
                        help="add this effect and refit (repeatable, in order; options as "
                             "misalignment[target=external]; a user effect by its id with "
                             "--effect, or as FILE.py:CLASS); writes the updated table and FMU")
    parser.add_argument("--effect", action="append", default=[], metavar="FILE.py:CLASS",
                        help="a user effect: among the candidates, and known by its id to --add "
                             "(repeatable)")
    parser.add_argument("--free", default="", metavar="NAMES",
                        help="comma-separated parameters to fit besides the paper's unknowns "
                             "(e.g. m or d2; a tied parameter named here is fitted on its own)")
    parser.add_argument("--fix", default="", metavar="NAMES",
                        help="comma-separated parameters to hold at the table's values "
                             "(e.g. e1,e2,e3,e4,e5,e6,e7,e8 for calibrated force constants)")
    parser.add_argument("--no-ties", action="store_true",
                        help="do not tie d2 to d1 (the paper's assumption); d2 is then held "
                             "unless --free names it")
    parser.add_argument("--no-parameters", action="store_true",
                        help="do not rank the held table parameters (mass, L1..L5) as candidates")
    parser.add_argument("--band", type=float, nargs=2, default=None, metavar=("F_LO", "F_HI"),
                        help="frequency band, Hz (default: the campaign's)")
    parser.add_argument("--criterion", choices=("bic", "aic"), default="bic",
                        help="information criterion (default: %(default)s)")
    parser.add_argument("--no-pairs", action="store_true", help="do not try pairs of effects")
    parser.add_argument("--out", type=Path, default=Path("out/diagnose"),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--jobs", type=_positive, default=None, metavar="N",
                        help="worker processes for the independent fits (default: the "
                             "AVIS_JOBS environment variable, else every core this process "
                             "may use); the result does not depend on it")


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _buildable(effect) -> bool:
    """Effects the plant FMU can model: the catalog's own (the FMU embeds avis.physics
    only) and the table parameters, which the refit writes into the table's values."""
    module = type(effect).__module__
    return module.startswith("avis.physics.effects") or module.startswith("avis.diagnosis.parameters")


def run(args: argparse.Namespace) -> int:
    from avis.identification.campaign_io import load_campaign
    from avis.physics import load_table
    from avis.physics.effects import load_effect
    from avis.errors import InputError, RunError
    from avis.diagnosis.diagnose import diagnose
    from avis.diagnosis.refit import add_effects
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.diagnosis.report import write_diagnosis_report

    campaign = load_campaign(args.campaign)
    table = campaign.table if args.table is None else load_table(args.table)
    user = [load_effect(spec, register=True) for spec in args.effect]
    band = tuple(args.band) if args.band else None
    fit = dict(free=_names(args.free), fix=_names(args.fix), ties={} if args.no_ties else None)
    out = Path(args.out)
    extra: dict[str, str] = {}
    diagnosis = refit = None
    if args.add:
        by_id = {e.id: e for e in user}
        specs = [by_id.get(spec, spec) for spec in args.add]
        refit = add_effects(campaign, specs, table=table, band=band, **fit)
        table_path = refit.write_table(out / "table_with_effects.toml")
        extra["table"] = str(table_path)
        foreign = [e.id for e, _ in refit.final.effect_entries if not _buildable(e)]
        if foreign:
            extra["fmu"] = (f"not built: {', '.join(foreign)} is a user effect (loaded from a file), "
                            "which the plant FMU cannot embed (it carries only avis's own "
                            "physics); the refitted table lists it, for avis's Python model")
        else:
            try:
                fmu = build_plant_fmu(table_path, out / "IsolationTable_with_effects.fmu")
                extra["fmu"] = str(fmu)
            except (InputError, RunError) as exc:
                extra["fmu"] = f"not built: {exc}"
    else:
        # the user's effects are registered (load_effect(register=True)): the catalog
        # now lists them beside its own
        diagnosis = diagnose(campaign, table=table, effects=None, band=band,
                             criterion=args.criterion, pairs=not args.no_pairs,
                             uncertain=not args.no_parameters, jobs=args.jobs, **fit)
    title = f"avis diagnose: {campaign.name} vs {table.name}"
    files = write_diagnosis_report(out, title, diagnosis, refit, extra)
    result = (diagnosis or refit).to_dict()
    result["files"] = {**{k: str(v) for k, v in files.items()}, **extra}
    (out / "diagnosis.json").write_text(json.dumps(result, indent=2))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print((diagnosis or refit).summary())
        for k, v in extra.items():
            print(f"{k}: {v}")
        print(f"report: {files['html']}")
    return 0
