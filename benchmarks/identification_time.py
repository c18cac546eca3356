#!/usr/bin/env python3
"""Wall time of an identification campaign: `avis measure` + `avis identify` (issue 4).

Phases, each timed by wall clock (``time.perf_counter``) around one Python API call:

* *measure*: :func:`avis.harness.measure.measure_campaign` on the reference
  plant FMU, the twelve tests of Table 1 with the default ``MeasureOptions()`` (what
  ``avis measure`` runs: 2 s settling + 64 s record per test at a 1 ms step, H1 by Welch
  averaging of 8 s segments, no noise). The FMU is built beforehand (not timed).
* *identify, joint*: :func:`avis.identification.fit.identify`, ``method="joint"``, four
  starts (the default), the first 30 % off the truth, alternately up and down, as in
  tests/test_identify_cosimulated.py. Includes the covariance, the identifiability
  analysis and the result object.
* *identify, paper*: the same with ``method="paper"``, one start.

Each phase is repeated ``--repeat`` times (the identifications on the first campaign);
the best and the worst are given because the machine is shared. As a check the script
prints the worst parameter error of each fit (it must stay below 0.5 % for the joint fit).

Usage::

    .venv/bin/python benchmarks/identification_time.py
    .venv/bin/python benchmarks/identification_time.py --repeat 3 --write-doc docs/performance.md
"""

from __future__ import annotations

import argparse
import shlex
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from _common import load_average, machine_info, update_doc

SECTION = "## Identification campaign (issue 4)"


@dataclass
class Phase:
    """Wall times (s) of the repeats of one phase, and what it produced."""

    name: str
    seconds: list[float] = field(default_factory=list)
    detail: str = ""

    @property
    def best(self) -> float:
        return min(self.seconds)

    @property
    def worst(self) -> float:
        return max(self.seconds)


def timed(phase: Phase, run: Callable[[], object]) -> object:
    t0 = time.perf_counter()
    out = run()
    phase.seconds.append(time.perf_counter() - t0)
    return out


def worst_error(result, true: dict[str, float]) -> tuple[str, float]:
    errors = {n: result.values[n] / true[n] - 1.0 for n in result.parameter_names}
    name = max(errors, key=lambda n: abs(errors[n]))
    return name, errors[name]


def run_benchmark(repeat: int, log: Callable[[str], None]) -> list[Phase]:
    from avis.build_scripts.build_plant import build_plant_fmu
    from avis.harness.measure import MeasureOptions, measure_campaign
    from avis.identification.fit import identify
    from avis.identification.table1 import IDENTIFIED_PARAMETERS
    from avis.physics import reference_table

    true = reference_table().parameters()
    start = {n: true[n] * (1.3 if k % 2 == 0 else 0.7) for k, n in enumerate(IDENTIFIED_PARAMETERS)}
    measure = Phase("measure (12 tests, default options)")
    joint = Phase("identify, joint (4 starts)")
    paper = Phase("identify, paper (1 start)")
    with tempfile.TemporaryDirectory(prefix="avis_bench_") as tmp:
        fmu = build_plant_fmu(None, Path(tmp) / "IsolationTable.fmu")
        campaign = None
        for k in range(repeat):
            measured, _ = timed(measure, lambda: measure_campaign(fmu, None, MeasureOptions(),
                                                                  progress=lambda s: None))
            campaign = campaign or measured
            log(f"measure {k + 1}/{repeat}: {measure.seconds[-1]:.1f} s")
    points = sum(int(((t.frequency_hz >= 2.5) & (t.frequency_hz <= 20.0)).sum()) for t in campaign.tests)
    measure.detail = (f"{len(campaign.tests)} tests x 66 s simulated at 1 ms "
                      f"({measure.best / len(campaign.tests):.2f} s per test), "
                      f"{campaign.tests[0].averages} averages; {points} points in 2.5-20 Hz")
    for phase, kwargs in ((joint, dict(method="joint", starts=4, seed=0)),
                          (paper, dict(method="paper", starts=1))):
        for k in range(repeat):
            result = timed(phase, lambda: identify(campaign, start=start, **kwargs))
            log(f"{phase.name} {k + 1}/{repeat}: {phase.seconds[-1]:.1f} s")
        name, error = worst_error(result, true)
        phase.detail = f"worst parameter error {name} {100 * error:+.2f} %"
        if result.method == "paper":
            phase.detail += f", {result.starts[0].n_evaluations} model evaluations"
    return [measure, joint, paper]


def table(phases: Sequence[Phase]) -> str:
    total_best = phases[0].best + phases[1].best
    total_worst = phases[0].worst + phases[1].worst
    rows = ["| phase | wall time, best (s) | worst (s) | notes |", "| --- | ---: | ---: | --- |"]
    rows += [f"| {p.name} | {p.best:.1f} | {p.worst:.1f} | {p.detail} |" for p in phases]
    rows.append(f"| **measure + identify (joint)** | **{total_best:.1f}** | {total_worst:.1f} | "
                f"`avis measure` then `avis identify` |")
    return "\n".join(rows)


def markdown_section(phases: Sequence[Phase], machine: dict[str, str], command: str,
                     repeat: int) -> str:
    m = machine
    return f"""{SECTION}

Wall time of the twelve Table 1 tests measured by co-simulation of the reference plant
FMU and identified from them (starts 30 % off the truth); best and worst of {repeat}
run(s) per phase; written by `benchmarks/identification_time.py` (its docstring says
exactly what is timed).

Command: `{command}`

Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs, {m['os']}; Python {m['python']}, numpy
{m['numpy']}, scipy {m['scipy']}, fmpy {m['fmpy']}, pythonfmu {m['pythonfmu']}; {m['date']};
1-minute load average {m['load_average']}.

{table(phases)}

The measurement is the co-simulation (66,000 steps per test through the plant FMU and the
avis master); the identification is cheap beside it because the
fitting model is a batched 6 x 6 solve per frequency grid (docs/identification.md).
"""


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=1, help="runs per phase (best and worst kept)")
    parser.add_argument("--write-doc", type=Path, metavar="MD",
                        help="replace (or append) the issue 4 section of this Markdown file")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    argv_used = sys.argv[1:] if argv is None else list(argv)
    command = " ".join([".venv/bin/python", "benchmarks/identification_time.py",
                        *map(shlex.quote, argv_used)])
    machine = machine_info(("numpy", "scipy", "fmpy", "pythonfmu"))
    phases = run_benchmark(args.repeat, lambda s: print(s, flush=True))
    machine["load_average"] += f" at start, {load_average()} at end"
    print()
    print(table(phases))
    if args.write_doc:
        update_doc(args.write_doc, markdown_section(phases, machine, command, args.repeat), SECTION)
        print(f"wrote the issue 4 section of {args.write_doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
