#!/usr/bin/env python3
"""Wall time of ``avis diagnose`` for a 12-test campaign with the full catalog (issue 5).

A campaign is measured by co-simulation on the reference table with one hidden effect
(``--effect``, default reaction_mass; seed ``--seed``): the twelve Table 1 tests only,
24 s records, 8 s segments (797 points each in 0.5-100 Hz), accelerometer noise. What
is timed: :func:`avis.diagnosis.diagnose` on it with every catalog effect (11 effects,
misalignment once per actuator and for the external accelerometer: 19 candidates),
pairs allowed, best and worst of ``--repeat`` runs. The measurement is not timed.
The goal is under 60 s on a 2-core machine.

Usage::

    .venv/bin/python benchmarks/diagnose_time.py
    .venv/bin/python benchmarks/diagnose_time.py --write-doc docs/performance.md
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import re
import sys
import time
from pathlib import Path

HEADING = "## Diagnosis (issue 5)"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--effect", default="reaction_mass")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--write-doc", type=Path, default=None)
    args = parser.parse_args(argv)

    from avis.diagnosis import diagnose as diagnose_module
    from avis.harness.hidden_effect import HiddenEffectOptions, hidden_effect_campaign

    campaign = hidden_effect_campaign(args.effect, args.seed, HiddenEffectOptions(repeat_levels_v=()))
    times, result = [], None
    load_before = os.getloadavg()
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        result = diagnose_module.diagnose(campaign)
        times.append(time.perf_counter() - t0)
    load_after = os.getloadavg()
    n_points = sum(len(t.frequency_hz) for t in campaign.tests)
    lines = [
        HEADING, "",
        f"`diagnose` of a co-simulated 12-test campaign ({n_points} points in 0.5-100 Hz, hidden "
        f"effect {args.effect}, seed {args.seed}) with the full catalog ({len(result.ranking)} "
        "candidates ranked, pairs allowed); the measurement is not timed. Written by "
        "`benchmarks/diagnose_time.py` (its docstring says what is timed).", "",
        f"Command: `.venv/bin/python benchmarks/diagnose_time.py --repeat {args.repeat} "
        "--write-doc docs/performance.md`", "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"{platform.system()} {platform.release()}; load average {load_before[0]:.2f} before, "
        f"{load_after[0]:.2f} after; {_dt.date.today().isoformat()}.", "",
        "| runs | best (s) | worst (s) | goal | verdict |", "| --- | --- | --- | --- | --- |",
        f"| {args.repeat} | {min(times):.1f} | {max(times):.1f} | < 60 s | {result.verdict.kind}: "
        f"{result.verdict.label} |", "",
        "Where the time goes: the nominal refit (20 parameters), one screening fit per candidate "
        "and start (effect parameters only, residual projected off the nominal Jacobian; once "
        "more from the table's own values), full refits of the best three, pairs when the best single leaves "
        "chi-square above 1.5 per residual. OpenBLAS runs single-threaded inside (its threads "
        "made the small solves up to 10x slower on this machine, see "
        "`avis/diagnosis/blas_threads.py`). Friction costs most per evaluation (an equivalent "
        "linearisation solved per test and drive level).", "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write_doc:
        doc = args.write_doc.read_text(encoding="utf-8") if args.write_doc.exists() else "# Performance\n"
        if HEADING in doc:
            doc = re.sub(re.escape(HEADING) + r".*?(?=\n## |\Z)", text.rstrip() + "\n", doc, flags=re.S)
        else:
            doc = doc.rstrip() + "\n\n" + text
        args.write_doc.write_text(doc, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
