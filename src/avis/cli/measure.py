"""``avis measure``: the twelve Table 1 actuator-drive tests on a plant FMU, as a campaign."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from avis.errors import MeasureError
from avis.harness.measure_options import GroundNoise, MeasureOptions

NAME = "measure"
HELP = "run the twelve Table 1 actuator-drive tests on a plant FMU, write a campaign"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    d = MeasureOptions()
    g = GroundNoise()
    parser.add_argument("out_dir", type=Path, metavar="OUT_DIR", help="campaign folder to write")
    parser.add_argument("--fmu", type=Path, default=Path("dist/IsolationTable.fmu"),
                        help="plant FMU (default: %(default)s)")
    parser.add_argument("--tests", default=None,
                        help="comma-separated Table 1 test ids (default: all twelve)")
    parser.add_argument("--duration", type=float, default=d.duration_s,
                        help="record length used for the estimate, s (default: %(default)s)")
    parser.add_argument("--settle", type=float, default=d.settle_s,
                        help="start transient dropped, s (default: %(default)s)")
    parser.add_argument("--step", type=float, default=d.step_s,
                        help="communication step, s (default: %(default)s)")
    parser.add_argument("--level", type=float, default=d.drive_rms_v,
                        help="drive rms voltage, V (default: %(default)s)")
    parser.add_argument("--band", type=float, nargs=2, default=list(d.band), metavar=("F_LO", "F_HI"),
                        help="drive band, Hz (default: %(default)s)")
    parser.add_argument("--segment", type=float, default=d.segment_s,
                        help="Welch segment, s (default: %(default)s)")
    parser.add_argument("--sensor-noise", type=float, default=0.0,
                        help="white accelerometer noise, m/s^2 rms (default: 0)")
    parser.add_argument("--ground-noise", type=float, default=0.0, metavar="RMS_M",
                        help=f"random base displacement rms per axis, m (default: 0; "
                             f"{g.rms_m:g} gives coherence < 0.9 under 3 Hz at 1 V)")
    parser.add_argument("--ground-band", type=float, nargs=2, default=[g.f_lo, g.f_hi],
                        metavar=("F_LO", "F_HI"), help="ground motion band, Hz (default: %(default)s)")
    parser.add_argument("--conditioner-highpass", type=float, default=None, metavar="HZ",
                        help="model the conditioner's 2nd-order high-pass at HZ (default: ideal)")
    parser.add_argument("--seed", type=int, default=d.seed, help="random seed (default: %(default)s)")
    parser.add_argument("--uff", action="store_true", help="write the FRFs as UFF 58 files (default: CSV)")
    parser.add_argument("--timeseries", action="store_true",
                        help="write the time series instead of FRFs (avis re-estimates on load)")
    parser.add_argument("--name", default="measured", help="campaign name")
    parser.add_argument("--table", type=Path, default=None,
                        help="the campaign's model table: known geometry and start values of a "
                             "later fit (default: the reference table). The table inside the FMU "
                             "is only recorded in [measurement], never handed to the fit")
    parser.add_argument("--json", action="store_true", help="print a machine-readable summary")


def run(args: argparse.Namespace) -> int:
    from avis.harness.measure import coherence_summary, measure_campaign
    from avis.identification.campaign_io import save_campaign
    from avis.identification.table1 import TABLE1_TESTS

    tests = TABLE1_TESTS
    if args.tests:
        wanted = [s.strip() for s in args.tests.split(",") if s.strip()]
        known = {t.id: t for t in TABLE1_TESTS}
        missing = [w for w in wanted if w not in known]
        if missing:
            raise MeasureError([f"unknown test id(s) {', '.join(missing)} (Table 1 has 1..12)"])
        tests = tuple(known[w] for w in wanted)
    ground = None
    if args.ground_noise > 0:
        ground = GroundNoise(args.ground_noise, args.ground_band[0], args.ground_band[1])
    options = MeasureOptions(duration_s=args.duration, settle_s=args.settle, step_s=args.step,
                             drive_rms_v=args.level, band=tuple(args.band),
                             sensor_noise=args.sensor_noise, ground_noise=ground,
                             segment_s=args.segment,
                             conditioner_highpass_hz=args.conditioner_highpass,
                             seed=args.seed, keep_timeseries=args.timeseries)
    model_table = None
    if args.table is not None:
        from avis.physics import load_table

        model_table = load_table(args.table)
    quiet = (lambda s: None) if args.json else None
    campaign, series = measure_campaign(args.fmu, tests, options, name=args.name, progress=quiet,
                                        model_table=model_table)
    path = save_campaign(campaign, args.out_dir, data_format="uff" if args.uff else "csv",
                         timeseries=series if args.timeseries else None)
    if args.json:
        print(json.dumps({"campaign": str(path), "tests": [
            {"id": t.id, "points": int(t.frequency_hz.size), "averages": t.averages,
             "coherence_2p5_20_hz": coherence_summary(t.frequency_hz, t.coherence)}
            for t in campaign.tests], "measurement": campaign.extra["measurement"]}))
    else:
        print(f"wrote {path}")
    return 0
