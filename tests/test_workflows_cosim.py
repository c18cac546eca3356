"""``avis cosim``, ``plot``, ``export``, ``effects``, ``table`` and progress in logs.

Ground truth: the sampled closed loop of the plant model with the controller design
(avis.controllers.sampled_loop, derived from the model, not from the run), scipy's
MATLAB reader, the catalog's own specs and the reference table loader.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from avis.cli import main
from avis.harness.results import RunResult
from avis.physics import TableModel, reference_table

STEP = 1e-3
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def siso_fmu(tmp_path_factory):
    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import siso_design

    return build_controller_fmu(siso_design(TableModel(reference_table())),
                                tmp_path_factory.mktemp("siso") / "SisoController.fmu")


@pytest.fixture(scope="module")
def cosim_run(plant_fmu, siso_fmu, tmp_path_factory):
    """One 10 s run of plant + SISO controller under a VC-C floor, by the command line."""
    out = tmp_path_factory.mktemp("cosim")
    code = main(["cosim", "--plant", str(plant_fmu), "--controller", str(siso_fmu),
                 "--floor", "VC-C", "--stop-time", "10", "--step", str(STEP), "--segment", "2",
                 "--out", str(out), "--json"])
    return code, out


def _png(path: Path) -> bool:
    return path.is_file() and path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 5000


def test_cosim_writes_run_csv_metadata_and_plots(cosim_run):
    code, out = cosim_run
    assert code == 0
    result = RunResult.load(out / "result.npz")
    with open(out / "result.csv", newline="") as handle:
        rows = list(csv.reader(handle))
    header = rows[0]
    assert header[0] == "time" and header[1:] == result.names
    for name in ("plant.disp_M1_z", "plant.base_z", "controller.v_A1", "controller.v_A8"):
        assert name in header
    values = np.array(rows[1:], dtype=float)
    assert values.shape == (10001, len(header))
    assert_allclose(values[:, 0], np.arange(10001) * STEP, rtol=0, atol=1e-12)
    assert_allclose(values[:, header.index("plant.disp_M1_z")], result["plant.disp_M1_z"],
                    rtol=1e-15)
    metadata = json.loads((out / "metadata.json").read_text())
    summary = metadata["summary"]
    assert summary["floor"].startswith("VC-C on z") and summary["step_s"] == STEP
    assert metadata["run"]["status"] == "completed"
    assert metadata["run"]["components"]["controller"]["fmu_sha256"]
    z = summary["axes"]["z"]
    assert z["floor_vc_class"] == "VC-C"        # the generated floor is on its curve
    assert z["table_band_rms_velocity_m_per_s"] < z["floor_band_rms_velocity_m_per_s"]
    assert _png(out / "transmissibility.png") and _png(out / "vc_spectrum.png")


def test_cosim_transmissibility_is_the_sampled_loop_and_stops_at_the_floor_band(
        cosim_run, plant_fmu, siso_fmu, tmp_path):
    from avis.controllers.design import siso_design
    from avis.controllers.sampled_loop import sampled_transmissibility
    from avis.harness.cosim import CosimOptions, cosimulate, floor, load_system

    system, _ = load_system(plant=plant_fmu, controller=siso_fmu)
    run = cosimulate(system, floor("VC-C", 10.0, STEP, seed=1),
                     CosimOptions(stop_time=10.0, step=STEP, segment_s=2.0, progress=False))
    z = run.axes["z"]
    # VC floors end at the upper edge of the 80 Hz band: nothing estimated above it
    assert z.band_hz == pytest.approx((10 ** -0.05, 10 ** 1.95))
    assert z.frequency_hz.min() >= 10 ** -0.05 and z.frequency_hz.max() <= 10 ** 1.95
    model = TableModel(reference_table())
    keep = (z.frequency_hz >= 2.0) & (z.frequency_hz <= 60.0)
    f = z.frequency_hz[keep]
    want = sampled_transmissibility(model, siso_design(model), STEP, f, base_rate="secant")
    error_db = np.abs(20 * np.log10(np.abs(z.transmissibility[keep]) / np.abs(want)))
    # a noise-free linear run: the H1's only error is the leakage of 2 s segments
    assert error_db.max() < 0.3, error_db.max()
    # the same run through the command line gave the same summary
    code, out = cosim_run
    summary = json.loads((out / "metadata.json").read_text())["summary"]["axes"]["z"]
    assert summary["transmissibility_peak_db"] == pytest.approx(
        run.summary["axes"]["z"]["transmissibility_peak_db"], abs=1e-9)


def test_cosim_of_an_ssp_equals_the_fmu_pair(cosim_run, plant_fmu, siso_fmu, tmp_path):
    from avis.harness.ssp import write_ssp
    from avis.harness.transmissibility import closed_loop_system

    system = closed_loop_system(plant_fmu, siso_fmu, name="table_siso").with_signals(
        {("plant.base_z", "plant.base_z_dot"): np.zeros((30001, 2))})  # as avis main writes it
    ssp = write_ssp(system, tmp_path / "table_siso.ssp", stop_time=30.0, step=STEP)
    out = tmp_path / "from_ssp"
    assert main(["cosim", str(ssp), "--floor", "VC-C", "--stop-time", "10", "--segment", "2",
                 "--out", str(out)]) == 0
    a, b = RunResult.load(out / "result.npz"), RunResult.load(cosim_run[1] / "result.npz")
    assert a.metadata["step"] == STEP  # from the SSP's experiment
    for name in ("plant.disp_M1_z", "plant.base_z", "controller.v_A3"):
        assert np.array_equal(a[name], b[name]), name


def test_cosim_psd_file_and_recorded_floor(plant_fmu, tmp_path):
    from avis.harness.disturbances import BaseMotion, sine

    psd = tmp_path / "floor_psd.csv"
    psd.write_text("# velocity PSD of a floor\nfrequency_hz,velocity_psd_m2_per_s2_per_hz\n"
                   "1,1e-10\n20,1e-10\n100,1e-12\n")
    out = tmp_path / "psd"
    assert main(["cosim", "--plant", str(plant_fmu), "--floor", str(psd), "--axes", "x,z",
                 "--stop-time", "6", "--segment", "2", "--out", str(out)]) == 0
    summary = json.loads((out / "metadata.json").read_text())["summary"]
    assert sorted(summary["axes"]) == ["x", "z"]
    assert summary["floor_metadata"]["kind"] == "band_limited_random"
    assert summary["axes"]["z"]["band_hz"] == [1.0, 100.0]
    # a base motion file written by avis is read exactly and replayed
    motion = sine(2e-6, 7.0, 6.0, STEP, axis="z")
    motion.save_csv(tmp_path / "sine.csv")
    out = tmp_path / "sine"
    assert main(["cosim", "--plant", str(plant_fmu), "--floor", str(tmp_path / "sine.csv"),
                 "--stop-time", "6", "--segment", "2", "--out", str(out)]) == 0
    result = RunResult.load(out / "result.npz")
    assert_allclose(result["plant.base_z"], BaseMotion.from_csv(tmp_path / "sine.csv").position[:, 2],
                    rtol=0, atol=0)
    # the passive table at 7 Hz: amplitude ratio is the model's transmissibility
    t = result.time >= 3.0
    ratio = np.std(result["plant.disp_M1_z"][t]) / np.std(result["plant.base_z"][t])
    want = abs(TableModel(reference_table()).transmissibility([7.0], point="M1", axis="z")[0])
    assert ratio == pytest.approx(want, rel=0.02)
    # a recorded accelerometer (time and z columns, m/s2) is integrated to displacement
    record = tmp_path / "floor_record.csv"
    time = np.arange(0.0, 24.0, STEP)
    amplitude = 1e-3  # m/s2 at 5 Hz: 1.01 um of displacement
    np.savetxt(record, np.column_stack([time, amplitude * np.sin(2 * np.pi * 5.0 * time)]),
               delimiter=",", header="time_s,z", comments="", fmt="%.17g")
    out = tmp_path / "recorded"
    assert main(["cosim", "--plant", str(plant_fmu), "--floor", str(record), "--stop-time", "20",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "metadata.json").read_text())["summary"]
    assert summary["floor_metadata"]["kind"] == "recorded_floor_motion"
    assert summary["settle_s"] == pytest.approx(5.0)   # 2.5 / highpass_hz of the record
    base = RunResult.load(out / "result.npz")["plant.base_z"][8000:16000]
    assert np.max(np.abs(base)) == pytest.approx(amplitude / (2 * np.pi * 5.0) ** 2, rel=0.01)


def test_cosim_bad_input_exits_2_and_names_it(plant_fmu, tmp_path, capsys):
    out = str(tmp_path / "x")
    assert main(["cosim", "--plant", str(plant_fmu), "--floor", "VC-Z", "--out", out]) == 2
    assert "VC-Z" in capsys.readouterr().err
    assert main(["cosim", "--plant", str(tmp_path / "none.fmu"), "--out", out]) == 2
    assert "none.fmu" in capsys.readouterr().err
    assert main(["cosim", "--out", out]) == 2
    assert "SSP file or --plant" in capsys.readouterr().err
    assert main(["cosim", "--plant", str(plant_fmu), "--floor", "VC-C", "--stop-time", "2",
                 "--out", out]) == 2
    assert "1.26 Hz band" in capsys.readouterr().err  # lines every 0.5 Hz miss that band
    assert main(["cosim", "--plant", str(plant_fmu), "--floor", "VC-C", "--stop-time", "5",
                 "--out", out]) == 2  # refused before the run: 3 s left, segments of 4 s
    assert "less than one H1 segment" in capsys.readouterr().err


def test_plot_and_export(cosim_run, tmp_path, capsys):
    from scipy.io import loadmat

    _, out = cosim_run
    result = RunResult.load(out / "result.npz")
    png = tmp_path / "two.png"
    assert main(["plot", str(out), "--signals", "plant.disp_M1_z,plant.base_z",
                 "--out", str(png)]) == 0
    assert _png(png)
    assert main(["plot", str(out / "result.npz"), "--signals", "plant.nothing"]) == 2
    assert "plant.nothing" in capsys.readouterr().err
    mat = tmp_path / "run.mat"
    assert main(["export", str(out), "--mat", "--out", str(mat)]) == 0
    raw = loadmat(mat)  # an independent reader
    assert_allclose(raw["time"].ravel(), result.time, rtol=0, atol=0)
    assert_allclose(raw["plant_disp_M1_z"].ravel(), result["plant.disp_M1_z"], rtol=0, atol=0)
    names = [str(n[0]) for n in raw["names"].ravel()]
    units = [str(u[0]) if u.size else "" for u in raw["units"].ravel()]
    assert names == result.names and units[names.index("plant.disp_M1_z")] == "m"
    assert json.loads(str(raw["metadata"][0]))["status"] == "completed"
    text = tmp_path / "run.csv"
    assert main(["export", str(out / "result.npz"), "--csv", "--signals", "plant.base_z",
                 "--out", str(text)]) == 0
    assert text.read_text().splitlines()[0] == "time,plant.base_z"
    assert main(["export", str(out), "--mat", "--out", str(tmp_path / "x.csv")]) == 2


def test_effects_lists_the_catalog_with_units_bounds_and_off_values(capsys):
    from avis.physics.effects import available_effects

    assert main(["effects", "--json"]) == 0
    listed = {e["id"]: e for e in json.loads(capsys.readouterr().out)}
    catalog = available_effects()
    assert set(listed) == set(catalog)
    for effect_id, effect in catalog.items():
        got = {p["name"]: p for p in listed[effect_id]["parameters"]}
        for spec in effect.parameters:
            assert got[spec.name]["unit"] == spec.unit
            assert got[spec.name]["off"] == spec.default
            assert tuple(got[spec.name]["bounds"]) == spec.bounds
    # docs/effects.md: a time delay is tau in seconds, off at 0
    tau = {p["name"]: p for p in listed["time_delay"]["parameters"]}["tau"]
    assert tau["unit"] == "s" and tau["off"] == 0.0
    assert main(["effects", "friction"]) == 0
    text = capsys.readouterr().out
    assert "F_c" in text and "[N]" in text and "amplitude dependent" in text
    assert main(["effects", "no_such_effect"]) == 2


def test_table_write_gives_the_reference_table_to_edit(tmp_path, capsys):
    from avis.physics import load_table

    path = tmp_path / "my_table.toml"
    assert main(["table", "--write", str(path)]) == 0
    assert load_table(path) == reference_table()
    assert main(["table", "--write", str(path)]) == 2      # no silent overwrite
    assert "--force" in capsys.readouterr().err
    edited = path.read_text().replace("ks = 11300", "ks = 12000")
    assert edited != path.read_text()
    path.write_text(edited)
    assert load_table(path).parameters()["ks"] == 12000.0
    assert main(["table", "--write", str(path), "--force"]) == 0
    assert load_table(path).parameters()["ks"] == 11300.0


def test_progress_in_a_log_is_a_few_lines_without_carriage_returns():
    from avis.progress import Progress

    log = io.StringIO()
    progress = Progress(100_000, "co-simulation", stream=log, show=True)
    for k in range(0, 100_001, 1024):
        progress.update(k)
    progress.close(100_000)
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and 5 <= len(lines) <= 11
    assert lines[-1].startswith("co-simulation: 100 %")
    tty = io.StringIO()
    progress = Progress(10, "x", stream=tty, show=True, terminal=True)
    progress.update(5)
    progress.close(10)
    assert tty.getvalue().count("\r") == 2 and tty.getvalue().endswith("\n")
    quiet = io.StringIO()
    progress = Progress(10, "x", stream=quiet)  # show=None: silent for a short run
    progress.update(5)
    progress.close(10)
    assert quiet.getvalue() == ""


def test_master_progress_to_a_log(plant_fmu, capsys):
    from avis.harness.master import run
    from avis.harness.transmissibility import closed_loop_system

    system = closed_loop_system(plant_fmu).with_signals(
        {("plant.base_z", "plant.base_z_dot"): np.zeros((5001, 2))})
    run(system, 5.0, STEP, record=["plant.disp_M1_z"], progress=True)
    err = capsys.readouterr().err
    assert "\r" not in err and 1 <= len(err.splitlines()) <= 11


def test_master_md_example_runs(plant_fmu, siso_fmu, tmp_path):
    """docs/master.md's first example, as written, with the FMUs of this test session and
    2 s instead of 60 s: its variable names are the plant's and the contract's."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "master.md").read_text()
    start = text.index("```python\nimport numpy as np")
    code = text[start + len("```python\n"):text.index("```", start + 10)]
    assert "step, stop = 1e-3, 60.0" in code
    code = (code.replace("step, stop = 1e-3, 60.0", "step, stop = 1e-3, 2.0")
            .replace("dist/IsolationTable.fmu", str(plant_fmu))
            .replace("dist/SisoController.fmu", str(siso_fmu))
            .replace("out/closed_loop", str(tmp_path / "closed_loop")))
    namespace: dict = {}
    exec(compile(code, "docs/master.md", "exec"), namespace)  # noqa: S102 - the doc's code
    result = RunResult.load(tmp_path / "closed_loop.npz")
    assert result.completed and result.names == ["plant.disp_M1_z", "plant.base_z",
                                                 "controller.v_A1"]
    assert np.max(np.abs(result["controller.v_A1"])) > 0   # the loop is closed
    assert (tmp_path / "closed_loop.ssp").is_file()


def test_a_diverging_run_keeps_its_rows_and_prints_plain_numbers(plant_fmu, tmp_path, capsys):
    """40 times the SISO gain diverges at 1 ms; the message names the variable with a
    plain number (not np.float64(...)) and the partial run is written."""
    import control as ct

    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import siso_design

    ss = siso_design(TableModel(reference_table())).controller_ss()
    fmu = build_controller_fmu(ct.ss(ss.A, ss.B, 40.0 * ss.C, ss.D), tmp_path / "Loud.fmu")
    out = tmp_path / "diverged"
    assert main(["cosim", "--plant", str(plant_fmu), "--controller", str(fmu), "--floor", "VC-C",
                 "--stop-time", "8", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "divergence at t = " in err and "np.float64" not in err
    partial = RunResult.load(out / "result_partial.npz")
    assert partial.metadata["status"] == "diverged" and 0 < len(partial) < 8001
    assert (out / "result_partial.csv").read_text().startswith("time,")
