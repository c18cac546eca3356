"""The floor inside the .ssp: a native floor-motion source FMU in place of the external input.

Ground truth, each independent of the source FMU:

* its outputs: the BaseMotion samples and ``plant_base_rate`` (numpy) they were built from,
  read back through fmpy (FMI 2 and 3), fmuCheck and fmusim (C hosts, no Python);
* the avis master with the source: the same master with the floor as an external input
  (``drive_base``). Both feed the plant the same doubles at the same calls, so the records
  are equal bit for bit (``np.array_equal``), in Jacobi and in Gauss-Seidel;
* libcosim: runs the .ssp alone (no manipulator, no external signal) and must record what
  the avis master records, to 1e-12 of each signal's peak. Why not bit for bit: libcosim's
  clock counts integer nanoseconds and some of its step sizes differ from h by a few ULPs,
  and the FMUs then use a step matrix that differs in the last bits
  (tests/test_libcosim_closed_loop.py measured at most 3e-14 of peak over 1500 steps); a
  semantic difference is at the 1e-2 level (the floor's value in initialisation passed on
  to the plant: 8e-2 of peak in the first second, measured with
  ``initialization="first-sample"`` against the avis master's default).
"""

from __future__ import annotations

import csv
import json
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from avis.errors import InputError
from avis.harness.disturbances import BaseMotion, sine
from avis.harness.floor_source import (floor_source_fmu, floor_source_motion,
                                       floor_source_system, floor_sources, without_floor_source)
from avis.harness.master import Master
from avis.harness.ssp import read_ssp, ssd_schema_problems, write_ssp
from avis.harness.transmissibility import (closed_loop_system, drive_base, plant_base_rate,
                                           vertical_test_motion)

from support import fmi2_slave
from test_native_plant import NO_PYTHON_ENV, TOOLS, needs_tools

H = 1e-3
NAMES = [f"base_{c}" for c in ("x", "y", "z", "phi_x", "phi_y", "phi_z")]
RATES = [f"{n}_dot" for n in NAMES]
SIGNALS = ("plant.disp_M1_z", "plant.acc1", "controller.v_A1")
LIBCOSIM_RTOL_PEAK = 1e-12  # see the module docstring


def mixed_motion(duration: float = 0.5, seed: int = 7) -> BaseMotion:
    """Random vertical motion plus a sine on x and on phi_y: three moved coordinates."""
    z = vertical_test_motion(duration, H, seed=seed)
    x = sine(2e-7, 13.0, duration=duration, step=H, axis="x")
    tilt = sine(1e-6, 4.0, duration=duration, step=H, axis="phi_y")
    return BaseMotion(z.time, z.position + x.position + tilt.position,
                      z.rate + x.rate + tilt.rate, {"kind": "test", "seed": seed})


@pytest.fixture(scope="module")
def motion() -> BaseMotion:
    return mixed_motion()


@pytest.fixture(scope="module")
def sources(motion, tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("sources")
    out = {}
    for version in (2, 3):
        out[version] = floor_source_fmu(motion, folder / f"Floor{version}.fmu",
                                        fmi_version=version, cross=False)
    out["exact"] = floor_source_fmu(motion, folder / "FloorExact.fmu", base_rate="exact",
                                    cross=False)
    out["error"] = floor_source_fmu(motion, folder / "FloorStrict.fmu", off_grid="error",
                                    cross=False)
    return out


@pytest.fixture(scope="module")
def siso_fmu(tmp_path_factory) -> Path:
    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import siso_design
    from avis.physics import TableModel, reference_table

    return build_controller_fmu(siso_design(TableModel(reference_table())),
                                tmp_path_factory.mktemp("siso") / "SisoController.fmu",
                                cross=False)


# --------------------------------------------------------------------------- the FMU
def samples(motion: BaseMotion, base_rate: str = "secant") -> np.ndarray:
    """(n, 12): what the outputs must be on the grid, in value-reference order."""
    return np.hstack([motion.position, plant_base_rate(motion, base_rate)])


@pytest.mark.parametrize("which", [2, 3, "exact"])
def test_outputs_on_the_grid_are_the_samples_through_fmpy(sources, motion, which):
    from fmpy import simulate_fmu

    result = simulate_fmu(str(sources[which]), stop_time=float(motion.time[-1]), step_size=H,
                          output_interval=H, fmi_type="CoSimulation")
    want = samples(motion, "exact" if which == "exact" else "secant")
    assert len(result) == len(motion)
    for j, name in enumerate(NAMES + RATES):
        assert np.array_equal(result[name], want[:, j]), name  # bit for bit
    assert np.any(want[:, 0]) and np.any(want[:, 2]) and np.any(want[:, 4])  # x, z, phi_y move
    assert not np.any(result["base_y"])  # an unmoved coordinate is exactly zero


def test_model_description_states_the_contract(sources, motion):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    for which in (2, 3, "error"):
        assert validate_fmu(str(sources[which])) == [], which
        md = read_model_description(str(sources[which]))
        out = [v for v in md.modelVariables if v.causality == "output"]
        assert [v.name for v in out] == NAMES + RATES
        assert [v.unit for v in out] == ["m"] * 3 + ["rad"] * 3 + ["m/s"] * 3 + ["rad/s"] * 3
        assert not [v for v in md.modelVariables if v.causality in ("input", "parameter")]
        assert all(u.dependencies == [] for u in md.outputs)  # no direct feedthrough
        ex = md.defaultExperiment
        assert float(ex.startTime) == motion.time[0]
        assert float(ex.stopTime) == motion.time[-1] and float(ex.stepSize) == H
        variable = md.coSimulation.canHandleVariableCommunicationStepSize
        assert variable is (which != "error")
    assert floor_source_motion(sources[2]).metadata["floor_source"]["moved"] == ["x", "z", "phi_y"]


def _slave(fmu: Path, messages: list):
    return fmi2_slave(fmu, "floor", messages)[0]


def test_off_the_grid_the_outputs_ramp_from_the_last_sample(sources, motion):
    """Steps of 0.4 h: between samples the position is p_k + (t - t_k) r_k and the rate
    r_k (the secant: the piecewise-linear interpolant and its slope); on the grid the
    sample itself. The ramp is BaseMotion.ramp with the secant rates."""
    slave = _slave(sources[2], [])
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    secant = BaseMotion(motion.time, motion.position, plant_base_rate(motion))
    t, dt = 0.0, 0.4 * H
    for _ in range(20):
        slave.doStep(t, dt)
        t += dt
        got = np.array(slave.getReal(list(range(12))))
        k = int(np.floor(t / H + 1e-9))
        want_position = secant.ramp(t)
        np.testing.assert_allclose(got[:6], want_position, rtol=1e-15, atol=1e-22)
        assert np.array_equal(got[6:], secant.rate[k])
    slave.terminate()
    slave.freeInstance()


def test_times_outside_the_record_or_off_a_strict_grid_are_errors_naming_the_time(sources, motion):
    from fmpy.fmi1 import FMICallException

    messages: list = []
    slave = _slave(sources["error"], messages)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.doStep(0.0, 2 * H)  # on the grid: accepted
    with pytest.raises(FMICallException):
        slave.doStep(2 * H, 0.5 * H)
    assert any(s == 3 and "t = 0.0025000000000000001 s is between the samples at t = 0.002" in m
               for s, m in messages), messages
    assert slave.getReal([2])[0] == motion.position[2, 2]  # the failed step changed nothing
    slave.freeInstance()

    messages.clear()
    slave = _slave(sources[2], messages)
    end = float(motion.time[-1])
    with pytest.raises(FMICallException):
        slave.setupExperiment(startTime=end + 0.01)
    assert any("is outside the record, which has 501 samples from t = 0 s to t = 0.5 s" in m
               for _, m in messages), messages
    slave.setupExperiment(startTime=end - H)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.doStep(end - H, H)  # to the last sample
    assert np.array_equal(slave.getReal([2, 8]), [motion.position[-1, 2],
                                                  plant_base_rate(motion)[-1, 2]])
    with pytest.raises(FMICallException):
        slave.doStep(end, H)
    assert any("t = 0.501" in m and "outside the record" in m for _, m in messages), messages
    slave.freeInstance()


def test_outputs_are_zero_until_initialisation_ends(sources, motion):
    """The floor reaches the plant at the first step, as in the avis master: an importer
    that passes values on during initialisation (libcosim) passes zeros."""
    slave = _slave(sources[2], [])
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    assert slave.getReal([2, 8]) == [0.0, 0.0]
    slave.exitInitializationMode()
    assert np.array_equal(slave.getReal([2, 8]), samples(motion)[0, [2, 8]])
    slave.freeInstance()


def test_bad_motions_are_refused_by_name(motion, tmp_path):
    uneven = BaseMotion(motion.time * (1 + 1e-3 * (np.arange(len(motion)) % 2)), motion.position,
                        motion.rate)
    with pytest.raises(InputError, match="not uniform: sample 1"):
        floor_source_fmu(uneven, tmp_path / "F.fmu", cross=False)
    with pytest.raises(InputError, match="off_grid 'nearest' must be one of ramp, error"):
        floor_source_fmu(motion, tmp_path / "F.fmu", off_grid="nearest", cross=False)
    with pytest.raises(InputError, match="must be written to a .fmu file"):
        floor_source_fmu(motion, tmp_path / "F.zip", cross=False)
    assert not (tmp_path / "F.fmu").exists()


# --------------------------------------------------------------------------- C hosts
def _read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    data = np.array(rows[1:], dtype=float)
    return {h.strip('"'): data[:, i] for i, h in enumerate(rows[0])}


@needs_tools
def test_c_hosts_load_the_source_and_read_the_samples(sources, motion, tmp_path):
    """fmuCheck (FMI 2) and fmusim (FMI 2 and 3) with no Python in their environment:
    no error, and the CSV they write holds the samples. fmuCheck writes 17 significant
    digits (exact); fmusim 16 (%.16g: within 1e-15 of the value, relative)."""
    stop = float(motion.time[-1])
    n = len(motion) - 1
    want = samples(motion)
    check = subprocess.run([str(TOOLS / "fmuCheck.linux64"), "-h", repr(H), "-s", repr(stop),
                            "-n", str(n), "-o", str(tmp_path / "check.csv"), str(sources[2])],
                           capture_output=True, text=True, env=NO_PYTHON_ENV, cwd=tmp_path,
                           timeout=120)
    report = check.stdout + check.stderr
    assert check.returncode == 0, report[-2000:]
    assert "0 Error(s)" in report and "0 warning(s) and error(s)" in report, report[-1500:]
    got = _read_csv(tmp_path / "check.csv")
    assert np.allclose(got["time"], motion.time, rtol=0, atol=1e-12)
    for j, name in enumerate(NAMES + RATES):
        assert np.array_equal(got[name], want[:, j]), name
    for version in (2, 3):
        out = tmp_path / f"sim{version}.csv"
        sim = subprocess.run([str(TOOLS / "fmusim"), "--interface-type", "cs",
                              "--output-interval", repr(H), "--stop-time", repr(stop),
                              "--output-file", str(out), str(sources[version])],
                             capture_output=True, text=True, env=NO_PYTHON_ENV, cwd=tmp_path,
                             timeout=120)
        assert sim.returncode == 0, (sim.stdout[-2000:], sim.stderr[-2000:])
        got = _read_csv(out)
        assert len(got["time"]) == len(motion)
        for j, name in enumerate(NAMES + RATES):
            peak = np.max(np.abs(want[:, j]))
            assert np.max(np.abs(got[name] - want[:, j])) <= 1e-15 * peak, name


# --------------------------------------------------------------------------- systems
def test_floor_source_system_replaces_the_external_base_input(plant_fmu, siso_fmu, motion,
                                                             tmp_path):
    loop = closed_loop_system(plant_fmu, siso_fmu)
    inside = floor_source_system(loop, motion, tmp_path / "Floor.fmu", cross=False)
    assert [c.name for c in inside.components] == ["plant", "controller", "floor"]
    assert inside.external_inputs == ()
    driven = {c.end: c.start for c in inside.connections if c.start.startswith("floor.")}
    # the placeholder drove z; the motion also moves x and phi_y
    assert driven == {f"plant.base_{c}{d}": f"floor.base_{c}{d}"
                      for c in ("x", "z", "phi_y") for d in ("", "_dot")}
    assert set(inside.keep_start) == {f"plant.base_{c}{d}" for c in ("y", "phi_x", "phi_z")
                                      for d in ("", "_dot")}
    assert floor_sources(inside) == ["floor"]
    external = drive_base(loop, motion)
    assert set(external.keep_start) == set(inside.keep_start)
    assert set(external.external_inputs[0].targets) == set(driven)
    # a second floor replaces the first; without it the placeholders come back
    again = floor_source_system(inside, mixed_motion(seed=8), tmp_path / "Floor2.fmu",
                                cross=False)
    assert [c.name for c in again.components] == ["plant", "controller", "floor"]
    bare = without_floor_source(again, "floor")
    assert [c.name for c in bare.components] == ["plant", "controller"]
    assert set(bare.external_inputs[0].targets) == set(driven)
    with pytest.raises(InputError, match="component 'controller' that is not a floor source"):
        floor_source_system(loop, motion, tmp_path / "F3.fmu", component="controller",
                            cross=False)


@pytest.mark.parametrize("ordering, fmi_version", [("jacobi", 2), ("gauss-seidel", 2),
                                                   ("jacobi", 3)])
def test_master_with_the_source_records_what_it_records_with_the_external_input(
        plant_fmu, siso_fmu, tmp_path, ordering, fmi_version):
    """Bit for bit: the plant gets the same doubles at the same calls either way (the
    source as an FMI 2 or an FMI 3 FMU beside the FMI 2 plant)."""
    motion = vertical_test_motion(2.0, H, seed=3)
    loop = closed_loop_system(plant_fmu, siso_fmu)
    record = [*SIGNALS, "plant.base_z", "plant.base_z_dot"]
    runs = {}
    for label, system in (("external", drive_base(loop, motion)),
                          ("source", floor_source_system(loop, motion, tmp_path / "F.fmu",
                                                         fmi_version=fmi_version,
                                                         cross=False))):
        with Master(system) as master:
            runs[label] = master.run(2.0, H, ordering=ordering, record=record, progress=False)
    for name in record:
        assert np.max(np.abs(runs["external"][name])) > 0, name
        assert np.array_equal(runs["source"][name], runs["external"][name]), name
    assert np.array_equal(runs["source"]["plant.base_z"], motion.position[:, 2])


# --------------------------------------------------------------------------- the .ssp
def test_ssp_with_the_floor_inside_validates_and_reads_back(plant_fmu, siso_fmu, motion,
                                                          tmp_path):
    inside = floor_source_system(closed_loop_system(plant_fmu, siso_fmu), motion,
                                 tmp_path / "Floor.fmu", cross=False)
    path = write_ssp(inside, tmp_path / "loop.ssp", stop_time=0.5, step=H)
    with zipfile.ZipFile(path) as zf:
        assert ssd_schema_problems(zf.read("SystemStructure.ssd")) == []
        assert "resources/floor.fmu" in zf.namelist()
    system, experiment = read_ssp(path, extract_to=tmp_path / "x")
    assert system.external_inputs == ()  # nothing left for a master to supply
    assert floor_sources(system) == ["floor"]
    back = floor_source_motion(system.component("floor").fmu)
    for field in ("time", "position", "rate"):
        assert np.array_equal(getattr(back, field), getattr(motion, field)), field
    assert back.metadata["seed"] == motion.metadata["seed"]


def _run_libcosim(ssp_path, names, n_steps):
    pytest.importorskip("libcosimpy")
    from test_libcosim_closed_loop import run_libcosim

    return run_libcosim(ssp_path, names, n_steps)


def _assert_close_to_peak(theirs, ours, names, rtol) -> float:
    """The largest difference relative to each signal's peak (asserted <= rtol)."""
    worst = 0.0
    for name in names:
        peak = float(np.max(np.abs(ours[name])))
        assert peak > 0.0, name
        error = float(np.max(np.abs(theirs[name] - ours[name]))) / peak
        assert error <= rtol, (name, error)
        worst = max(worst, error)
    return worst


@pytest.mark.parametrize("initialization", ["zero", "first-sample"])
def test_libcosim_runs_the_disturbed_loop_from_the_ssp_alone(plant_fmu, siso_fmu, tmp_path,
                                                            initialization):
    """No manipulator, no signal: libcosim runs the archive. With the default
    (``initialization="zero"``) it records what the avis master records with the external
    input; with ``"first-sample"`` what the master records with
    ``inputs_at_start="before-outputs"`` (the floor's t0 value passed on in
    initialisation)."""
    n = 1500
    motion = vertical_test_motion(n * H, H, seed=3)
    loop = closed_loop_system(plant_fmu, siso_fmu)
    inside = floor_source_system(loop, motion, tmp_path / "Floor.fmu", cross=False,
                                 initialization=initialization)
    ssp = write_ssp(inside, tmp_path / "loop.ssp", stop_time=n * H, step=H)
    theirs = _run_libcosim(ssp, SIGNALS + ("floor.base_z", "plant.base_z"), n)
    start = "after-outputs" if initialization == "zero" else "before-outputs"
    with Master(drive_base(loop, motion)) as master:
        ours = master.run(n * H, H, record=list(SIGNALS), progress=False, inputs_at_start=start)
    worst = _assert_close_to_peak(theirs, ours, SIGNALS, LIBCOSIM_RTOL_PEAK)
    assert np.array_equal(theirs["floor.base_z"], motion.position[:n + 1, 2])
    # libcosim shows an input at t_k as held over the step that ended there (docs/master.md)
    assert np.array_equal(theirs["plant.base_z"][1:], motion.position[:n, 2])
    assert theirs["plant.base_z"][0] == (0.0 if initialization == "zero" else motion.position[0, 2])
    # the other start: a semantic difference, far above the tolerance
    other = "before-outputs" if start == "after-outputs" else "after-outputs"
    with Master(drive_base(loop, motion)) as master:
        wrong = master.run(n * H, H, record=list(SIGNALS), progress=False, inputs_at_start=other)
    off = {name: float(np.max(np.abs(theirs[name] - wrong[name])) / np.max(np.abs(wrong[name])))
           for name in SIGNALS}
    assert min(off.values()) > 1e-2, off
    print(f"libcosim vs avis ({initialization}, {start}): {worst:.1e} of peak; against "
          f"{other}: " + ", ".join(f"{k} {v:.1e}" for k, v in off.items()))


@pytest.mark.slow
def test_transmissibility_from_the_libcosim_run_matches_the_avis_one(plant_fmu, siso_fmu,
                                                                    tmp_path):
    """Plant + SISO under 24 s of random vertical motion: the .ssp the transmissibility
    run writes (floor inside) run by libcosim gives the same H1 estimate as the avis run
    (signals within 1e-12 of peak, so H to 1e-9 relative, coherence to 1e-9), and the
    estimate is the closed loop's (the avis H1 within 0.3 dB of the sampled model,
    1.5-50 Hz, the check the main job makes; measured: 0.11 dB)."""
    from avis.controllers.design import siso_design
    from avis.controllers.sampled_loop import sampled_transmissibility
    from avis.harness.disturbances import excited_band
    from avis.harness.transmissibility import cosimulate_transmissibility
    from avis.physics import TableModel, reference_table
    from avis.spectra import h1_estimate

    duration, segment, settle = 24.0, 4.0, 2.0
    n = round(duration / H)
    motion = vertical_test_motion(duration, H, seed=11)
    ssp = tmp_path / "table_siso.ssp"
    run = cosimulate_transmissibility(closed_loop_system(plant_fmu, siso_fmu), motion,
                                      segment_s=segment, settle_s=settle, ssp_path=ssp,
                                      floor_inside=True, progress=False)
    # the floor's output: libcosim samples an input after the step, before the transfer
    theirs = _run_libcosim(ssp, ("plant.disp_M1_z", "floor.base_z"), n)
    assert np.array_equal(theirs["floor.base_z"], run.result["plant.base_z"])
    _assert_close_to_peak(theirs, run.result, ["plant.disp_M1_z"], LIBCOSIM_RTOL_PEAK)
    keep = np.arange(n + 1) * H >= settle
    estimate = h1_estimate(theirs["floor.base_z"][keep], theirs["plant.disp_M1_z"][keep],
                           1.0 / H, segment_s=segment).band(*excited_band(motion))
    assert np.array_equal(estimate.frequency_hz, run.estimate.frequency_hz)
    np.testing.assert_allclose(estimate.H, run.estimate.H, rtol=1e-9)
    np.testing.assert_allclose(estimate.coherence, run.estimate.coherence, rtol=0, atol=1e-9)
    model = TableModel(reference_table())
    # from 1.5 Hz: below, 5 averages of 4 s segments leave ~0.4 dB of estimator scatter
    band = (run.estimate.frequency_hz >= 1.5) & (run.estimate.frequency_hz <= 50.0)
    f = run.estimate.frequency_hz[band]
    sampled = sampled_transmissibility(model, siso_design(model), H, f, base_rate="secant")
    error_db = np.abs(20 * np.log10(np.abs(run.estimate.H[band]) / np.abs(sampled)))
    assert error_db.max() < 0.3, error_db.max()
    print(f"libcosim vs avis: max |dH|/|H| "
          f"{np.max(np.abs(estimate.H / run.estimate.H - 1)):.1e}; avis vs sampled model "
          f"{error_db.max():.3f} dB (1.5-50 Hz)")


# --------------------------------------------------------------------------- the command line
def test_avis_cosim_writes_the_floor_into_the_ssp_and_runs_it_back(plant_fmu, siso_fmu,
                                                                  tmp_path):
    """``avis cosim --ssp`` writes a valid .ssp with the floor inside; ``avis cosim`` of it
    without ``--floor`` runs that floor (the same signals, bit for bit, as the run that
    wrote it, which equal a run without ``--ssp``); ``--floor`` replaces it."""
    from avis.cli import main
    from avis.harness.results import RunResult

    common = ["--stop-time", "6", "--segment", "2", "--step", repr(H)]
    assert main(["cosim", "--plant", str(plant_fmu), "--floor", "VC-C", *common, "--ssp",
                 str(tmp_path / "x.zip"), "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()  # refused before running
    ssp = tmp_path / "table_siso_floor.ssp"
    assert main(["cosim", "--plant", str(plant_fmu), "--controller", str(siso_fmu), "--floor",
                 "VC-C", *common, "--ssp", str(ssp), "--out", str(tmp_path / "a")]) == 0
    assert main(["cosim", "--plant", str(plant_fmu), "--controller", str(siso_fmu), "--floor",
                 "VC-C", *common, "--out", str(tmp_path / "external")]) == 0
    assert main(["cosim", str(ssp), "--segment", "2", "--out", str(tmp_path / "b")]) == 0
    assert main(["cosim", str(ssp), "--floor", "VC-A", "--segment", "2",
                 "--out", str(tmp_path / "c")]) == 0
    with zipfile.ZipFile(ssp) as zf:
        assert ssd_schema_problems(zf.read("SystemStructure.ssd")) == []
        assert "resources/floor.fmu" in zf.namelist()
    a, b, c, ext = (RunResult.load(tmp_path / d / "result.npz")
                    for d in ("a", "b", "c", "external"))
    for name in ("plant.disp_M1_z", "plant.base_z", "controller.v_A1"):
        assert np.array_equal(a[name], ext[name]), name
        assert np.array_equal(b[name], a[name]), name
    assert not np.array_equal(c["plant.base_z"], a["plant.base_z"])
    meta = [json.loads((tmp_path / d / "metadata.json").read_text()) for d in "abc"]
    assert [m["summary"]["floor_inside"] for m in meta] == ["floor", "floor", None]
    assert meta[0]["summary"]["floor"] == meta[1]["summary"]["floor"] == "VC-C on z (seed 1)"
    assert meta[2]["summary"]["floor"].startswith("VC-A")
    assert "floor.base_z" not in b.names  # the source is not recorded by default
    assert (meta[0]["summary"]["axes"]["z"]["transmissibility_peak_db"]
            == meta[1]["summary"]["axes"]["z"]["transmissibility_peak_db"])
