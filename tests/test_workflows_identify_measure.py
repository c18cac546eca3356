"""measure does not hand the measured table to the fit; identify starts where it is told.

Ground truth: the table files themselves (what went into the FMU, what the user gave)
and SHA-256 of the FMU's embedded table.
"""

from __future__ import annotations

import hashlib
import json
import zipfile

import numpy as np
import pytest

from avis.cli import main
from avis.harness.measure import MeasureOptions, measure_campaign
from avis.identification.campaign_io import load_campaign, save_campaign
from avis.identification.table1 import TABLE1_TESTS
from avis.physics import TableModel, load_table, reference_table, save_table

QUICK = MeasureOptions(duration_s=8.0, segment_s=4.0)


@pytest.fixture(scope="module")
def truth(tmp_path_factory):
    """A plant FMU built from a table 10 % stiffer than the reference (the 'real' table)."""
    from avis.build_scripts.build_plant import build_plant_fmu

    folder = tmp_path_factory.mktemp("truth")
    table = reference_table().with_parameters({"ks": 12430.0})
    path = save_table(table, folder / "truth.toml")
    return build_plant_fmu(path, folder / "Truth.fmu"), table


def test_measure_writes_the_nominal_table_and_records_the_measured_one(truth, tmp_path):
    fmu, table = truth
    lines = []
    campaign, _ = measure_campaign(fmu, TABLE1_TESTS[:1], QUICK, progress=lines.append)
    assert campaign.table == reference_table() != table
    measurement = campaign.extra["measurement"]
    with zipfile.ZipFile(fmu) as z:
        embedded = z.read("resources/table.toml")
    assert measurement["plant_table_sha256"] == hashlib.sha256(embedded).hexdigest()
    assert measurement["plant_table"] == table.name and measurement["plant_table_effects"] == []
    assert measurement["model_table"] == "reference"
    folder = save_campaign(campaign, tmp_path / "campaign")
    toml_text = (folder / "campaign.toml").read_text() if folder.is_dir() else folder.read_text()
    assert "\ntable =" not in toml_text        # the reference table: identify starts there
    assert "plant_table_sha256" in toml_text   # what was measured stays on record
    assert load_campaign(tmp_path / "campaign").table == reference_table()
    # the per-test line says how much of the band is clean, not only its worst bin
    assert len(lines) == 1 and "above 0.9 in" in lines[0] and "median" in lines[0]
    assert "min coherence" not in lines[0]


def test_measure_cli_table_option_and_name_check(truth, tmp_path, capsys):
    fmu, _ = truth
    start = reference_table().with_parameters({"ks": 10000.0, "m": 20.0})
    start_path = save_table(start, tmp_path / "start.toml")
    out = tmp_path / "c"
    assert main(["measure", str(out), "--fmu", str(fmu), "--tests", "1", "--duration", "8",
                 "--segment", "4", "--table", str(start_path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert 0.0 <= summary["tests"][0]["coherence_2p5_20_hz"]["fraction_above"] <= 1.0
    assert load_campaign(out).table == start
    renamed = tmp_path / "renamed.toml"
    renamed.write_text(start_path.read_text().replace('"M1"', '"P1"'))
    assert main(["measure", str(tmp_path / "d"), "--fmu", str(fmu), "--tests", "1",
                 "--duration", "8", "--segment", "4", "--table", str(renamed)]) == 2
    assert "measurement points" in capsys.readouterr().err


def test_identify_table_option_sets_geometry_and_start_and_writes_the_state_space(tmp_path):
    from avis.controllers.systems import load_state_space
    from avis.identification.synthetic import analytic_campaign
    from avis.physics import Response

    import control as ct

    campaign_dir = save_campaign(analytic_campaign(reference_table()), tmp_path / "campaign")
    start = reference_table().with_parameters({"ks": 13000.0, "m": 20.0})
    start_path = save_table(start, tmp_path / "start.toml")
    out = tmp_path / "fit"
    assert main(["identify", str(tmp_path / "campaign"), "--table", str(start_path),
                 "--parameters", "ks,kt", "--starts", "1", "--figures", "none",
                 "--out", str(out), "--json"]) == 0
    result = json.loads((out / "result.json").read_text())
    ks = {p["name"]: p for p in result["parameters"]}["ks"]
    assert ks["start"] == 13000.0                      # from --table, not from the campaign
    identified = load_table(out / "identified_table.toml")
    assert identified.parameters()["m"] == 20.0        # the known geometry came from --table
    for suffix in (".npz", ".mat"):
        plant = load_state_space(out / f"plant_state_space{suffix}")
        want = TableModel(identified).frequency_response([6.0], {"A1": 1.0}, Response("M1", "z"))
        i = plant.output_labels.index("disp_M1_z")
        got = ct.frequency_response(plant[i, 0], [2 * np.pi * 6.0]).complex.ravel()
        np.testing.assert_allclose(got, want, rtol=1e-9)
    assert campaign_dir.exists()


def test_identify_table_with_other_names_is_refused(tmp_path, capsys):
    from avis.identification.synthetic import analytic_campaign

    save_campaign(analytic_campaign(reference_table(), tests=TABLE1_TESTS[:2]), tmp_path / "c")
    renamed = tmp_path / "renamed.toml"
    renamed.write_text(save_table(reference_table(), tmp_path / "r.toml").read_text()
                       .replace('"A1"', '"B1"'))
    assert main(["identify", str(tmp_path / "c"), "--table", str(renamed)]) == 2
    assert "not an actuator" in capsys.readouterr().err
