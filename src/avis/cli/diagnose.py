"""``avis diagnose CAMPAIGN``: rank missing effects, add them, write the HTML report.

Outputs in ``--out`` (default ``out/diagnose``): ``diagnose.html`` (one self-contained
file), ``diagnosis.json``, the PNG figures, and with ``--add``: ``table_with_effects.toml``
and ``IsolationTable_with_effects.fmu`` (rebuilt plant).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "diagnose"
HELP = "find the missing physical effect: rank catalog effects, --add to refit"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("campaign", type=Path, metavar="CAMPAIGN",
                        help="campaign folder or campaign.toml")
    parser.add_argument("--table", type=Path, default=None,
                        help="table description of the model (default: the campaign's)")
    parser.add_argument("--add", action="append", default=[], metavar="EFFECT",
                        help="add this effect and refit (repeatable, in order; options as "
                             "misalignment[target=external]); writes the updated table and FMU")
    parser.add_argument("--effect", action="append", default=[], metavar="FILE.py:CLASS",
                        help="a user effect to include among the candidates (repeatable)")
    parser.add_argument("--band", type=float, nargs=2, default=None, metavar=("F_LO", "F_HI"),
                        help="frequency band, Hz (default: the campaign's)")
    parser.add_argument("--criterion", choices=("bic", "aic"), default="bic",
                        help="information criterion (default: %(default)s)")
    parser.add_argument("--no-pairs", action="store_true", help="do not try pairs of effects")
    parser.add_argument("--out", type=Path, default=Path("out/diagnose"),
                        help="output folder (default: %(default)s)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")



def run(args: argparse.Namespace) -> int:
    from avis.identification.campaign_io import load_campaign
    from avis.physics import load_table
    from avis.physics.effects import available_effects, load_effect
    from avis.diagnosis.diagnose import diagnose
    from avis.diagnosis.refit import add_effects
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.diagnosis.report import write_diagnosis_report

    campaign = load_campaign(args.campaign)
    table = campaign.table if args.table is None else load_table(args.table)
    user = [load_effect(spec, register=True) for spec in args.effect]
    band = tuple(args.band) if args.band else None
    out = Path(args.out)
    extra: dict[str, str] = {}
    diagnosis = refit = None
    if args.add:
        refit = add_effects(campaign, args.add, table=table, band=band)
        table_path = refit.write_table(out / "table_with_effects.toml")
        extra["table"] = str(table_path)
        if all(e in available_effects() for e in refit.final.effects):
            fmu = build_plant_fmu(table_path, out / "IsolationTable_with_effects.fmu")
            extra["fmu"] = str(fmu)
        else:
            extra["fmu"] = "not built: user effects cannot be built into the plant FMU yet"
    else:
        effects = list(available_effects().values()) + user
        diagnosis = diagnose(campaign, table=table, effects=effects, band=band,
                             criterion=args.criterion, pairs=not args.no_pairs)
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
