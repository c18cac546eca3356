"""Per-class success over several scored seeds (the score.json files that
``python -m tests.truth.score --out DIR`` writes), with every miss and what avis said.

    python -m tests.truth.combine out/heldout/s10 out/heldout/s11 ...
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .campaigns import CLASSES


def load(folders: list[Path]) -> list[dict]:
    rows = []
    for folder in folders:
        path = folder / "score.json"
        if not path.exists():
            raise SystemExit(f"{path}: not found (run tests.truth.score --out {folder} first)")
        seed = folder.name
        rows += [{**r, "seed": seed} for r in json.loads(path.read_text())]
    return rows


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
    args = ap.parse_args(argv)
    print(table(load(args.folders)), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
