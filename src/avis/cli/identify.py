"""``avis identify CAMPAIGN``: fit the paper's unknowns to a campaign (Table 1, Figs 4-7)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

NAME = "identify"
HELP = "fit the paper's unknowns to a campaign (Table 1, Figs 4-7)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("campaign", type=Path, help="campaign folder or its campaign.toml")
    parser.add_argument("--method", choices=["joint", "paper"], default="joint",
                        help="joint weighted least squares (default) or the paper's group-wise Eq. 4")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for identified_table.toml, result.json, the figures and the "
                             "identified plant's state space (plant_state_space.npz and .mat: "
                             "A, B, C, D with signal names, for controller design)")
    parser.add_argument("--json", action="store_true", help="print the machine-readable summary")
    parser.add_argument("--starts", type=int, default=4, help="number of starts (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the perturbed starts")
    parser.add_argument("--band", type=float, nargs=2, default=(2.5, 20.0), metavar=("F_LO", "F_HI"),
                        help="fitting band in Hz (default 2.5 20, the paper's)")
    parser.add_argument("--parameters", default=None,
                        help="comma-separated parameters to fit (default: the paper's 20 unknowns)")
    parser.add_argument("--free", default="",
                        help="comma-separated parameters to fit as well (e.g. m, or d2 to untie it "
                             "from d1)")
    parser.add_argument("--fix", default="",
                        help="comma-separated parameters to hold at the table's value")
    parser.add_argument("--no-ties", action="store_true",
                        help="do not tie d2 to d1 (the paper's assumption): hold d2 at its value")
    parser.add_argument("--table", type=Path, default=None, metavar="START.toml",
                        help="table description whose geometry is known and whose values start "
                             "the fit (default: the campaign's table, the reference table when it "
                             "names none)")
    parser.add_argument("--figures", default="1,5,8,12",
                        help="tests to draw as in the paper's Figures 4-7 (comma-separated ids; "
                             "'none' for no figures)")


def _names(text: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in text.split(",") if n.strip())


def run(args: argparse.Namespace) -> int:
    """Load, fit, print the report (or JSON), write the table and figures. Returns 0."""
    from avis.identification.campaign_io import load_campaign
    from avis.identification.fit import identify
    from avis.identification.table1 import IDENTIFIED_PARAMETERS
    from avis.physics import save_table
    from avis.physics.files import atomic_write_text, write_json

    campaign = load_campaign(args.campaign)
    if args.table is not None:
        campaign = with_start_table(campaign, args.table)
    parameters = (tuple(p.strip() for p in args.parameters.split(",") if p.strip())
                  if args.parameters else IDENTIFIED_PARAMETERS)
    result = identify(campaign, method=args.method, parameters=parameters,
                      free=_names(args.free), fix=_names(args.fix),
                      ties={} if args.no_ties else None,
                      band=tuple(args.band), starts=args.starts, seed=args.seed)
    written: dict[str, str] = {}
    if args.out is not None:
        from avis.identification.figures import write_figures

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        written["table"] = str(save_table(result.table, out / "identified_table.toml"))
        write_json(out / "result.json", result.to_dict())
        written["result"] = str(out / "result.json")
        atomic_write_text(out / "report.txt", result.report() + "\n")
        from avis.controllers.systems import save_plant_state_space
        from avis.physics import TableModel

        for suffix in (".npz", ".mat"):
            written[f"state_space{suffix}"] = str(save_plant_state_space(
                TableModel(result.table), out / f"plant_state_space{suffix}"))
        if args.figures.strip().lower() != "none":
            ids = tuple(i.strip() for i in args.figures.split(",") if i.strip())
            for key, path in write_figures(result, campaign, out / "figures", ids).items():
                written[f"figure_{key}"] = str(path)
    if args.json:
        print(json.dumps({**result.to_dict(), "written": written}, indent=2))
    else:
        print(result.report())
        for key, path in written.items():
            print(f"wrote {path}", file=sys.stderr)
        if "table" in written and result.trustworthy:
            print(f"build a plant FMU from it: avis build --table {written['table']}", file=sys.stderr)
    if not result.trustworthy:
        print("avis identify: the fit is not a valid identification: "
              + "; ".join(result.problems) + " (the files are written for inspection; "
              "check the campaign's units and tests, or widen the bounds)", file=sys.stderr)
        return 1
    return 0


def with_start_table(campaign, path: Path):
    """The campaign with the table description at ``path`` as its table (the known
    geometry and the start values of the fit); every name the tests use must exist in it."""
    from dataclasses import replace

    from avis.errors import IdentificationError
    from avis.physics import load_table

    table = load_table(path)
    known_points = set(table.point_names) | set(table.accelerometer_names) | set(table.actuator_names)
    problems = []
    for test in campaign.tests:
        unknown = sorted(set(test.drive) - set(table.actuator_names))
        if unknown:
            problems.append(f"test {test.id} drives {', '.join(unknown)}, not an actuator of "
                            f"{path} ({', '.join(table.actuator_names)})")
        if isinstance(test.point, str) and test.point not in known_points:
            problems.append(f"test {test.id} responds at {test.point!r}, not a point of {path}")
    if problems:
        raise IdentificationError(f"--table {path}: " + "; ".join(problems))
    return replace(campaign, table=table)
