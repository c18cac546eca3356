"""Foreign FMUs in worker processes, and FMU files the master must refuse or survive.

Probe rows of issue 10 pinned here (each test fails on the code before the worker process):

* a controller whose doStep segfaults, calls os._exit(0) or never returns: the master raises
  FmuCrashError / FmuTimeoutError naming the FMU, the call, the time and the signal or exit
  status, with the rows up to that step; ``avis check-controller`` exits 1 with a message, by
  itself, within its timeout (it died with 139, exited 0 silently, or hung);
* an FMU file named ``Plänt 100%.fmu`` works in the master, ``avis measure`` and
  ``avis check-controller`` (pythonfmu FMUs crashed in fmi2Instantiate on the
  percent-encoded resource URI of such an extraction folder);
* FmuStatusError carries the FMU's log lines;
* a file that is not a zip archive, or an FMU without a binary for this platform, is refused
  by name as bad input (exit 2), not a traceback.

Ground truth for the kept rows: the crashing toys output ``v_A1 = t + h`` after each step
from ``t`` (tests/fmu_toys.py), so the partial result is known exactly.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from avis.errors import FmuCrashError, FmuStatusError, FmuTimeoutError, InputError
from avis.harness.fmu_instance import is_avis_built
from avis.harness.master import run
from avis.harness.system import Component, Connection, System, SystemCheckError

from fmu_toys import build_crashing_controller, build_toy

H = 0.01
FAIL_TIME = 0.05  # s: the toys fail in the step from t = 0.05 s, after 5 good steps
INPUTS = [f"controller.acc{i}" for i in range(1, 9)]


@pytest.fixture(scope="module")
def crashing(tmp_path_factory):
    folder = tmp_path_factory.mktemp("crashing")
    return {kind: build_crashing_controller(kind, folder) for kind in ("segfault", "exit", "hang")}


@pytest.fixture(scope="module")
def toys(tmp_path_factory):
    folder = tmp_path_factory.mktemp("isolation_toys")
    return {name: build_toy(name, folder) for name in
            ("avis_toy_lowpass", "avis_toy_gain", "avis_toy_failing")}


def controller_alone(fmu: Path) -> System:
    return System([Component("controller", fmu, {"fail_time": FAIL_TIME})], keep_start=INPUTS)


def assert_rows_until_failure(result) -> None:
    """Rows at t = 0 .. 0.05 s: every point before the failing step from 0.05 s, whose row
    is written before the step; the values are exactly v_A1(t_k) = t_k (the toy's law)."""
    assert result.metadata["status"] in ("fmu-crashed", "fmu-timeout")
    times = result.time
    assert len(times) == 6
    np.testing.assert_allclose(times, H * np.arange(6), rtol=0, atol=1e-15)
    np.testing.assert_allclose(result["controller.v_A1"], times, rtol=0, atol=1e-15)


# ------------------------------------------------------------------------------ the master
@pytest.mark.parametrize("kind", ["segfault", "exit"])
def test_master_reports_a_crashing_or_exiting_fmu_and_keeps_the_rows(crashing, kind):
    system = controller_alone(crashing[kind])
    with pytest.raises(FmuCrashError) as caught:
        run(system, 1.0, H, record=["controller.v_A1"])
    error = caught.value
    assert error.component == "controller" and error.function == "fmi2DoStep"
    assert error.time == pytest.approx(FAIL_TIME, abs=1e-15)
    text = str(error)
    assert str(crashing[kind]) in text and "fmi2DoStep" in text and "t = 0.05" in text
    if kind == "segfault":
        assert error.signal == 11 and error.exit_status is None and "SIGSEGV" in text
    else:
        assert error.signal is None and error.exit_status == 0 and "exited with status 0" in text
    assert_rows_until_failure(error.result)


def test_master_stops_a_hanging_fmu_after_its_timeout(crashing):
    with pytest.raises(FmuTimeoutError) as caught:
        run(controller_alone(crashing["hang"]), 1.0, H, record=["controller.v_A1"], timeout=1.0)
    error = caught.value
    assert error.function == "fmi2DoStep" and error.timeout == 1.0
    assert error.time == pytest.approx(FAIL_TIME, abs=1e-15)
    assert "did not return within 1 s" in str(error) and str(crashing["hang"]) in str(error)
    assert_rows_until_failure(error.result)


def test_foreign_fmus_run_in_workers_and_give_the_same_numbers(toys, tmp_path):
    """A loop of the project's own toys (in process) equals, bit for bit, the same loop with
    every FMU in a worker (one round trip per step and FMU): the protocol moves values
    exactly and keeps the Jacobi and Gauss-Seidel orderings."""
    system = System(
        [Component("plant", toys["avis_toy_lowpass"], {"tau": 0.004, "gain": 2.0, "y0": 1.0}),
         Component("controller", toys["avis_toy_gain"], {"k": 0.8})],
        [Connection("plant.y", "controller.y"), Connection("controller.u", "plant.u")],
        keep_start=["controller.r"])
    record = ["plant.y", "controller.u", "plant.u"]
    for ordering in ("jacobi", "gauss-seidel"):
        local = run(system, 0.3, 1e-3, record=record, ordering=ordering)
        isolated = run(system, 0.3, 1e-3, record=record, ordering=ordering, isolate="all")
        assert local.metadata["isolated"] == [] and isolated.metadata["isolated"] == [
            "controller", "plant"]
        for name in record:
            np.testing.assert_array_equal(isolated[name], local[name])
        assert abs(local["plant.y"]).max() > 0.1  # the loop does something


def test_which_fmus_avis_built(toys, plant_fmu, crashing):
    from fmpy import read_model_description

    assert is_avis_built(read_model_description(str(plant_fmu), validate=False))
    assert is_avis_built(read_model_description(str(toys["avis_toy_gain"]), validate=False))
    assert not is_avis_built(read_model_description(str(crashing["exit"]), validate=False))
    system = System([Component("plant", toys["avis_toy_lowpass"]),
                     Component("controller", crashing["exit"], {"fail_time": 10.0})],
                    keep_start=["plant.u"] + INPUTS)
    result = run(system, 0.02, H)
    assert result.metadata["isolated"] == ["controller"]
    assert result.metadata["components"]["plant"]["avis_built"] is True


def test_fmu_status_error_carries_the_fmu_log(toys):
    system = System([Component("bad", toys["avis_toy_failing"], {"fail_time": FAIL_TIME})])
    for isolate in ("none", "all"):
        with pytest.raises(FmuStatusError) as caught:
            run(system, 1.0, H, isolate=isolate)
        error = caught.value
        assert any("toy failure" in line for line in error.log), (isolate, error.log)
        assert "FMU log:" in str(error) and "toy failure" in str(error)
        assert len(error.result) == 6


# ------------------------------------------------------------------------------ check-controller
def _avis(*args: str, cwd: Path, timeout: float = 240) -> subprocess.CompletedProcess:
    """``avis ...`` in its own process (a crash of the checker must not take pytest with it);
    ``timeout`` turns a hang into a test failure."""
    return subprocess.run([sys.executable, "-m", "avis.cli", *args], capture_output=True,
                          text=True, timeout=timeout, cwd=cwd)


@pytest.mark.parametrize("kind, expected", [
    ("segfault", "killed by signal 11 (SIGSEGV) in fmi2DoStep at t = 0.005 s"),
    ("exit", "exited with status 0 in fmi2DoStep at t = 0.005 s"),
    ("hang", "fmi2DoStep at t = 0.005 s did not return within 2 s"),
])
def test_check_controller_fails_a_controller_that_crashes_exits_or_hangs(crashing, tmp_path,
                                                                        kind, expected):
    done = _avis("check-controller", str(crashing[kind]), "--timeout", "2", cwd=tmp_path)
    assert done.returncode == 1, (done.returncode, done.stdout, done.stderr)
    assert expected in done.stdout and "did not complete" in done.stdout, done.stdout
    assert "1 error(s)" in done.stdout


# ------------------------------------------------------------------------------ awkward file names
STRANGE = "Plänt 100%.fmu"


def test_master_runs_an_fmu_named_with_non_ascii_percent_and_space(toys, tmp_path):
    """In its own process with the FMU in the master's process (isolate="none"), where the
    percent-encoded resource URI made pythonfmu crash in fmi2Instantiate."""
    strange = tmp_path / STRANGE
    shutil.copy(toys["avis_toy_lowpass"], strange)
    script = (
        "import sys\n"
        "from avis.harness.master import run\n"
        "from avis.harness.system import Component, System\n"
        f"system = System([Component('plant', {str(strange)!r}, {{'y0': 1.0, 'tau': 0.01}})],"
        " keep_start=['plant.u'])\n"
        "result = run(system, 0.01, 1e-3, isolate='none')\n"
        "print(repr(float(result['plant.y'][-1])))\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert done.returncode == 0, (done.returncode, done.stderr)
    assert float(done.stdout) == pytest.approx(math.exp(-1.0), rel=1e-12)  # y0 e^{-t/tau}


def test_measure_and_check_controller_accept_such_a_file_name(plant_fmu, tmp_path):
    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import siso_design
    from avis.physics import TableModel, reference_table

    plant = tmp_path / STRANGE
    shutil.copy(plant_fmu, plant)
    done = _avis("measure", "--fmu", str(plant), "--tests", "1", "--duration", "4",
                 "--segment", "2", "--settle", "0.5", str(tmp_path / "campaign"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "campaign" / "campaign.toml").is_file()
    controller = tmp_path / "controllers" / STRANGE
    controller.parent.mkdir()
    build_controller_fmu(siso_design(TableModel(reference_table())), controller)
    done = _avis("check-controller", str(controller), cwd=tmp_path)
    assert done.returncode == 0 and "conforms" in done.stdout, (done.stdout, done.stderr)


# ------------------------------------------------------------------------------ files that are no FMUs
def _without_binaries(source: Path, target: Path) -> Path:
    with zipfile.ZipFile(source) as zin, zipfile.ZipFile(target, "w") as zout:
        for info in zin.infolist():
            if not info.filename.startswith("binaries/"):
                zout.writestr(info, zin.read(info))
    return target


def test_not_a_zip_and_no_binary_are_bad_input_naming_the_file(plant_fmu, toys, tmp_path):
    junk = tmp_path / "junk.fmu"
    junk.write_text("not an FMU")
    bare = _without_binaries(toys["avis_toy_lowpass"], tmp_path / "bare.fmu")
    for fmu, fragment in ((junk, "not a zip archive"), (bare, "no binary binaries/linux64/")):
        with pytest.raises(SystemCheckError) as caught:
            run(System([Component("plant", fmu)], keep_start=["plant.u"]), 0.01, 1e-3)
        assert isinstance(caught.value, InputError)
        assert str(fmu) in str(caught.value) and fragment in str(caught.value)
    plant_bare = _without_binaries(plant_fmu, tmp_path / "plant_bare.fmu")
    for fmu, fragment in ((junk, "not a zip archive"), (plant_bare, "no binary")):
        done = _avis("measure", "--fmu", str(fmu), "--tests", "1", str(tmp_path / "out"),
                     cwd=tmp_path)
        assert done.returncode == 2, (done.returncode, done.stderr)
        assert str(fmu) in done.stderr and fragment in done.stderr
        assert "Traceback" not in done.stderr


def test_check_controller_names_a_missing_binary_for_this_platform(crashing, tmp_path):
    from avis.controllers.contract import check_controller_fmu

    windows = tmp_path / "windows_only.fmu"  # pythonfmu ships linux64 and win64 binaries
    with zipfile.ZipFile(crashing["exit"]) as zin, zipfile.ZipFile(windows, "w") as zout:
        for info in zin.infolist():
            if not info.filename.startswith("binaries/linux64/"):
                zout.writestr(info, zin.read(info))
    problems = check_controller_fmu(windows)
    errors = [p for p in problems if p.severity == "error"]
    assert len(errors) == 1, [str(p) for p in problems]
    assert (str(windows) in errors[0].message and "binaries/linux64/ExitController.so" in
            errors[0].message and "win64" in errors[0].message)
    assert [p.severity for p in check_controller_fmu(windows, run=False)] == ["warning"]
