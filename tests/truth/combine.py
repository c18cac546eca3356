"""Per-class success over several scored seeds (the score.json files that
``python -m tests.truth.score --out DIR`` writes), with every miss and what avis said.

    python -m tests.truth.combine out/heldout/s10 out/heldout/s11 ...
    python -m tests.truth.combine --times out/heldout/s10 ...   # and the diagnose times

``--times`` adds the time of each ``avis diagnose`` (the score's ``diagnose_s``: the
whole command, its report and figures included) per class and campaign size (the
number of tests, read from the campaign folder's campaign.toml), against the issue's
60 s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tomllib
from pathlib import Path

from .campaigns import CLASSES


#: the diagnose time the issue asks a 12-test campaign to stay under (s)
GOAL_S = 60.0


def load(folders: list[Path]) -> list[dict]:
    rows = []
    for folder in folders:
        path = folder / "score.json"
        if not path.exists():
            raise SystemExit(f"{path}: not found (run tests.truth.score --out {folder} first)")
        seed = folder.name
        for r in json.loads(path.read_text()):
            toml = folder / "campaigns" / r["campaign"] / "campaign.toml" if "campaign" in r else None
            n_tests = (len(tomllib.loads(toml.read_text(encoding="utf-8")).get("test", []))
                       if toml is not None and toml.exists() else None)
            rows.append({**r, "seed": seed, "n_tests": n_tests})
    return rows


def times_table(rows: list[dict], goal_s: float = GOAL_S) -> str:
    """Median, largest and the number over ``goal_s`` of the diagnose times, per campaign
    size and class (rows without a time, e.g. an error, are left out)."""
    timed = [r for r in rows if isinstance(r.get("diagnose_s"), (int, float))]
    lines = ["| tests | class | campaigns | median (s) | largest (s) | over "
             f"{goal_s:g} s |", "| --- | --- | --- | --- | --- | --- |"]
    sizes = sorted({r["n_tests"] for r in timed}, key=lambda n: (n is None, n or 0))
    for n in sizes:
        of_size = [r for r in timed if r["n_tests"] == n]
        for cls in [*CLASSES, None]:
            rs = of_size if cls is None else [r for r in of_size if r["class"] == cls]
            if not rs:
                continue
            t = sorted(r["diagnose_s"] for r in rs)
            over = [x for x in t if x > goal_s]
            name = "**all**" if cls is None else cls
            lines.append(f"| {n if n is not None else '?'} | {name} | {len(t)} | "
                         f"{statistics.median(t):.1f} | {t[-1]:.1f} | {len(over)} |")
    return "\n".join(lines) + "\n"


def table(rows: list[dict]) -> str:
    lines = ["| class | named right / cases | misses (seed, case: truth -> what avis said) |",
             "| --- | --- | --- |"]
    for cls in CLASSES:
        rs = [r for r in rows if r["class"] == cls]
        if not rs:
            continue
        right = sum(r["outcome"] == "right" for r in rs)
        misses = "; ".join(
            f"{r['seed']} {r['case']}: {'+'.join(r['effects']) or 'clean'} -> {r['said']}"
            f" ({r['outcome']})" for r in rs if r["outcome"] != "right")
        lines.append(f"| {cls} | {right} of {len(rs)} ({100 * right / len(rs):.0f} %) | "
                     f"{misses or '-'} |")
    total = sum(r["outcome"] == "right" for r in rows)
    lines.append(f"| **all** | **{total} of {len(rows)}** | |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.truth.combine",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("folders", type=Path, nargs="+")
    ap.add_argument("--times", action="store_true",
                    help=f"also the diagnose times per campaign size and class (goal {GOAL_S:g} s)")
    args = ap.parse_args(argv)
    rows = load(args.folders)
    print(table(rows), end="")
    if args.times:
        print()
        print(times_table(rows), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
