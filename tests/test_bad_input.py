"""Careless or hostile input to the data path (issue 10): every probe ends as a clear
error that names the file or the field, or as a correct result, and nothing already
written is half-replaced.

Each test feeds what a user could really hand over (a binary file, a record with no
drive, an FRF of zeros, a UFF file cut short, a table in the wrong units, data the model
cannot fit) and asserts the message names the culprit.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest

from avis.cli import main as avis
from avis.errors import CampaignError, ModelError, TableError
from avis.identification import campaign_io
from avis.identification.campaign_io import load_campaign, save_campaign
from avis.identification.synthetic import SyntheticNoise, analytic_campaign
from avis.physics import TableModel, load_table, reference_table, save_table, table_to_toml


@pytest.fixture(scope="module")
def campaign():
    return analytic_campaign(reference_table(), noise=SyntheticNoise(), seed=2)


def _binary(path: Path) -> Path:
    path.write_bytes(bytes(range(256)) * 8)
    return path


def test_a_binary_file_as_table_is_named(tmp_path, capsys):
    path = _binary(tmp_path / "table.toml")
    with pytest.raises(TableError, match="not a text"):
        load_table(path)
    assert avis(["modes", "--table", str(path)]) == 2
    assert str(path) in capsys.readouterr().err


def test_a_binary_file_as_csv_is_named(tmp_path, campaign):
    folder = tmp_path / "c"
    save_campaign(campaign, folder)
    victim = folder / "test_5.csv"
    _binary(victim)
    with pytest.raises(CampaignError) as info:
        load_campaign(folder)
    assert any(str(victim) in w and "not a text" in m for w, m in info.value.problems)


def test_a_time_series_without_drive_is_refused(tmp_path, campaign):
    t = np.arange(0, 8, 1e-3)
    ts = campaign_io.TimeSeries(t, {"A1": np.zeros_like(t)}, np.sin(t), segment_s=2.0)
    one = type(campaign)(campaign.name, "", campaign.table, campaign.tests[:1], None, {})
    folder = tmp_path / "ts"
    save_campaign(one, folder, timeseries={"1": ts})
    with pytest.raises(CampaignError, match="zero on every sample") as info:
        load_campaign(folder)
    assert "test_1_timeseries.csv" in str(info.value)


def test_an_all_zero_frf_is_refused_and_compare_exits_2(tmp_path, campaign, capsys):
    folder = tmp_path / "zero"
    save_campaign(campaign, folder)
    path = folder / "test_3.csv"
    lines = path.read_text().splitlines()
    head = [i for i, s in enumerate(lines) if s.startswith("frequency_hz")][0]
    out = lines[:head + 1]
    for s in lines[head + 1:]:
        f, re_, im, *rest = s.split(",")
        out.append(",".join([f, "0", "0", *rest]))
    path.write_text("\n".join(out) + "\n")
    with pytest.raises(CampaignError, match="zero at every frequency"):
        load_campaign(folder)
    assert avis(["compare", str(folder), "--out", str(tmp_path / "cmp")]) == 2
    assert "test_3.csv" in capsys.readouterr().err
    assert not (tmp_path / "cmp" / "compare_overlay.png").exists()


@pytest.mark.parametrize("fraction", [0.5, 0.8, 0.97])
def test_a_uff_file_cut_short_is_refused(tmp_path, campaign, fraction):
    """Cut inside the FRF's data, inside the coherence set, or before the last -1: the
    coherence must never be dropped silently (it changes the fit)."""
    folder = tmp_path / "uff"
    save_campaign(campaign, folder, data_format="uff")
    assert len(load_campaign(folder).tests) == 12  # intact files load
    victim = folder / "test_7.uff"
    raw = victim.read_bytes()
    victim.write_bytes(raw[:int(len(raw) * fraction)])
    with pytest.raises(CampaignError, match="cut short") as info:
        load_campaign(folder)
    assert str(victim) in str(info.value)


@pytest.mark.parametrize("mass", [1e-300, 1e300])
def test_a_table_in_absurd_units_is_refused_by_build_and_modes(tmp_path, mass, capsys):
    table = reference_table()
    text = table_to_toml(table).replace("m = 19.3", f"m = {mass!r}")
    path = tmp_path / "absurd.toml"
    path.write_text(text)
    with pytest.raises(ModelError, match="pole"):
        TableModel(load_table(path)).check()
    assert avis(["modes", "--table", str(path)]) == 2
    assert avis(["build", "--table", str(path), "--out", str(tmp_path / "x.fmu")]) == 2
    err = capsys.readouterr().err
    assert "m = " in err and "pole" in err
    assert not (tmp_path / "x.fmu").exists()


def test_compare_json_is_strict(tmp_path, campaign, capsys):
    folder = tmp_path / "c"
    save_campaign(campaign, folder)
    wrong = tmp_path / "wrong.toml"
    save_table(reference_table().with_parameters(ks=2e4), wrong)
    assert avis(["compare", str(folder), "--table", str(wrong), "--json",
                 "--out", str(tmp_path / "o")]) == 0

    def no_constants(name):
        raise AssertionError(f"{name} in JSON output")
    json.loads(capsys.readouterr().out, parse_constant=no_constants)
    json.loads((tmp_path / "o" / "compare.json").read_text(), parse_constant=no_constants)


def test_identify_fails_loudly_when_the_fit_ends_at_its_bounds(tmp_path, campaign, capsys):
    """Data in the wrong unit (micrometres read as metres): the gains run to their upper
    bounds. identify writes its files for inspection and exits 1 saying why."""
    scaled = type(campaign)(campaign.name, "", campaign.table,
                            tuple(type(t)(**{**t.__dict__, "H": t.H * 1e6}) for t in campaign.tests),
                            None, {})
    folder = tmp_path / "um"
    save_campaign(scaled, folder)
    code = avis(["identify", str(folder), "--parameters", "e1,e2,e3,e4", "--starts", "1",
                 "--figures", "none", "--out", str(tmp_path / "id")])
    err = capsys.readouterr()
    assert code == 1
    assert "not a valid identification" in err.err and "bounds" in err.err
    assert "WARNING: NOT A VALID IDENTIFICATION" in err.out
    assert json.loads((tmp_path / "id" / "result.json").read_text())["trustworthy"] is False


def test_out_under_a_file_is_an_input_error(tmp_path, campaign, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    folder = tmp_path / "c"
    save_campaign(campaign, folder)
    assert avis(["compare", str(folder), "--out", str(blocker / "sub")]) == 2
    assert str(blocker) in capsys.readouterr().err


def test_an_interrupted_campaign_write_leaves_the_old_one_whole(tmp_path, campaign, monkeypatch):
    folder = tmp_path / "c"
    save_campaign(campaign, folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    calls = []
    real = campaign_io._write_frf_csv

    def interrupted(path, test):
        calls.append(path)
        if len(calls) == 3:
            raise KeyboardInterrupt
        real(path, test)
    monkeypatch.setattr(campaign_io, "_write_frf_csv", interrupted)
    changed = type(campaign)("changed", "", campaign.table, campaign.tests, None, {})
    with pytest.raises(KeyboardInterrupt):
        save_campaign(changed, folder)
    after = {p.name: p.read_bytes() for p in folder.iterdir()}
    assert after == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no leftovers


def test_a_folder_that_is_not_a_campaign_is_not_replaced(tmp_path, campaign):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "thesis.tex").write_text("precious")
    with pytest.raises(CampaignError, match="refusing to replace"):
        save_campaign(campaign, folder)
    assert (folder / "thesis.tex").read_text() == "precious"


def test_files_get_the_usual_mode(tmp_path):
    old = os.umask(0o022)
    try:
        path = save_table(reference_table(), tmp_path / "t.toml")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644
    shutil.rmtree(tmp_path / "none", ignore_errors=True)


@pytest.mark.parametrize("backend", ["native", "pythonfmu"])
def test_a_failed_build_leaves_the_old_fmu_and_a_new_one_has_the_usual_mode(tmp_path, backend):
    from avis.build_scripts.build_plant import build_plant_fmu

    dest = tmp_path / "plant.fmu"
    old = os.umask(0o022)
    try:
        build_plant_fmu(None, dest, backend=backend, cross=False) if backend == "native" \
            else build_plant_fmu(None, dest, backend=backend)
    finally:
        os.umask(old)
    assert stat.S_IMODE(dest.stat().st_mode) == 0o644
    before = dest.read_bytes()
    bad = tmp_path / "bad.toml"
    bad.write_text(table_to_toml(reference_table()).replace("m = 19.3", "m = 1e-300"))
    with pytest.raises(ModelError):
        build_plant_fmu(bad, dest, backend=backend)
    assert dest.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "plant.fmu"]


def test_concurrent_builds_to_one_path_leave_a_valid_fmu(tmp_path):
    """Two processes building the same FMU path at once: the last rename wins, whole."""
    import subprocess
    import sys
    import zipfile

    dest = tmp_path / "plant.fmu"
    code = ("import sys; from avis.build_scripts.build_plant import build_plant_fmu; "
            "build_plant_fmu(None, sys.argv[1], cross=False)")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(dest)]) for _ in range(2)]
    assert [p.wait(timeout=600) for p in procs] == [0, 0]
    with zipfile.ZipFile(dest) as zf:
        assert zf.testzip() is None and "modelDescription.xml" in zf.namelist()
    assert [p.name for p in tmp_path.iterdir()] == ["plant.fmu"]


@pytest.mark.parametrize("command", [
    lambda dest: ["table", "--write", str(dest / "table.toml")],
    lambda dest: ["build", "--out", str(dest / "IsolationTable.fmu")],
], ids=["table", "build"])
def test_an_unwritable_destination_is_an_input_error_naming_it(command, capsys):
    """/proc takes no new files, for root too (CI runs as root, so a chmod would not
    stop it): the command exits 2 and names the file it was asked to write, not a
    temporary name of its own."""
    dest = Path("/proc")
    args = command(dest)
    assert avis(args) == 2
    err = capsys.readouterr().err
    assert args[-1] in err, err
    assert ".part" not in err, err


def test_a_non_finite_law_matrix_is_named_in_plain_numbers():
    """The message names the entry (1-based) and shows its value as Python prints a
    float, not numpy's repr (np.float64(nan))."""
    from avis.controllers.laws import LawError, lti_matrices

    A = np.array([[-1.0, 0.0], [0.0, np.nan]])
    with pytest.raises(LawError) as info:
        lti_matrices(A, np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)))
    assert str(info.value) == "A[2,2] = nan is not a finite number"
