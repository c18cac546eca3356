"""Ctrl-C during a run (issue 10): the command ends with "interrupted at t = ..." and exit
status 130, and the output folder it was writing into is left as it was."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from avis.build_scripts.build_plant import build_plant_fmu
from avis.identification.campaign_io import load_campaign, save_campaign
from avis.identification.synthetic import analytic_campaign
from avis.physics import reference_table
from support import default_sigint, interrupt, wait_for_cpu


@pytest.mark.slow
def test_ctrl_c_during_measure_keeps_the_old_campaign(tmp_path):
    fmu = build_plant_fmu(None, tmp_path / "plant.fmu")
    out = tmp_path / "campaign"
    old = analytic_campaign(reference_table())
    save_campaign(old, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # The Python loop and 3000 s per test keep the measurement running well past the
    # interrupt (the compiled loop measures a 200 s test in about 0.5 s; its own Ctrl-C is
    # tested in test_fast_loop.py). With 600 s per test, the suite on a loaded machine saw
    # test 1 end (8.8 s) before the interrupt at 7 s of CPU, which then came between tests
    # ("interrupted", without a time).
    env = dict(os.environ, PYTHONUNBUFFERED="1", AVIS_FAST_LOOP="0")
    proc = subprocess.Popen([sys.executable, "-m", "avis.cli", "measure", "--fmu", str(fmu),
                             "--tests", "1,2,3", "--duration", "3000", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=default_sigint)
    # start-up (a few s of CPU), then well into the first test's co-simulation: on an
    # idle machine 8 s of wall time, under load (the suite on every core) more
    used = wait_for_cpu(proc, 7.0)
    assert used >= 7.0, f"the measurement ended or stalled after {used:.1f} s of CPU"
    stdout, stderr = interrupt(proc, timeout=120)
    assert proc.returncode == 130, (stdout, stderr)
    assert "interrupted at t = " in stderr, stderr
    assert "fmi2Fatal" not in stderr and "Traceback" not in stderr
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert after == before
    assert len(load_campaign(out).tests) == len(old.tests)
    assert not [p for p in Path(tmp_path).iterdir() if p.name.startswith(".campaign")]


def test_an_interrupted_main_job_leaves_the_previous_output_and_a_marked_partial(tmp_path,
                                                                               monkeypatch):
    """The main job writes into out.partial/ and swaps it in only when complete."""
    import json

    from avis import main_job
    from avis.errors import RunInterrupted

    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"status": "complete", "from": "the last run"}')
    calls = []

    def interrupted(dist, model):
        calls.append(dist)
        raise KeyboardInterrupt
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(main_job, "_build_native_fmus", interrupted)
    with pytest.raises(RunInterrupted, match="interrupted during stage 1/5"):
        main_job.run_main_job(out, quick=True)
    assert calls
    assert json.loads((out / "summary.json").read_text())["from"] == "the last run"
    partial = json.loads((tmp_path / "out.partial" / "summary.json").read_text())
    assert partial["status"] == "interrupted" and partial["stage"] == "stage 1/5"


def test_a_complete_main_job_replaces_its_own_outputs_and_nothing_else(tmp_path):
    """What other commands wrote into out/ (avis diagnose's out/diagnose, a user's
    notes) survives a main job; the last run's entries are replaced or removed."""
    import json

    from avis.main_job import install_outputs

    out, work = tmp_path / "out", tmp_path / "out.partial"
    (out / "diagnose").mkdir(parents=True)
    (out / "diagnose" / "diagnosis.json").write_text("{}")
    (out / "notes.txt").write_text("mine")
    (out / "old_figure.png").write_text("last run")
    (out / "figure9.png").write_text("last run")
    (out / "summary.json").write_text(json.dumps(
        {"status": "complete", "entries": ["figure9.png", "old_figure.png", "summary.json",
                                           "../escape", "a/b"]}))
    (tmp_path / "escape").write_text("outside")
    work.mkdir()
    (work / "figure9.png").write_text("this run")
    (work / "summary.json").write_text(json.dumps({"status": "complete",
                                                   "entries": ["figure9.png", "summary.json"]}))
    install_outputs(work, out)
    assert (out / "figure9.png").read_text() == "this run"
    assert not (out / "old_figure.png").exists()
    assert (out / "diagnose" / "diagnosis.json").exists() and (out / "notes.txt").read_text() == "mine"
    assert (tmp_path / "escape").read_text() == "outside"
    assert json.loads((out / "summary.json").read_text())["entries"] == ["figure9.png", "summary.json"]
    assert not work.exists() and not (tmp_path / ".out.old").exists()
