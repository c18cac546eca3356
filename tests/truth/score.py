"""Score `avis diagnose` on campaigns from the independent truth model.

    .venv/bin/python -m tests.truth.score --out DIR [--per-class N] [--seed S]
        [--classes a,b] [--jobs 2] [--avis PATH]

Generates N campaigns per class (fixed seed), runs `avis diagnose CAMPAIGN --json
--out ...` on each as a subprocess (the truth code never imports avis), maps the
verdict to right or wrong for the truth class (RIGHT_ANSWERS, right_answers.toml),
prints one line per campaign and writes DIR/score.md (per-class table) and
DIR/score.json (every case). At most two campaigns run at once.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
import tomllib
from concurrent.futures import ProcessPoolExecutor, as_completed
from datetime import date
from pathlib import Path

from .campaigns import CLASSES, draw_truth, measure, parse_selection, write_campaign

__all__ = ["RIGHT_ANSWERS", "judge", "main"]

REPO = Path(__file__).resolve().parents[2]

#: Truth class -> (avis effect labels that count as naming it, reason): the answer table,
#: kept as data in right_answers.toml (which says what a label is).
_ANSWERS = tomllib.loads(Path(__file__).with_name("right_answers.toml").read_text(encoding="utf-8"))
RIGHT_ANSWERS: dict[str, tuple[frozenset, str]] = {
    cls: (frozenset(entry["labels"]), entry["reason"]) for cls, entry in _ANSWERS.items()}
# Pairs: both members must be named, each by its own class's label.
TRUTH_ID_TO_CLASS = {
    "sensor_highpass": "sensor_highpass", "reaction_mass": "reaction_mass",
    "actuator_lag": "actuator_lag", "time_delay": "time_delay", "cm_offset": "cm_offset",
    "misalignment": "misalignment", "compliant_base": "compliant_base",
    "plate_modes": "plate_mode_in_band", "mount_damping": "mount_damping",
    "back_emf": "back_emf",
}


def named_labels(result: dict) -> tuple[str, set[str]]:
    """(verdict kind, the set of labels the verdict names) from diagnose's JSON."""
    verdict = result.get("verdict") or {}
    kind = verdict.get("kind", "?")
    if kind == "no_missing_effect":
        return kind, {"<no missing effect>"}
    best = result.get("best")
    if kind.startswith("missing") and best:
        labels = set()
        for eid, opts in zip(best.get("effects", []), best.get("options", [])):
            target = (opts or {}).get("target")
            labels.add(f"{eid}[target={target}]" if target else eid)
        return kind, labels
    if kind != "unexplained" and not kind.startswith("missing"):
        # a verdict this table does not know (e.g. "parameter_off") is its own answer,
        # never credited as "unexplained"
        return kind, {f"<{kind}>"}
    return kind, {"<unexplained>"}


def judge(truth: dict, result: dict) -> tuple[str, str]:
    """("right" | "partial" | "wrong", what avis said in a few words).

    right: exactly the accepted answer (a pair: both members, nothing else);
    partial: one pair member, or the right effect beside a wrong one."""
    kind, labels = named_labels(result)
    said = ", ".join(sorted(labels)).replace("<no missing effect>", "no missing effect")
    verdict = result.get("verdict") or {}
    if kind.startswith("missing") and verdict.get("label"):
        said = verdict["label"]
    elif kind == "unexplained":
        said = "unexplained" + (f" (best: {verdict['label']})" if verdict.get("label") else "")
    cls = truth["class"]
    if cls == "pair":
        wanted = [RIGHT_ANSWERS[TRUTH_ID_TO_CLASS[e["id"]]][0] for e in truth["effects"]]
        hits = sum(bool(w & labels) for w in wanted)
        if hits == len(wanted) and len(labels) == len(wanted):
            return "right", said
        return ("partial" if hits else "wrong"), said
    accepted = RIGHT_ANSWERS[cls][0]
    if labels and labels <= accepted:
        return "right", said
    # the right effect named beside a wrong one: partly right, not counted as right
    return ("partial" if labels & accepted else "wrong"), said


def run_case(cls: str, case: int, seed: int, out: Path, avis: str) -> dict:
    """Generate one campaign, diagnose it, judge it (runs in a worker process)."""
    t0 = time.perf_counter()
    truth = draw_truth(cls, seed, case)
    tests, info = measure(truth)
    folder = write_campaign(out / "campaigns" / f"{cls}_{case}", truth, tests, info)
    t_gen = time.perf_counter() - t0
    truth_json = json.loads((folder / "truth.json").read_text())
    t1 = time.perf_counter()
    proc = subprocess.run([avis, "diagnose", str(folder), "--json", "--out",
                           str(out / "diagnose" / folder.name)],
                          capture_output=True, text=True, timeout=1800)
    t_diag = time.perf_counter() - t1
    row = {"campaign": folder.name, "class": cls, "case": case,
           "effects": [e["id"] for e in truth_json["effects"]],
           "effect_chi2_per_residual": truth_json["effect_chi2_per_residual"],
           "generate_s": round(t_gen, 1), "diagnose_s": round(t_diag, 1),
           "exit_code": proc.returncode}
    if proc.returncode != 0:
        row.update(outcome="error", said=(proc.stderr.strip().splitlines() or ["?"])[-1])
        return row
    row.update(judged(truth_json, json.loads(proc.stdout)))
    return row


def judged(truth_json: dict, result: dict) -> dict:
    outcome, said = judge(truth_json, result)
    nominal = (result.get("error_before") or {}).get("chi2_per_point")
    after = (result.get("error_after") or {}).get("chi2_per_point")
    return dict(outcome=outcome, said=said, verdict_kind=result["verdict"]["kind"],
                verdict_text=result["verdict"]["text"], chi2_nominal=nominal, chi2_after=after)


def rejudge(out: Path) -> list[dict]:
    """Judge the diagnoses already in out/diagnose again (after a change of
    RIGHT_ANSWERS), keeping each row's timings."""
    old = {r["campaign"]: r for r in json.loads((out / "score.json").read_text())}
    rows = []
    for name, row in sorted(old.items()):
        diag = out / "diagnose" / name / "diagnosis.json"
        truth_json = json.loads((out / "campaigns" / name / "truth.json").read_text())
        if diag.exists() and row.get("outcome") != "error":
            row = {**row, **judged(truth_json, json.loads(diag.read_text()))}
        rows.append(row)
    return rows


def table_markdown(rows: list[dict], classes) -> str:
    lines = ["| class | named right / cases | what avis said (effect size: chi2/residual of "
             "the data against the same table without the effect) |",
             "| --- | --- | --- |"]
    for cls in classes:
        rs = sorted((r for r in rows if r["class"] == cls), key=lambda r: r["case"])
        if not rs:
            continue
        right = sum(r["outcome"] == "right" for r in rs)
        partial = sum(r["outcome"] == "partial" for r in rs)
        said = "; ".join(
            f"{r['said']}"
            + (f" [{'+'.join(r['effects'])}]" if cls == "pair" else "")
            + f" ({r['effect_chi2_per_residual']:.3g})" for r in rs)
        tail = f" ({partial} partly)" if partial else ""
        lines.append(f"| {cls} | {right} of {len(rs)}{tail} | {said} |")
    total = sum(r["outcome"] == "right" for r in rows)
    lines.append(f"| **all** | **{total} of {len(rows)}** | |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.truth.score", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--jobs", type=int, default=2, choices=[1, 2])
    ap.add_argument("--avis", default=str(REPO / ".venv" / "bin" / "avis"))
    ap.add_argument("--rejudge", action="store_true",
                    help="judge the diagnoses already in --out again; run nothing")
    args = parse_selection(ap, argv, per_class=2)
    classes = args.classes
    if args.rejudge:
        if not (args.out / "score.json").exists():
            print(f"--rejudge: {args.out / 'score.json'} not found", file=sys.stderr)
            return 2
        rows = rejudge(args.out)
        md = (args.out / "score.md").read_text().split("\n\n")
        text = "\n\n".join(md[:2]) + "\n\n" + table_markdown(rows, classes)
        (args.out / "score.md").write_text(text)
        (args.out / "score.json").write_text(json.dumps(rows, indent=2) + "\n")
        print(text)
        return 0
    if not Path(args.avis).exists():
        print(f"--avis {args.avis}: not found", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = [(c, k) for c in classes for k in range(args.per_class)]
    rows: list[dict] = []
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = {pool.submit(run_case, c, k, args.seed, args.out, args.avis): (c, k) for c, k in jobs}
        for fut in as_completed(futures):
            c, k = futures[fut]
            try:
                row = fut.result()
            except Exception as exc:          # a generator failure is a result too
                row = {"campaign": f"{c}_{k}", "class": c, "case": k, "effects": [],
                       "effect_chi2_per_residual": float("nan"), "outcome": "error",
                       "said": f"{type(exc).__name__}: {exc}"}
            rows.append(row)
            print(f"[{len(rows)}/{len(jobs)}] {row['campaign']}: {row['outcome']:7s} "
                  f"avis said: {row['said']} (generate {row.get('generate_s', '?')} s, "
                  f"diagnose {row.get('diagnose_s', '?')} s)", flush=True)
    elapsed = time.perf_counter() - t0
    md = (f"# avis diagnose on the independent truth model\n\n"
          f"Command: `.venv/bin/python -m tests.truth.score --out {args.out} "
          f"--per-class {args.per_class} --seed {args.seed}`"
          + (f" `--classes {','.join(classes)}`" if classes != list(CLASSES) else "")
          + f", {date.today().isoformat()}, {elapsed / 60:.1f} min with {args.jobs} jobs.\n\n"
          + table_markdown(rows, classes))
    (args.out / "score.md").write_text(md)
    (args.out / "score.json").write_text(json.dumps(sorted(rows, key=lambda r: r["campaign"]),
                                                    indent=2) + "\n")
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
