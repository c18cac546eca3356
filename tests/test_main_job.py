"""The quick start's main job end to end (quick mode), judged by the figures it reports."""

import json
import os

import pytest

from avis.main_job import run_main_job

pytestmark = pytest.mark.slow


def test_main_job_quick(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the job builds into ./dist
    assert run_main_job(tmp_path / "out", quick=True) == 0
    # every path it prints names the final output folder, not the one it worked in
    said = capsys.readouterr().out
    assert ".partial" not in said, said
    assert f"the hidden-effect report: {tmp_path / 'out' / 'hidden_effect' / 'diagnose.html'}" in said
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["status"] == "complete"
    assert not (tmp_path / "out.partial").exists()
    assert summary["modes"][0]["undamped_hz"] == pytest.approx(6.318, abs=0.01)
    # Quick mode estimates from 40 s in 4 s segments: the H1 scatter near the passive
    # resonance is ~0.3 dB (the full 0.2 dB check is tests/test_paper_results.py).
    assert summary["passive"]["max_error_vs_sampled_model_db_1_50hz"] < 0.6
    peaks = {row["design"]: row for row in summary["controllers"]["peaks"]}
    assert peaks["siso"]["peak_below_passive_db"] >= 15.0
    errors = summary["identification"]["parameters_percent_vs_paper"]
    assert len(errors) == 20 and max(abs(e) for e in errors.values()) < 3.0
    for key in ("transmissibility_passive", "figure9", "figure10"):
        assert os.path.getsize(summary["outputs"][key]) > 20_000
    assert (tmp_path / "out" / "identification" / "figures" / "test_12.png").is_file()
    hidden = summary["hidden_effect"]
    assert hidden["found"] == hidden["truth"]["effect"] == "reaction_mass"
    assert hidden["error_fall"] > 10.0
    html = (tmp_path / "out" / "hidden_effect" / "diagnose.html").read_text()
    assert html.count("data:image/png;base64,") >= 4
