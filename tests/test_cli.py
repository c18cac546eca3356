"""The avis command line: thin over the API, exit codes that scripts can use."""

import json

import numpy as np

from avis.cli import main
from avis.physics import Response, TableModel, reference_table


def test_modes_json_equals_the_model(capsys):
    assert main(["modes", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose([r["undamped_hz"] for r in rows],
                               TableModel(reference_table()).modes().undamped_hz, rtol=1e-12)


def test_frf_prints_the_model_response(capsys):
    assert main(["frf", "--drive", "A1=1,A2=1,A3=-1,A4=-1", "--point", "M3", "--direction", "z",
                 "--f-min", "2", "--f-max", "20", "--points", "5", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    f = np.array([r["frequency_hz"] for r in rows])
    h = np.array([r["real"] + 1j * r["imag"] for r in rows])
    expected = TableModel(reference_table()).frequency_response(
        f, {"A1": 1, "A2": 1, "A3": -1, "A4": -1}, Response("M3", "z"))
    np.testing.assert_allclose(h, expected, rtol=1e-9)


def test_bad_table_exits_2_and_names_the_field(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    from avis.physics import table_to_toml
    bad.write_text(table_to_toml(reference_table()).replace("ks = 11300.0", "ks = -3.0"))
    assert main(["modes", "--table", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "suspension.ks" in err and str(bad) in err


def test_check_controller_exit_code_counts_errors(tmp_path, capsys, plant_fmu):
    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import siso_design

    good = build_controller_fmu(siso_design(TableModel(reference_table())), tmp_path / "S.fmu")
    assert main(["check-controller", str(good)]) == 0
    assert "conforms" in capsys.readouterr().out
    # The plant FMU is not a controller: every missing contract input and output is an error.
    n = main(["check-controller", str(plant_fmu), "--no-run"])
    out = capsys.readouterr().out
    assert n >= 16 and f"{n} error(s)" in out and "v_A1" in out


def test_build_controller_bad_matrix_file_names_the_fields(tmp_path, capsys):
    path = tmp_path / "law.npz"
    np.savez(path, A=np.zeros((2, 2)), B=np.zeros((2, 8)))
    assert main(["build-controller", "--kind", "lti", "--matrices", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "C, D" in err
