"""Diagnose a misfit: a campaign measured on a table the rigid-body model cannot explain
(here a plant FMU built with an actuator reaction mass, hidden from the diagnosis):
compare says where the model fails, diagnose names the missing effect among the
candidates, adding it makes the misfit fall to the noise. docs/howto/diagnose-a-misfit.md
explains each step.

    python examples/diagnose_misfit.py [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

#: the effect the plant has and the model does not (the diagnosis does not see this)
HIDDEN = ("reaction_mass", {"m_a": 0.5, "k_a": 20000.0, "d_a": 20.0})
#: the candidates the diagnosis screens (the whole catalog takes ~30 s: docs/performance.md)
CANDIDATES = ("reaction_mass", "plate_mode", "sensor_highpass", "time_delay")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="folder for the files")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="avis_example_"))
    out.mkdir(parents=True, exist_ok=True)

    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.diagnosis.compare import compare_campaign
    from avis.diagnosis.diagnose import diagnose
    from avis.diagnosis.refit import add_effects
    from avis.harness.measure import MeasureOptions, measure_campaign
    from avis.identification.campaign_io import save_campaign
    from avis.physics import reference_table, save_table
    from avis.physics.effects import effects_to_table

    # 1. A campaign the nominal model cannot fit: measured on a plant with a hidden effect.
    hidden = save_table(effects_to_table(reference_table(), [HIDDEN]), out / "hidden.toml")
    plant = build_plant_fmu(hidden, out / "HiddenEffect.fmu")
    campaign, _ = measure_campaign(plant, options=MeasureOptions(duration_s=16.0, segment_s=4.0,
                                                                 sensor_noise=1e-3),
                                   name="hidden", progress=lambda line: None)
    save_campaign(campaign, out / "campaign")   # `avis compare out/campaign` works on it too

    # 2. Compare: the misfit per test in units of the measurement's standard deviation.
    import time

    started = time.perf_counter()
    comparison = compare_campaign(campaign)
    print(comparison.summary())

    # 3. Diagnose: which effect of the catalog explains the misfit?
    #    (`avis diagnose out/campaign --effect ...` on the command line; default: all)
    diagnosis = diagnose(campaign, effects=list(CANDIDATES), pairs=False)
    print(diagnosis.summary())
    print(f"(compare and diagnose: {time.perf_counter() - started:.1f} s)")

    # 4. Add what was found: refit with it, the misfit falls; write the table (and FMU).
    if diagnosis.best is None or not diagnosis.verdict.kind.startswith("missing"):
        print("no missing effect found", file=sys.stderr)
        return 1
    refit = add_effects(campaign, diagnosis.best.label.split(" + "))
    table = refit.write_table(out / "table_with_effect.toml")
    print(f"added {diagnosis.best.label}: chi-square per residual "
          f"{diagnosis.nominal.chi2_per_point:.4g} -> {refit.final.chi2_per_point:.4g}; "
          f"fitted {', '.join(p.text() for p in refit.final.parameters)}; wrote {table}")
    found = diagnosis.best.label == HIDDEN[0]
    return 0 if found and refit.final.chi2_per_point < 2.0 else 1


if __name__ == "__main__":
    sys.exit(main())
