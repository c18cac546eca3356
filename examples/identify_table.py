"""Identify a table: measure the twelve Table 1 tests on a plant (here an FMU built from a
'real' table whose stiffness, damping and one force constant differ from the reference),
fit the paper's unknowns starting from the reference table, and get the identified table,
its FMU and its state space. docs/howto/identify-a-table.md explains each step.

    python examples/identify_table.py [--out DIR] [--duration 16]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

#: the 'real' table: what the identification must find (unknown to the fit)
TRUTH = {"ks": 12200.0, "d3": 320.0, "e3": 6.7, "kt": 35000.0}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="folder for the files")
    parser.add_argument("--duration", type=float, default=16.0,
                        help="record per test, s (default 16; avis measure uses 64)")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="avis_example_"))
    out.mkdir(parents=True, exist_ok=True)

    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.controllers.systems import save_plant_state_space
    from avis.harness.measure import MeasureOptions, measure_campaign
    from avis.identification.campaign_io import load_campaign, save_campaign
    from avis.identification.fit import identify
    from avis.physics import TableModel, reference_table, save_table

    # 1. The plant under test. On a real table this step is the measurement itself; the
    #    campaign format (docs/campaign-format.md) takes CSV or UFF 58 FRFs from any analyser.
    truth = reference_table().with_parameters(TRUTH)
    plant = build_plant_fmu(save_table(truth, out / "truth.toml"), out / "RealTable.fmu")

    # 2. Measure: the twelve actuator-drive tests by co-simulation. The campaign's table is
    #    the nominal (reference) table, not the one inside the FMU: the fit must not start
    #    from the answer. `avis measure OUT --fmu RealTable.fmu [--table START.toml]`.
    options = MeasureOptions(duration_s=args.duration, segment_s=4.0, sensor_noise=1e-3)
    campaign, _ = measure_campaign(plant, options=options, name="real_table",
                                   progress=lambda line: print("  " + line))
    save_campaign(campaign, out / "campaign")
    campaign = load_campaign(out / "campaign")
    print(f"campaign: {len(campaign.tests)} tests, model table {campaign.table.name!r}, "
          f"measured {campaign.extra['measurement']['plant_table']!r}")

    # 3. Fit the paper's unknowns from the campaign's table (`avis identify campaign --out
    #    fit [--table START.toml]`), then look at the standard errors and warnings.
    result = identify(campaign, method="joint", starts=1)
    print(result.report())
    worst = 0.0
    for name, value in TRUTH.items():
        error = 100 * (result.values[name] / value - 1)
        worst = max(worst, abs(error))
        print(f"  {name}: identified {result.values[name]:.5g}, truth {value:.5g} ({error:+.2f} %)")

    # 4. Use it: the identified table (for `avis build --table`), its FMU and the plant
    #    state space for controller design (`avis state-space --table ... --out plant.mat`).
    table_path = save_table(result.table, out / "identified_table.toml")
    build_plant_fmu(table_path, out / "IdentifiedTable.fmu")
    save_plant_state_space(TableModel(result.table), out / "plant_state_space.mat")
    print(f"wrote {table_path}, {out / 'IdentifiedTable.fmu'}, {out / 'plant_state_space.mat'}")
    return 0 if worst < 2.0 else 1


if __name__ == "__main__":
    sys.exit(main())
