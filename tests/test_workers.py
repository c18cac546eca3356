"""The diagnosis's worker processes (avis.diagnosis.workers): results in order and the
same as in one process, a dead worker or an unpicklable result costs nothing, Ctrl-C
stops the workers, and a diagnosis on two workers equals the one on one, number for
number."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from avis.diagnosis import workers
from avis.diagnosis.diagnose import diagnose
from avis.diagnosis.workers import JOBS_ENV, default_jobs, ordered_map, resolve_jobs

from support import default_sigint, interrupt
from test_diagnose import analytic_campaign

PARENT = os.getpid()
forking = pytest.mark.skipif(not workers._forking(), reason="workers need fork (Linux)")


def _square_and_pid(x):
    return x * x, os.getpid()


def _slow_square_and_pid(x):
    time.sleep(0.2)  # long enough for both workers to take calls, on a busy machine too
    return x * x, os.getpid()


@forking
def test_results_come_back_in_the_items_order_from_other_processes():
    items = list(range(12))
    out = ordered_map(_slow_square_and_pid, items, 2, cost=lambda x: x % 5)
    assert [v for v, _ in out] == [x * x for x in items]
    pids = {p for _, p in out}
    assert PARENT not in pids and len(pids) == 2


def test_one_job_runs_here_and_gives_the_same_results():
    out = ordered_map(_square_and_pid, range(5), 1)
    assert out == [(x * x, PARENT) for x in range(5)]


def test_progress_counts_every_call():
    seen = []
    ordered_map(_square_and_pid, range(7), 2, done=seen.append)
    assert sorted(seen) == list(range(1, 8))


def _fails_on_odd(x):
    if x % 2:
        raise ValueError(f"odd {x}")
    return x


def test_the_first_error_in_items_order_is_raised():
    for jobs in (1, 2):
        with pytest.raises(ValueError, match="odd 1"):
            ordered_map(_fails_on_odd, [0, 4, 1, 3], jobs)


def _dies_in_a_worker(x):
    if x == 3 and os.getpid() != PARENT:
        os._exit(17)  # a worker killed (out of memory, a signal)
    return x + 100


@forking
def test_a_dead_worker_costs_no_result():
    assert ordered_map(_dies_in_a_worker, range(6), 2) == [x + 100 for x in range(6)]


def _unpicklable(x):
    return (x, lambda: x) if os.getpid() != PARENT else (x, "made here")


@forking
def test_a_result_that_does_not_pickle_is_made_here():
    out = ordered_map(_unpicklable, range(3), 2)
    assert out == [(x, "made here") for x in range(3)]


def _nested(x):
    return ordered_map(_square_and_pid, [x], 2)[0][1] == os.getpid()


@forking
def test_no_workers_inside_a_worker():
    assert all(ordered_map(_nested, range(4), 2))


def test_jobs_are_checked_and_the_environment_names_itself(monkeypatch):
    monkeypatch.delenv(JOBS_ENV, raising=False)
    assert default_jobs() == len(os.sched_getaffinity(0))
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="jobs must be a positive integer"):
            resolve_jobs(bad)
    monkeypatch.setenv(JOBS_ENV, "two")
    with pytest.raises(ValueError, match="AVIS_JOBS='two'"):
        resolve_jobs(None)
    monkeypatch.setenv(JOBS_ENV, "3")
    assert default_jobs() == 3 == resolve_jobs(None)


@forking
def test_ctrl_c_stops_the_workers_and_reaches_the_caller(tmp_path):
    """SIGINT to the diagnosing process (what Ctrl-C sends the whole process group; the
    workers ignore it) raises KeyboardInterrupt there within a second, and no worker
    is left running."""
    pids = tmp_path / "pids"
    script = textwrap.dedent(f"""
        import os, time
        from avis.diagnosis.workers import ordered_map
        def slow(x):
            with open({str(pids)!r}, "a") as f:
                f.write(f"{{os.getpid()}}\\n")
            time.sleep(60)
        try:
            ordered_map(slow, range(4), 2)
        except KeyboardInterrupt:
            print("interrupted", flush=True)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                            preexec_fn=default_sigint)
    deadline = time.monotonic() + 120  # the interpreter and numpy start on a busy machine
    while (not pids.exists() or len(pids.read_text().split()) < 2) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(pids.read_text().split()) == 2, "the two workers did not start"
    t0 = time.monotonic()
    out, _ = interrupt(proc, timeout=60)
    assert "interrupted" in out and time.monotonic() - t0 < 15
    time.sleep(0.5)
    for pid in map(int, pids.read_text().split()):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        with open(f"/proc/{pid}/stat") as stat:  # a zombie not yet reaped is stopped too
            assert stat.read().split()[2] == "Z", f"worker {pid} still running"


def test_a_fit_pickles_without_its_model_and_rebuilds_the_same_responses():
    from avis.diagnosis.effect_fit import CampaignData
    from avis.diagnosis.engine import RefitEngine
    from avis.diagnosis.diagnose import DiagnoseOptions, resolve_fit_set
    from avis.identification.residuals import MeasurementWeights

    campaign = analytic_campaign([("time_delay", {"tau": 1e-3})])
    fitset = resolve_fit_set(campaign.table)
    data = CampaignData(campaign, (0.5, 100.0), MeasurementWeights())
    engine = RefitEngine(data, campaign.table, fitset.fitted, DiagnoseOptions(), ties=fitset.ties)
    fit = engine.fit_nominal({n: campaign.table.parameters()[n] for n in fitset.fitted},
                             max_nfev=3)
    copy = pickle.loads(pickle.dumps(fit))
    assert copy.model is not fit.model and copy.chi2 == fit.chi2
    np.testing.assert_array_equal(copy.theta, fit.theta)
    np.testing.assert_array_equal(data.residuals(copy.model), data.residuals(fit.model))


def _same(a, b) -> tuple[str, str]:
    da, db = a.to_dict(), b.to_dict()
    da.pop("elapsed_s"), db.pop("elapsed_s")
    return json.dumps(da, sort_keys=True, default=str), json.dumps(db, sort_keys=True, default=str)


@pytest.mark.slow
@forking
def test_a_diagnosis_on_two_workers_equals_the_one_on_one():
    """Screens, polishes, refits made ahead and pairs: the two-worker diagnosis of a
    campaign with two hidden effects gives the same ranking, numbers and verdict, to
    the last digit, as the one-process one."""
    campaign = analytic_campaign([("time_delay", {"tau": 1.2e-3}),
                                  ("reaction_mass", {"m_a": 0.4, "k_a": 0.4 * (2 * np.pi * 30) ** 2, "d_a": 6.0})],
                                 seed=5)
    effects = ["time_delay", "actuator_lag", "reaction_mass"]
    one = diagnose(campaign, effects=effects, uncertain=False, jobs=1)
    two = diagnose(campaign, effects=effects, uncertain=False, jobs=2)
    assert any(" + " in c.label for c in one.ranking), "pairs were tried"
    a, b = _same(one, two)
    assert a == b


def test_the_cli_refuses_a_bad_jobs_count(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "avis.cli", "diagnose", str(tmp_path / "none"),
                           "--jobs", "0"], capture_output=True, text=True)
    assert proc.returncode == 2 and "--jobs: expected a positive integer, got '0'" in proc.stderr


def _in_a_daemon(queue):
    queue.put([p for _, p in ordered_map(_square_and_pid, range(3), 2)])


@forking
def test_a_daemonic_process_runs_the_calls_itself():
    """A multiprocessing (or Dask) worker is daemonic and may not have children: the
    calls run in it, one after the other."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_in_a_daemon, args=(queue,), daemon=True)
    proc.start()
    pids = queue.get(timeout=30)
    proc.join(30)
    assert proc.exitcode == 0 and set(pids) == {proc.pid}
