#!/usr/bin/env python3
"""Wall and CPU time of ``avis diagnose`` for 12-test campaigns with the full catalog
(issues 5 and 8).

Timed: :func:`avis.diagnosis.diagnose.diagnose` with every default (the catalog with
its variants, the held table parameters as candidates, pairs allowed), best of
``--repeat`` runs, on

* a campaign measured by co-simulation on the reference table with one hidden catalog
  effect (``--effect``, default reaction_mass; seed ``--seed``): the twelve Table 1
  tests at one level, 24 s records, 8 s segments (797 points each in 0.5-100 Hz),
  accelerometer noise (the measurement is not timed; friction is not tried: one level);
* and each saved campaign folder given with ``--campaign`` (e.g. one of the independent
  truth model's, tests/truth: a table 3 % off Table 1, twelve tests at 0.25 Hz, and for
  the time-domain classes three tests repeated at 0.3 V).

Each campaign is timed on every worker count of ``--jobs`` (default 1 and 2), and the
diagnoses are compared: they must be the same, number for number. The goal is under
60 s for a 12-test campaign on a 2-core machine. The CPU time is the process's and its
workers': on a shared machine the wall time also counts the others' share of the
cores, so both are written, with the load average.

Usage::

    .venv/bin/python benchmarks/diagnose_time.py
    .venv/bin/python benchmarks/diagnose_time.py --campaign out/dev/s1/campaigns/actuator_lag_1 \\
        --write-doc docs/performance.md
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

HEADING = "## Diagnosis (issues 5 and 8)"


def _timed(campaign, repeat: int, jobs: int):
    """Best and worst wall time, the CPU time of the best run (this process and its
    workers) and the result, of ``repeat`` diagnoses on ``jobs`` workers."""
    from avis.diagnosis.diagnose import diagnose

    runs, result = [], None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), os.times()
        result = diagnose(campaign, jobs=jobs)
        c1 = os.times()
        cpu = sum(getattr(c1, k) - getattr(c0, k) for k in
                  ("user", "system", "children_user", "children_system"))
        runs.append((time.perf_counter() - t0, cpu))
    best = min(runs)
    return best[0], max(runs)[0], best[1], result


def _numbers(result) -> str:
    """The diagnosis as JSON without its elapsed time (to compare runs)."""
    import json

    out = result.to_dict()
    out.pop("elapsed_s", None)
    return json.dumps(out, sort_keys=True, default=str)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--effect", default="reaction_mass")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--campaign", type=Path, action="append", default=[],
                        help="a saved campaign folder to time as well (repeatable)")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--jobs", default="1,2",
                        help="worker counts to time, comma-separated (default: %(default)s)")
    parser.add_argument("--write-doc", type=Path, default=None)
    args = parser.parse_args(argv)

    from avis.harness.hidden_effect import HiddenEffectOptions, hidden_effect_campaign
    from avis.identification.campaign_io import load_campaign

    cases = [(f"co-simulated, hidden {args.effect}, seed {args.seed}",
              hidden_effect_campaign(args.effect, args.seed, HiddenEffectOptions(repeat_levels_v=())))]
    cases += [(f"`{folder}`", load_campaign(folder)) for folder in args.campaign]
    jobs = [int(j) for j in args.jobs.split(",")]
    load_before = os.getloadavg()
    rows = []
    for label, campaign in cases:
        timed = {j: _timed(campaign, args.repeat, j) for j in jobs}
        result = timed[jobs[0]][3]
        n_points = sum(len(t.frequency_hz) for t in campaign.tests)
        same = all(_numbers(timed[j][3]) == _numbers(result) for j in jobs)
        walls = " | ".join(f"{timed[j][0]:.1f} ({timed[j][1]:.1f})" for j in jobs)
        cpus = " | ".join(f"{timed[j][2]:.1f}" for j in jobs)
        rows.append(f"| {label} | {len(campaign.tests)} tests, {n_points} points | "
                    f"{len(result.ranking)} | {walls} | {cpus} | {'yes' if same else '**no**'} | "
                    f"{result.verdict.kind}: {result.verdict.label} |")
        print(rows[-1], flush=True)
    load_after = os.getloadavg()
    extra = "".join(f" --campaign {folder}" for folder in args.campaign)
    lines = [
        HEADING, "",
        "`diagnose` with every default (catalog and variants, held table parameters, pairs); "
        "the measurement is not timed. Written by `benchmarks/diagnose_time.py` (its "
        "docstring says what is timed).", "",
        f"Command: `.venv/bin/python benchmarks/diagnose_time.py --repeat {args.repeat} "
        f"--jobs {args.jobs}{extra} --write-doc docs/performance.md`", "",
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
        f"{platform.system()} {platform.release()}; load average {load_before[0]:.2f} before, "
        f"{load_after[0]:.2f} after (other processes shared the cores); "
        f"{_dt.date.today().isoformat()}.", "",
        "| campaign | size | candidates ranked | "
        + " | ".join(f"wall, {j} job{'s' * (j > 1)}: best (worst), s" for j in jobs) + " | "
        + " | ".join(f"CPU, {j} job{'s' * (j > 1)}, s" for j in jobs)
        + " | same numbers | verdict |",
        "| --- | --- | --- | " + "--- | " * (2 * len(jobs)) + "--- | --- |",
        *rows, "",
        "Jobs: worker processes (`diagnose(jobs=...)`, `avis diagnose --jobs`; the default "
        "is every core). CPU: this process and its workers. Same numbers: every job count "
        "gave the same diagnosis, JSON for JSON (elapsed time aside). The screens and refits "
        "that depend only on the fit they build on run on the workers "
        "(`avis/diagnosis/workers.py`); the decisions between them, the nominal fit and the "
        "report stay in the diagnosing process.", "",
        "Goal: under 60 s for a 12-test campaign. Where the time goes: the nominal refit "
        "(20 parameters), one screening fit per candidate from its best three starts (each "
        "start costs one evaluation; effect parameters only, residual projected off the "
        "nominal Jacobian), a few free iterations of the six most promising, full refits "
        "of the best three, and pairs when the best single leaves chi-square above 1.15 per "
        "residual (every other candidate screened on top of it; a dissipation beside a first "
        "member with a damping of its own screened a second time, both members free). A "
        "base frame's screening ranks two families of starts (the grid's 250, and up to "
        "180 bouncing and swaying at the misfit's peaks ahead of the grid's), moves each "
        "family's best six along its mode families (line scans, then a pattern search: "
        "about two hundred evaluations each) and fits each family's best three. An "
        "evaluation is the "
        "model's frequency response for every test on the thinned grid: in a fit, the "
        "stacked solve of each test (the resolvent kept per model and grid); where "
        "it only ranks a start (the projected chi-square), "
        "every test at once from the model's modal form (one eigen-decomposition; the "
        "stacked solve where its eigenvectors are ill-conditioned; the benchmark "
        "`benchmarks/frequency_responses.py` below). The sensor rows, drive weights and "
        "signal factors are kept per model, "
        "the table and its rigid system per set of nominal values. OpenBLAS runs "
        "single-threaded inside (its threads made the small solves up to 10x slower on "
        "this machine, see `avis/diagnosis/blas_threads.py`). Friction costs most per "
        "evaluation (an equivalent linearisation solved per test and drive level).", "",
    ]
    text = "\n".join(lines)
    print(text)
    if args.write_doc:
        doc = args.write_doc.read_text(encoding="utf-8") if args.write_doc.exists() else "# Performance\n"
        old = re.compile(r"## Diagnosis \(issues? 5[^)]*\).*?(?=\n## |\Z)", re.S)
        if old.search(doc):
            doc = old.sub(lambda _: text.rstrip() + "\n", doc, count=1)
        else:
            doc = doc.rstrip() + "\n\n" + text
        args.write_doc.write_text(doc, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
