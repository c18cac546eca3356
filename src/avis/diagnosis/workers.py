"""The independent fits of one diagnosis on several cores (forked worker processes).

A diagnosis screens every candidate from its own starts, and each screening depends
only on the nominal fit it builds on; the refits of the best candidates depend only on
their screened fits. :func:`ordered_map` runs such a list of calls in ``jobs`` worker
processes and returns the results in the list's order, so the diagnosis makes the same
decisions in the same order, on the same numbers, as it does in one process: the
workers are forked from the diagnosing process (they inherit the campaign, the fits so
far and the call, nothing is re-read), run single-threaded BLAS (inherited) and send
back their results pickled. A :class:`~avis.diagnosis.effect_fit.FitOutcome` pickles
without its model, which is rebuilt from its parameter space and theta.

Where workers cannot be used, the calls run in this process, one after the other, with
the same results: ``jobs=1``; a platform without ``fork`` (Windows; macOS's default is
spawn, and fork is not used there); inside a worker (no nesting); in a daemonic process
(a multiprocessing or Dask worker's, which may not have children). A worker that dies
(killed, out of memory) costs no result: the calls it did not return run here, as does
a call whose result does not pickle (a user effect pickle cannot find by its module).

``jobs`` defaults to the environment variable ``AVIS_JOBS`` if set, else the cores
this process may use. Ctrl-C reaches the diagnosing process only (the workers ignore
it); they are stopped and the interrupt goes on.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Sequence

from ..errors import InputError

__all__ = ["default_jobs", "resolve_jobs", "ordered_map", "JOBS_ENV"]

#: environment variable giving the default number of worker processes
JOBS_ENV = "AVIS_JOBS"

_CALL: tuple[Callable[[Any], Any], Sequence[Any]] | None = None  # the forked workers' call
_IN_WORKER = False


def default_jobs() -> int:
    """``AVIS_JOBS`` if set (a positive integer), else the cores this process may use."""
    text = os.environ.get(JOBS_ENV, "").strip()
    if text:
        try:
            value = int(text)
        except ValueError:
            raise InputError(f"{JOBS_ENV}={text!r}: expected a positive integer") from None
        if value < 1:
            raise InputError(f"{JOBS_ENV}={text!r}: expected a positive integer")
        return value
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not Linux
        return max(1, os.cpu_count() or 1)


def resolve_jobs(jobs: int | None) -> int:
    """``jobs`` checked (a positive integer), or :func:`default_jobs` for None."""
    if jobs is None:
        return default_jobs()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise InputError(f"jobs must be a positive integer, got {jobs!r}")
    return jobs


def _forking() -> bool:
    """Workers can be forked here: Linux, not inside a worker, and not in a daemonic
    process (a Dask or multiprocessing worker's, which may not have children)."""
    return (not _IN_WORKER and sys.platform.startswith("linux")
            and "fork" in multiprocessing.get_all_start_methods()
            and not multiprocessing.current_process().daemon)


def _start_worker() -> None:
    global _IN_WORKER
    _IN_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)


#: what a worker sends for a result that does not pickle (a user effect defined where
#: pickle cannot find it): the call is made again in the diagnosing process
_UNPICKLABLE = b""


def _run(index: int) -> bytes:
    fn, items = _CALL  # type: ignore[misc]
    result = fn(items[index])
    try:
        return pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:  # noqa: BLE001 - any failure to pickle: computed again here
        return _UNPICKLABLE


def ordered_map(fn: Callable[[Any], Any], items: Sequence[Any], jobs: int = 1, *,
                cost: Callable[[Any], float] | None = None,
                done: Callable[[int], None] | None = None) -> list[Any]:
    """``[fn(item) for item in items]``, on up to ``jobs`` worker processes.

    ``cost``: an estimate of each call's cost; the dearest are started first (a long
    call started last would leave the other workers idle at the end). ``done(n)`` is
    called in this process with the number of calls finished so far (progress).
    An exception raised by ``fn`` is raised here (the first in ``items`` order).
    """
    global _CALL
    items = list(items)
    results: dict[int, Any] = {}
    failures: dict[int, BaseException] = {}
    workers = min(jobs, len(items))
    if workers > 1 and _forking():
        order = sorted(range(len(items)), key=lambda i: -cost(items[i])) if cost else \
            list(range(len(items)))
        _CALL = (fn, items)
        pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork"),
                                   initializer=_start_worker)
        try:
            pending = {pool.submit(_run, i): i for i in order}
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    i = pending.pop(future)
                    error = future.exception()  # BrokenProcessPool: a worker died
                    if error is None and future.result() != _UNPICKLABLE:
                        try:
                            results[i] = pickle.loads(future.result())
                        except Exception:  # noqa: BLE001 - computed again here below
                            pass
                    elif error is not None and not isinstance(error, BrokenProcessPool):
                        failures[i] = error  # raised in items order below
                    if done is not None:
                        done(len(results) + len(failures))
        finally:
            _CALL = None
            processes = list((getattr(pool, "_processes", None) or {}).values())
            interrupted = sys.exc_info()[0] is not None
            if interrupted:  # Ctrl-C or an error here: stop the workers now
                for process in processes:
                    process.terminate()
            pool.shutdown(wait=not interrupted, cancel_futures=True)
    for i, item in enumerate(items):
        if i in results or i in failures:
            continue
        try:
            results[i] = fn(item)
        except Exception as exc:  # noqa: BLE001 - raised in items order below
            failures[i] = exc
        if done is not None:
            done(len(results) + len(failures))
    if failures:
        raise failures[min(failures)]
    return [results[i] for i in range(len(items))]
