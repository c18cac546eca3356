"""Sweeps on real Dask clusters: a LocalCluster of 2 workers, a scheduler and two workers
started here as separate processes (the ``--scheduler`` path), resume after a killed
sweep, a failing run among good ones, and both example specs (shortened by overrides).

Ground truth for the co-simulated numbers: the exact sampled closed loop of the plant and
controller (:func:`avis.controllers.sampled_loop.sampled_transmissibility`), which the
master's loop must reproduce; the runs' H1 estimates of a noise-free loop agree with it.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from avis.sweep import load_spec, read_results, run, spec_from_dict
from avis.sweep.fmus import prepare_fmus
from avis.sweep.store import Journal
from support import default_sigint

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
#: short runs for CI: 8 s simulated (6 s analysed); third-octave bands from 4 Hz, whose
#: resolution a 6 s record allows (the 1 Hz band needs 17 s)
SHORT = {"cosim.duration_s": 8.0, "outputs.vc_bands_hz": [4.0, 80.0]}
#: runs long enough (about 0.1 s each) that a sweep interrupted after its first runs is
#: still running when the signal arrives
INTERRUPTED = {"cosim.duration_s": 60.0, "outputs.vc_bands_hz": [4.0, 80.0]}


@pytest.fixture(scope="module")
def client():
    from avis.sweep import local_client

    client, cluster = local_client(2)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def siso_fmus(tmp_path_factory) -> Path:
    """DIR/fmus of the SISO example, built once and copied into each test's DIR."""
    folder = tmp_path_factory.mktemp("siso_fmus")
    prepare_fmus(load_spec(EXAMPLES / "sweep-siso-gains.toml").setup, folder)
    return folder


def _seed_fmus(fmus: Path, out: Path) -> None:
    shutil.copytree(fmus, out / "fmus")


def _analytic_peak_db(table, design, step: float, f_hz: np.ndarray) -> float:
    from avis.controllers.sampled_loop import sampled_transmissibility
    from avis.physics import TableModel

    H = sampled_transmissibility(TableModel(table), design, step, f_hz, ordering="jacobi",
                                 base_rate="secant")
    return float(20 * np.log10(np.max(np.abs(H))))


def test_siso_example_on_a_local_cluster_and_its_resume(client, siso_fmus, tmp_path):
    """The 16 runs of the example (8 s each): every peak transmissibility is the exact
    sampled loop's within 0.5 dB (H1 of a noise-free loop; 0.25 Hz bins); rerunning
    skips all 16 and changes no row."""
    from avis.sweep.tasks import nominal_design
    from avis.physics import reference_table

    out = tmp_path / "siso"
    _seed_fmus(siso_fmus, out)
    outcome = run(EXAMPLES / "sweep-siso-gains.toml", client=client, out=out, overrides=SHORT,
                  say=lambda _m: None)
    assert (outcome.total, outcome.skipped, outcome.ran, outcome.ok) == (16, 0, 16, 16)
    rows, description = read_results(out / "results.parquet")
    assert len(rows) == 16 and {r["status"] for r in rows} == {"ok"}
    assert [r["index"] for r in rows] == list(range(16))
    assert description["name"] == "siso-gains-vc-c" and len(description["grid"]) == 2
    f = np.arange(4, 201) * 0.25  # 1-50 Hz on the estimate's 0.25 Hz bins
    table = reference_table()
    text = load_spec(EXAMPLES / "sweep-siso-gains.toml").setup.table_text
    for r in rows:
        design = nominal_design(text, "siso", {
            "leak_hz": 0.5, "stiffness_ratio": r["design.stiffness_ratio"],
            "damping_ratio": r["design.damping_ratio"]})
        want = _analytic_peak_db(table, design, 1e-3, f)
        assert abs(r["peak_transmissibility_db"] - want) < 0.5, (r, want)
        assert r["stable"] is True and r["spectral_radius"] < 1.0
        assert r["rms_reduction_db"] > 0.0  # every design here isolates in 1-80 Hz
    # more sky-hook stiffness and damping: a lower peak (ends of the grid)
    by = {(r["design.stiffness_ratio"], r["design.damping_ratio"]): r for r in rows}
    assert by[(2.0, 0.8)]["peak_transmissibility_db"] < by[(0.25, 0.2)]["peak_transmissibility_db"] - 10

    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.count("data:image/png;base64,") >= 8
    assert (out / "report" / "heatmap_peak_transmissibility_db.png").stat().st_size > 5000

    again = run(EXAMPLES / "sweep-siso-gains.toml", client=client, out=out, overrides=SHORT,
                say=lambda _m: None)
    assert (again.skipped, again.ran) == (16, 0)
    rows2, _ = read_results(out / "results.parquet")
    assert [r["finished_utc"] for r in rows2] == [r["finished_utc"] for r in rows]
    assert [r["key"] for r in rows2] == [r["key"] for r in rows]


def test_one_failing_run_among_good_ones(client, siso_fmus, tmp_path):
    """A run that diverges (negative sky-hook damping on A1: the analytic loop is unstable
    too) and one with a non-physical table are recorded with their errors; the good runs
    around them complete, and the CLI's exit status says some failed."""
    spec = spec_from_dict({
        "name": "failing", "kind": "cosim",
        "cosim": {"controller": "siso", "duration_s": 6.0},
        "outputs": {"metrics": ["transmissibility", "stability"], "artefacts": True},
        "case": [{"design.damping_ratio": 0.5}, {"controller.kd_A1": -400.0},
                 {"table.ks": -1.0}, {"design.damping_ratio": 0.7}]},
        source=str(tmp_path / "failing.toml"))
    out = tmp_path / "failing"
    _seed_fmus(siso_fmus, out)
    outcome = run(spec, client=client, out=out, say=lambda _m: None)
    rows, _ = read_results(out / "results.parquet")
    assert [r["status"] for r in rows] == ["ok", "diverged", "error", "ok"]
    assert outcome.ok == 2 and outcome.failed == 2
    diverged, bad = rows[1], rows[2]
    assert diverged["error_type"] == "DivergenceError" and "divergence at t =" in diverged["error"]
    assert diverged["stable"] is False and diverged["spectral_radius"] > 1.0
    assert diverged["peak_transmissibility_db"] is None
    assert bad["error_type"] == "TableError" and "ks" in bad["error"]
    assert rows[0]["stable"] is True and rows[0]["peak_transmissibility_db"] is not None

    # per-run artefacts of the good runs: the recorded response and the H1 estimate
    from avis.harness.results import RunResult

    for r in (rows[0], rows[3]):
        folder = out / r["artefacts"]
        recorded = RunResult.load(folder / "run.npz")
        assert recorded.time[-1] == pytest.approx(6.0) and "plant.disp_M1_z" in recorded.signals
        table = np.loadtxt(folder / "transmissibility.csv", delimiter=",", skiprows=1)
        peak = table[(table[:, 0] >= 1.0) & (table[:, 0] <= 50.0), 1].max()
        assert 20 * np.log10(peak) == pytest.approx(r["peak_transmissibility_db"], abs=1e-6)
    assert rows[1].get("artefacts") is None and rows[2].get("artefacts") is None

    again = run(spec, client=client, out=out, say=lambda _m: None)
    assert (again.skipped, again.ran) == (4, 0)  # failed runs count as done ...
    retried = run(spec, client=client, out=out, retry_failed=True, say=lambda _m: None)
    assert (retried.skipped, retried.ran, retried.failed) == (2, 2, 2)  # ... unless retried

    from avis.cli import main

    assert main(["sweep", "--report", str(out)]) == 0
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "Failed runs (2)" in html and "DivergenceError" in html and "TableError" in html


def _processes_in_group(pgid: int) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            pids.append(int(entry.name))
    return pids


def _start_sweep(siso_fmus, out: Path, cwd: Path) -> tuple[subprocess.Popen, Journal]:
    """`avis sweep` of the SISO gains example (short runs, one worker, one run per task, so
    that the runs finish one by one while the test interrupts it) into ``out``, in its own
    process group; with the journal it writes."""
    _seed_fmus(siso_fmus, out)
    cmd = [sys.executable, "-m", "avis.cli", "sweep", str(EXAMPLES / "sweep-siso-gains.toml"),
           "--out", str(out), "--workers", "1", "--no-report", "--batch", "1"]
    cmd += [f"--set={k}={json.dumps(v)}" for k, v in INTERRUPTED.items()]
    process = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               start_new_session=True, cwd=cwd, preexec_fn=default_sigint)
    return process, Journal(out / "runs.jsonl")


def _wait_for_runs(process: subprocess.Popen, journal: Journal, n: int) -> None:
    """Until the journal holds ``n`` runs (the sweep still running, within 300 s)."""
    deadline = time.monotonic() + 300
    while len(journal.load()) < n:
        assert process.poll() is None, process.stderr.read().decode()
        assert time.monotonic() < deadline, f"the sweep did not finish {n} runs in 300 s"
        time.sleep(0.2)


def _assert_group_gone(pid: int) -> None:
    """Within 10 s, no process of the group ``pid`` is left running."""
    for _ in range(100):
        if not _processes_in_group(pid):
            break
        time.sleep(0.1)
    assert not _processes_in_group(pid)


def test_resume_after_a_killed_sweep(client, siso_fmus, tmp_path):
    """`avis sweep` is killed (SIGKILL to its process group: the CLI, its scheduler and
    worker) after a few runs; the same sweep then runs only what is missing."""
    out = tmp_path / "killed"
    process, journal = _start_sweep(siso_fmus, out, tmp_path)
    try:
        _wait_for_runs(process, journal, 3)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=60)
        process.stderr.close()
    _assert_group_gone(process.pid)
    before = journal.load()
    assert 3 <= len(before) < 16
    assert not (out / "results.parquet").exists()

    outcome = run(EXAMPLES / "sweep-siso-gains.toml", client=client, out=out,
                  overrides=INTERRUPTED, report=False, say=lambda _m: None)
    assert outcome.skipped == len(before) and outcome.ran == 16 - len(before)
    rows, _ = read_results(out / "results.parquet")
    assert len(rows) == 16 and {r["status"] for r in rows} == {"ok"}
    for r in rows:  # the runs done before the kill were not run again
        if r["key"] in before:
            assert r["finished_utc"] == before[r["key"]]["finished_utc"]


def test_ctrl_c_saves_what_finished_and_exits_130(siso_fmus, tmp_path):
    """SIGINT to `avis sweep` while runs are under way: exit status 130, the runs that
    finished are in results.parquet (the same as in the journal), the cluster is closed."""
    out = tmp_path / "interrupted"
    process, journal = _start_sweep(siso_fmus, out, tmp_path)
    try:
        _wait_for_runs(process, journal, 2)
        os.kill(process.pid, signal.SIGINT)
        assert process.wait(timeout=120) == 130
        err = process.stderr.read().decode()
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=60)
        process.stderr.close()
    assert "interrupted after" in err and "run the same command again to resume" in err
    rows, _ = read_results(out / "results.parquet")
    done = journal.load()
    assert 2 <= len(rows) < 16 and {r["key"] for r in rows} == set(done)
    _assert_group_gone(process.pid)  # no worker or scheduler process left behind


def _start(cmd: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=open(log, "wb"),
                            start_new_session=True)


def _stop(processes: list[subprocess.Popen]) -> None:
    for p in processes:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in processes:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=30)


def _start_scheduler(tmp_path: Path) -> tuple[list[subprocess.Popen], str]:
    """A Dask scheduler started on 127.0.0.1 (any free port) as a process of its own;
    returns ``([process], address)`` once its scheduler file names the address."""
    scheduler_file = tmp_path / "scheduler.json"
    processes = [_start([sys.executable, "-m", "distributed.cli.dask_scheduler",
                         "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                         "--scheduler-file", str(scheduler_file)], tmp_path / "scheduler.log")]
    try:
        deadline = time.monotonic() + 120
        while not scheduler_file.exists() or not scheduler_file.read_text():
            assert processes[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "the scheduler did not start in 120 s"
            time.sleep(0.2)
    except BaseException:
        _stop(processes)
        raise
    return processes, json.loads(scheduler_file.read_text())["address"]


def test_scheduler_path_with_a_scheduler_and_two_worker_processes(tmp_path):
    """A scheduler and two workers (no nanny, one thread each) are started here on
    127.0.0.1; `avis sweep --scheduler` runs the Monte Carlo example (4 draws, 6 s) on
    them: every row names one of those two worker processes."""
    processes, address = _start_scheduler(tmp_path)
    try:
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            processes.append(_start([sys.executable, "-m", "distributed.cli.dask_worker",
                                     address, "--host", "127.0.0.1", "--nthreads", "1",
                                     "--no-nanny", "--no-dashboard", "--name", f"w{i}"],
                                    tmp_path / f"worker{i}.log"))
        from distributed import Client

        with Client(address, timeout=60) as probe:
            probe.wait_for_workers(2, timeout=120)
        out = tmp_path / "mc"
        cli = subprocess.run(
            [sys.executable, "-m", "avis.cli", "sweep", str(EXAMPLES / "montecarlo-mimo.toml"),
             "--out", str(out), "--scheduler", address, "--set", "random.draws=4",
             "--set", "cosim.duration_s=6", "--json"],
            capture_output=True, text=True, timeout=600, cwd=tmp_path)
        assert cli.returncode == 0, cli.stderr
        summary = json.loads(cli.stdout)
        assert (summary["total"], summary["ok"], summary["failed"]) == (4, 4, 0)
        rows, _ = read_results(out / "results.parquet")
        worker_pids = {p.pid for p in processes[1:]}
        used = {int(r["worker"].rsplit(":", 1)[1]) for r in rows}
        assert used and used <= worker_pids, (used, worker_pids)
        assert all(r["stable"] for r in rows)
    finally:
        _stop(processes[1:])
        _stop(processes[:1])
    assert all(p.poll() is not None for p in processes)


def test_worker_malloc_setting_on_local_and_own_workers(client, tmp_path):
    """The local cluster's workers run with MALLOC_MMAP_THRESHOLD_ (and Dask's own
    MALLOC_TRIM_THRESHOLD_); a `dask worker` with its nanny, started by the test with the
    variable exported as docs/sweeps.md says, has it in its worker process too."""
    from distributed import Client

    from avis.sweep.runner import WORKER_MMAP_THRESHOLD

    def malloc_environ():
        return (os.environ.get("MALLOC_MMAP_THRESHOLD_"), os.environ.get("MALLOC_TRIM_THRESHOLD_"))

    assert set(client.run(malloc_environ).values()) == {(str(WORKER_MMAP_THRESHOLD), "65536")}
    processes, address = _start_scheduler(tmp_path)
    try:
        env = {**os.environ, "MALLOC_MMAP_THRESHOLD_": "33554432"}
        processes.append(subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--host",
             "127.0.0.1", "--nthreads", "1", "--no-dashboard"], env=env,
            stdout=subprocess.DEVNULL, stderr=open(tmp_path / "worker.log", "wb"),
            start_new_session=True))
        with Client(address, timeout=60) as probe:
            probe.wait_for_workers(1, timeout=120)
            seen = probe.run(malloc_environ)
            pids = probe.run(os.getpid)
        assert list(seen.values()) == [("33554432", "65536")], seen
        assert processes[1].pid not in pids.values()  # the nanny's worker process, not the nanny
    finally:
        _stop(processes[1:])
        _stop(processes[:1])


def test_montecarlo_example_against_the_sampled_loop(client, tmp_path):
    """6 of the example's 64 draws (8 s runs): the plants are the identified covariance's
    draws (every identified parameter varies), the MIMO loop designed on the nominal
    table stays stable on each, and each co-simulated peak is the exact sampled loop's
    of that drawn plant within 0.5 dB."""
    from avis.physics import load_table
    from avis.sweep.tasks import nominal_design

    out = tmp_path / "mc"
    overrides = {"random.draws": 6, "cosim.duration_s": 8.0}
    outcome = run(EXAMPLES / "montecarlo-mimo.toml", client=client, out=out,
                  overrides=overrides, say=lambda _m: None)
    assert (outcome.total, outcome.ok) == (6, 6)
    spec = load_spec(EXAMPLES / "montecarlo-mimo.toml", overrides)
    rows, description = read_results(out / "results.parquet")
    params = spec.random.covariance.parameters
    assert len(params) == 20 and description["random"]["draws"] == 6
    nominal = load_table(EXAMPLES / "identified-reference" / "identified_table.toml")
    design = nominal_design(spec.setup.table_text, "mimo", {})
    f = np.arange(4, 201) * 0.25
    for r, draw in zip(rows, spec.assignments()):
        assert [r[f"table.{p}"] for p in params] == [draw[f"table.{p}"] for p in params]
        assert all(r[f"table.{p}"] != nominal.parameters()[p] for p in params)
        assert r["stable"] is True and r["spectral_radius"] < 1.0
        plant = nominal.with_parameters({p: r[f"table.{p}"] for p in params})
        want = _analytic_peak_db(plant, design, 1e-3, f)
        assert abs(r["peak_transmissibility_db"] - want) < 0.5, (r["index"], want)
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "Monte Carlo" in html and (out / "report" /
                                      "distribution_peak_transmissibility_db.png").is_file()


def test_a_worker_that_aborts_at_exit_is_not_a_failed_run(siso_fmus, tmp_path):
    """pythonfmu 0.7 FMUs can abort a process at interpreter exit. Here each worker is
    made to abort (os.abort in atexit) after its runs: the nanny reports the signal when
    the cluster closes, and the sweep's results, delivered before, are all ok."""
    from avis.sweep import local_client

    records: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record):
            records.append(record.getMessage())

    handler = Collect(level=logging.INFO)
    nanny_log = logging.getLogger("distributed.nanny")
    client, cluster = local_client(2)
    nanny_log.addHandler(handler)
    old_level = nanny_log.level
    nanny_log.setLevel(logging.INFO)
    try:
        spec = spec_from_dict({"name": "abort", "kind": "cosim",
                               "cosim": {"controller": "siso", "duration_s": 6.0},
                               "outputs": {"metrics": ["stability", "transmissibility"]},
                               "case": [{"design.damping_ratio": 0.4},
                                        {"design.damping_ratio": 0.6}]},
                              source=str(tmp_path / "abort.toml"))
        out = tmp_path / "abort"
        _seed_fmus(siso_fmus, out)
        outcome = run(spec, client=client, out=out, say=lambda _m: None)
        assert client.run(_abort_at_exit)
    finally:
        client.close()
        cluster.close()
        nanny_log.removeHandler(handler)
        nanny_log.setLevel(old_level)
    assert any("killed by signal 6" in m for m in records), records
    rows, _ = read_results(out / "results.parquet")
    assert outcome.ok == 2 and [r["status"] for r in rows] == ["ok", "ok"]


def _abort_at_exit() -> int:
    import atexit

    atexit.register(os.abort)
    return os.getpid()


def test_identify_runs_recover_each_drawn_truth(client, tmp_path):
    """kind = identify on analytic campaigns (the vertical group's six parameters fitted):
    3 drawn values of ks x 2 noise seeds. Each
    run's campaign is made from its own drawn table, so each fit recovers that run's ks
    (within 5 standard errors), and the reported error is identified / drawn - 1."""
    spec = spec_from_dict({
        "name": "identify-mc", "kind": "identify",
        "identify": {"campaign": "analytic", "table": "reference", "starts": 1,
                     "noise": {"averages": 20},
                     "parameters": ["e1", "e2", "e3", "e4", "ks", "d3"]},
        "grid": [{"variable": "noise.seed", "values": [1, 2]}],
        "random": {"draws": 3, "seed": 4,
                   "variable": [{"variable": "table.ks", "normal": [11300.0, 500.0]}]}},
        source=str(tmp_path / "identify.toml"))
    outcome = run(spec, client=client, out=tmp_path / "identify", say=lambda _m: None)
    assert (outcome.total, outcome.ok) == (6, 6)
    rows, _ = read_results(tmp_path / "identify" / "results.parquet")
    drawn = sorted({r["table.ks"] for r in rows})
    assert len(drawn) == 3 and drawn[-1] - drawn[0] > 100.0
    for r in rows:
        assert abs(r["value.ks"] - r["table.ks"]) < 5 * r["standard_error.ks"], r
        assert r["error.ks"] == pytest.approx(r["value.ks"] / r["table.ks"] - 1, rel=1e-9)
        assert 0.0 <= r["coverage_2se"] <= 1.0 and r["reduced_chi2"] < 2.0
    assert (tmp_path / "identify" / "report.html").is_file()


def test_diagnose_runs_on_campaign_folders_and_a_hidden_effect(client, tmp_path):
    """kind = diagnose: a campaign folder without any effect (its files travel with the
    task) is diagnosed as missing nothing; an analytic campaign with a hidden time delay
    of 1.7 ms is diagnosed as time_delay with its value."""
    from avis.identification.campaign_io import save_campaign
    from avis.identification.synthetic import SyntheticNoise, analytic_campaign
    from avis.physics import reference_table

    save_campaign(analytic_campaign(reference_table(), noise=SyntheticNoise(), seed=3),
                  tmp_path / "clean")
    few = ["time_delay", "actuator_lag", "sensor_highpass"]
    folder = spec_from_dict({"name": "batch", "kind": "diagnose",
                             "diagnose": {"effects": few, "pairs": False},
                             "case": [{"campaign": "clean"}]},
                            base_dir=tmp_path, source=str(tmp_path / "batch.toml"))
    hidden = spec_from_dict({"name": "hidden", "kind": "diagnose",
                             "diagnose": {"campaign": "analytic", "effects": few, "pairs": False,
                                          "hidden": [{"id": "time_delay", "tau": 1e-3}]},
                             "grid": [{"variable": "hidden.time_delay.tau", "values": [1.7e-3]}]},
                            source=str(tmp_path / "hidden.toml"))
    run(folder, client=client, out=tmp_path / "batch", say=lambda _m: None)
    run(hidden, client=client, out=tmp_path / "hidden", say=lambda _m: None)
    (clean,), _ = read_results(tmp_path / "batch" / "results.parquet")
    assert clean["status"] == "ok", clean["error"]
    assert clean["verdict"] == "no_missing_effect" and clean["campaign"] == "clean"
    (found,), _ = read_results(tmp_path / "hidden" / "results.parquet")
    assert found["status"] == "ok", found["error"]
    assert found["verdict"] == "missing_effect" and found["effect"] == "time_delay"
    assert found["found"] is True
    assert found["estimate.time_delay.tau"] == pytest.approx(1.7e-3, rel=0.02)
    assert found["chi2_before"] > 10 * found["chi2_after"]


class _CrashOnDamping:
    """Worker plugin: a run with design.damping_ratio == 0.66 aborts its worker process,
    as an FMU that crashes would (re-applied in every restarted worker)."""

    name = "avis-test-crash"

    def setup(self, worker):
        import avis.sweep.tasks as tasks

        original = tasks.run_task

        def crashing(task, *args):
            if task.assignment.get("design.damping_ratio") == 0.66:
                os.abort()
            return original(task, *args)

        # the tasks name avis.sweep.tasks.run_task; the worker resolves it here
        tasks.run_task = crashing

    def teardown(self, worker):
        pass


def test_a_run_that_kills_its_worker_is_recorded_and_the_sweep_goes_on(siso_fmus, tmp_path):
    """One run aborts every worker process it runs on (injected: os.abort inside the run,
    where an FMU crash would happen). Dask retries it on another worker, then gives up
    (allowed-failures = 1); the run is recorded as KilledWorker and the others are ok."""
    import dask
    from distributed.diagnostics.plugin import WorkerPlugin

    from avis.sweep import local_client

    plugin = type("CrashPlugin", (_CrashOnDamping, WorkerPlugin), {})()
    with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                          "distributed.scheduler.worker-saturation": 1.0}):
        client, cluster = local_client(2)
    try:
        client.register_plugin(plugin)
        spec = spec_from_dict({"name": "crash", "kind": "cosim",
                               "cosim": {"controller": "siso", "duration_s": 6.0},
                               "outputs": {"metrics": ["transmissibility"]},
                               "case": [{"design.damping_ratio": z}
                                        for z in (0.4, 0.66, 0.5, 0.6)]},
                              source=str(tmp_path / "crash.toml"))
        out = tmp_path / "crash"
        _seed_fmus(siso_fmus, out)
        outcome = run(spec, client=client, out=out, say=lambda _m: None)
    finally:
        client.close()
        cluster.close()
    rows, _ = read_results(out / "results.parquet")
    assert [r["status"] for r in rows] == ["ok", "error", "ok", "ok"], [
        (r["status"], r["error_type"], (r["error"] or "")[:300]) for r in rows]
    assert rows[1]["error_type"] == "KilledWorker" and "worker process" in rows[1]["error"]
    assert outcome.ok == 3 and outcome.failed == 1


def test_batch_size_rule():
    """batch_size: one or two runs per task until a duration is known; then TARGET_TASK_S
    worth of runs, capped by a share of what is queued and by MAX_BATCH (hand-counted
    cases)."""
    from avis.sweep.runner import MAX_BATCH, TARGET_TASK_S, batch_size

    assert TARGET_TASK_S == 0.5
    assert batch_size([], 100, 2) == 2                      # nothing known yet: two ...
    assert batch_size([], 15, 2) == 2                       # ... when 8 per thread wait
    assert batch_size([], 8, 2) == 1                        # ceil(8 / 8) = 1
    assert batch_size([], 100, 100) == 1
    assert batch_size([0.05, 0.06, 0.07], 100, 2) == 8      # 0.5 // 0.06 = 8 < 25 = 100/4
    assert batch_size([0.05, 0.06, 0.07], 12, 2) == 3       # share ceil(12 / 4) = 3
    assert batch_size([0.06], 1, 2) == 1
    assert batch_size([0.8, 0.9], 100, 2) == 1              # long runs go alone
    assert batch_size([1e-4], 10_000, 100) == MAX_BATCH     # 0.5 // 1e-4 = 5000, cap 32
    assert batch_size([0.0], 10_000, 1) == MAX_BATCH
    # the median of the last 64 runs: one slow outlier does not change it
    assert batch_size([0.05] * 10 + [30.0], 1000, 2) == 10


def test_runs_travel_in_batches_and_a_crash_inside_one_is_found(siso_fmus, tmp_path):
    """``batch=3``: six runs go three to a Dask task (``task_runs`` 3 in each row). Then
    ``batch=4`` with a run that aborts every worker it runs on, in the second batch: the
    batch is split and its runs sent again alone, so only that run is recorded as
    KilledWorker and the other seven are ok."""
    import dask
    from distributed.diagnostics.plugin import WorkerPlugin

    from avis.sweep import local_client

    def spec_of(name, dampings):
        return spec_from_dict({"name": name, "kind": "cosim",
                               "cosim": {"controller": "siso", "duration_s": 6.0},
                               "outputs": {"metrics": ["transmissibility"]},
                               "case": [{"design.damping_ratio": z} for z in dampings]},
                              source=str(tmp_path / f"{name}.toml"))

    with dask.config.set({"distributed.scheduler.allowed-failures": 1,
                          "distributed.scheduler.worker-saturation": 1.0}):
        client, cluster = local_client(2)
    try:
        _seed_fmus(siso_fmus, tmp_path / "three")
        run(spec_of("three", [0.30, 0.32, 0.34, 0.36, 0.38, 0.40]), client=client,
            out=tmp_path / "three", batch=3, say=lambda _m: None)
        client.register_plugin(type("CrashPlugin", (_CrashOnDamping, WorkerPlugin), {})())
        _seed_fmus(siso_fmus, tmp_path / "crash")
        outcome = run(spec_of("crash", [0.30, 0.32, 0.34, 0.36, 0.38, 0.66, 0.40, 0.42]),
                      client=client, out=tmp_path / "crash", batch=4, say=lambda _m: None)
    finally:
        client.close()
        cluster.close()
    three, _ = read_results(tmp_path / "three" / "results.parquet")
    assert [(r["status"], r["task_runs"]) for r in three] == [("ok", 3)] * 6
    rows, _ = read_results(tmp_path / "crash" / "results.parquet")
    assert [r["status"] for r in rows] == ["ok"] * 5 + ["error"] + ["ok"] * 2, [
        (r["status"], r["error_type"], (r["error"] or "")[:200]) for r in rows]
    assert rows[5]["error_type"] == "KilledWorker" and rows[5]["task_runs"] is None
    assert outcome.ok == 7 and outcome.failed == 1
