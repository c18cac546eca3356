"""The master's stepping loop compiled to C: the same FMI calls without Python between them.

When every FMU of a run is in the master's process and every external input is an array,
:class:`avis.harness.master.Master` steps the FMUs from C (``fastloop/avis_loop.c``) instead
of its Python loop. The C loop makes the calls of the Python loop, in the same order and
with the same arguments: per FMU one batched set per FMI type, ``doStep``, one batched get
per type, values converted between the master's float64 array and each FMI type as numpy
converts them. Results are the same bit for bit (``tests/test_fast_loop.py``).

* **Compiled at first use** with the system C compiler (:func:`find_compiler`: ``$CC``,
  else ``cc``, else ``gcc``) into the per-user cache of avis's native binaries
  (``$AVIS_NATIVE_CACHE``, default ``~/.cache/avis/native``, see
  :mod:`avis.build_scripts.native.compiler`), under a hash of the source, the compiler
  and its flags: later runs and processes load it without compiling. With the cache
  ``off`` it is compiled into a temporary folder once per process.
* **Called with ctypes** for a chunk of steps at a time (about 20 ms of work), so that
  Python keeps the progress bar, Ctrl-C and the error reporting; the C function returns at
  the step where a call fails, the divergence rule trips or an FMU asks to stop, and
  :class:`LoopEvent` says which.
* **What it steps**: FMI 2 and FMI 3 co-simulation FMUs loaded with FMPy in this process
  (:class:`~avis.harness.fmu_instance.FmuInstance`, which describes its bound calls as a
  :class:`~avis.harness.fmu_instance.NativeStep`), every exchanged type (FMI 2 Real,
  Integer, Enumeration, Boolean; FMI 3 Float32/64, Int8..UInt64, Enumeration, Boolean),
  Jacobi and Gauss-Seidel, external inputs given as arrays, decimated recording, the
  divergence rule, stop requests (fmi2Discard with fmi2Terminated, fmi3's
  ``terminateSimulation``). pythonfmu FMUs are ordinary FMI libraries to it.

Examples
--------
>>> from avis.harness.fast_loop import load_library, LoopUnavailable   # doctest: +SKIP
>>> try:
...     library = load_library()
... except LoopUnavailable as why:
...     print("the Python loop runs:", why)
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shlex
import shutil
import subprocess
import tempfile
import threading
import time
from ctypes import POINTER, c_double, c_int32, c_int64, c_void_p
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from avis.build_scripts.native.compiler import cache_dir

from .fmu_instance import NativeStep

__all__ = ["ENVIRONMENT", "SOURCE", "CompiledLoop", "LoopEvent", "LoopUnavailable",
           "compile_command", "find_compiler", "load_library"]

#: ``AVIS_FAST_LOOP=0`` makes the master run its Python loop.
ENVIRONMENT = "AVIS_FAST_LOOP"
#: the C source of the loop (package data)
SOURCE = Path(__file__).resolve().parent / "fastloop" / "avis_loop.c"
_ABI = 1  # AVIS_LOOP_ABI in the source
_FLAGS = ("-shared", "-fPIC", "-O2", "-std=c99", "-ffp-contract=off", "-fno-fast-math")
_CHUNK_SECONDS = 0.02  # wall time of one call: Ctrl-C and progress answer within about that

# Event codes and call codes of avis_loop.c
_CHUNK, _DIVERGED, _FAILED, _TERMINATED = 0, 1, 2, 3
_CALL_DO_STEP, _CALL_GET = -1, 100000
# Element codes of avis_loop.c (T_FLOAT64 ...): one per ctypes type of an exchanged FMI type
_ELEMENT = {ctypes.c_double: 0, ctypes.c_float: 1, ctypes.c_int8: 2, ctypes.c_uint8: 3,
            ctypes.c_int16: 4, ctypes.c_uint16: 5, ctypes.c_int32: 6, ctypes.c_uint32: 7,
            ctypes.c_int64: 8, ctypes.c_uint64: 9, ctypes.c_bool: 10}


class LoopUnavailable(Exception):
    """The compiled loop cannot be used here (no C compiler, it did not compile or load);
    the message says why."""


# ---------------------------------------------------------------------------- the library
def find_compiler() -> str | None:
    """The C compiler to build the loop with: ``$CC`` (a command line, e.g. ``ccache gcc``),
    else ``cc``, else ``gcc`` on the PATH; None if there is none."""
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def compile_command(compiler: str, out: Path) -> list[str]:
    """The command that compiles :data:`SOURCE` into the shared library ``out``. FMA
    contraction and fast-math stay off: ``t0 + k*h`` must round as in Python."""
    return [*shlex.split(compiler), *_FLAGS, "-o", str(out), str(SOURCE), "-lm"]


def _cache_key(compiler: str) -> str:
    """Hash of what the binary depends on: the source, the flags, the compiler (its path
    and its version banner) and the machine."""
    try:
        banner = subprocess.run([*shlex.split(compiler), "--version"], capture_output=True,
                                text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        banner = ""
    digest = hashlib.sha256()
    for part in (SOURCE.read_bytes(), " ".join(_FLAGS).encode(), compiler.encode(),
                 banner.encode(), platform.machine().encode(), platform.system().encode()):
        digest.update(part + b"\0")
    return "loop-" + digest.hexdigest()[:32]


# per compiler: the loaded library, or why it could not be built (not retried every run)
_loaded: dict[str, ctypes.CDLL | LoopUnavailable] = {}
_lock = threading.Lock()


def load_library() -> ctypes.CDLL:
    """The compiled loop, built at first use (see the module docstring); raises
    :class:`LoopUnavailable` with the reason when there is no compiler or the build fails."""
    compiler = find_compiler()
    if compiler is None:
        raise LoopUnavailable("no C compiler found ($CC, cc or gcc on the PATH)")
    with _lock:
        if compiler not in _loaded:
            try:
                _loaded[compiler] = _build_and_load(compiler)
            except LoopUnavailable as why:
                _loaded[compiler] = why
        library = _loaded[compiler]
    if isinstance(library, LoopUnavailable):
        raise LoopUnavailable(str(library))
    return library


def _build_and_load(compiler: str) -> ctypes.CDLL:
    name = f"avis_loop{'.dll' if os.name == 'nt' else '.so'}"
    cache = cache_dir()
    scratch = None
    if cache is not None:
        path = cache / _cache_key(compiler) / name
    else:
        scratch = Path(tempfile.mkdtemp(prefix="avis_loop_"))
        path = scratch / name
    try:
        if not path.is_file():
            _compile(compiler, path)
        library = ctypes.CDLL(str(path))
    except OSError as error:
        raise LoopUnavailable(f"the compiled loop could not be loaded from {path}: {error}") from None
    finally:
        if scratch is not None:  # the loaded library stays mapped
            shutil.rmtree(scratch, ignore_errors=True)
    if library.avis_loop_abi() != _ABI:
        raise LoopUnavailable(f"{path} is another version of the compiled loop")
    library.avis_loop_run.argtypes = [c_void_p, c_void_p, c_int64]
    library.avis_loop_run.restype = c_int32
    return library


def _compile(compiler: str, path: Path) -> None:
    """Compile into ``path`` through a temporary name in its folder (another process may
    compile the same key at the same time; the rename is atomic)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}")
    command = compile_command(compiler, tmp)
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.SubprocessError) as error:
        raise LoopUnavailable(f"the compiled loop did not build ({' '.join(command[:2])} ...): "
                              f"{error}") from None
    if done.returncode != 0:
        detail = (done.stderr or done.stdout).strip().splitlines()
        raise LoopUnavailable(f"the compiled loop did not build with {compiler} (exit "
                              f"{done.returncode}): {detail[0] if detail else 'no message'}")
    os.replace(tmp, path)


# ---------------------------------------------------------------------------- the structures
class _Call(ctypes.Structure):
    _fields_ = [("function", c_void_p), ("vrs", c_void_p), ("n", ctypes.c_size_t),
                ("type", c_int32), ("values", c_void_p), ("buffer", c_void_p)]


class _Slot(ctypes.Structure):
    _fields_ = [("fmi", c_int32), ("n_sets", c_int32), ("n_gets", c_int32), ("n_inputs", c_int32),
                ("component", c_void_p), ("do_step", c_void_p), ("get_boolean_status", c_void_p),
                ("get_real_status", c_void_p), ("sets", POINTER(_Call)), ("gets", POINTER(_Call)),
                ("input_source", c_void_p), ("input_values", c_void_p),
                ("event", ctypes.c_bool), ("terminate", ctypes.c_bool), ("early", ctypes.c_bool),
                ("last", c_double)]


class _Run(ctypes.Structure):
    _fields_ = [("z", c_void_p), ("slots", POINTER(_Slot)), ("n_slots", c_int32),
                ("jacobi", c_int32), ("t0", c_double), ("h", c_double), ("last_step", c_double),
                ("n_steps", c_int64), ("n_external", c_int32), ("check", c_int32),
                ("external_values", c_void_p), ("external_width", c_void_p),
                ("external_offset", c_void_p), ("n_monitored", c_int64), ("limits", c_void_p),
                ("rows", c_void_p), ("row_time", c_void_p), ("n_columns", c_int64),
                ("n_pre", c_int64), ("n_post", c_int64), ("pre_index", c_void_p),
                ("post_index", c_void_p), ("decimation", c_int64)]


class _State(ctypes.Structure):
    _fields_ = [("k", c_int64), ("n_rows", c_int64), ("next_record", c_int64), ("event", c_int32),
                ("slot", c_int32), ("call", c_int32), ("status", c_int32),
                ("terminated", c_void_p), ("has_last_time", c_void_p), ("last_time", c_void_p)]


@dataclass(frozen=True)
class LoopEvent:
    """Why :meth:`CompiledLoop.run` returned, at step ``k``.

    ``kind``: ``"chunk"`` (the steps asked for are done; ``k`` is the next one),
    ``"diverged"`` (a monitored value broke the rule at ``t_k``, after the external inputs
    of step ``k`` were set), ``"failed"`` (FMU ``slot`` returned ``status`` from
    ``function`` in the step from ``t_k``), ``"terminated"`` (the FMUs ``terminated`` asked
    to stop in the step from ``t_k``; the step is complete; ``last_times`` their last
    successful times or None).
    """

    kind: str
    k: int
    slot: int | None = None
    function: str | None = None
    status: int | None = None
    terminated: tuple[int, ...] = ()
    last_times: tuple[float | None, ...] = ()


def _intp(values) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=np.intp)


class CompiledLoop:
    """One run's steps in C over the master's value array ``z`` (float64, contiguous).

    ``steps``: per FMU in stepping order its :class:`NativeStep` and the gather of its
    inputs (``(source indices into z, the view of z its inputs occupy)``); ``external``:
    ``(values (n_steps + 1, width), first slot in z)`` per array input; ``limits``: one
    per monitored value ``z[:len(limits)]``, or None (no divergence rule); ``rows`` and
    ``row_time`` receive the recorded rows (columns ``pre_index`` then ``post_index``),
    every ``decimation`` steps from step 0.
    """

    def __init__(self, library: ctypes.CDLL, z: np.ndarray,
                 steps: Sequence[tuple[NativeStep, np.ndarray, np.ndarray]], *, jacobi: bool,
                 t0: float, h: float, n_steps: int, last_step: float,
                 external: Sequence[tuple[np.ndarray, int]], limits: np.ndarray | None,
                 rows: np.ndarray, row_time: np.ndarray, pre_index: np.ndarray,
                 post_index: np.ndarray, decimation: int):
        for name, array in (("z", z), ("rows", rows), ("row_time", row_time)):
            if array.dtype != np.float64 or not array.flags.c_contiguous:
                raise ValueError(f"{name} must be a contiguous float64 array")
        self._library = library
        self.steps = list(steps)
        self._keep: list = [z, rows, row_time]  # everything C points into stays alive
        base = z.ctypes.data
        slots = (_Slot * len(self.steps))()
        for slot, (native, source, view) in zip(slots, self.steps):
            if len(view) and not np.shares_memory(view, z):
                raise ValueError("an FMU's input view must be a part of z")
            sets, gets = self._calls(native.sets), self._calls(native.gets)
            source = _intp(source)
            self._keep += [sets, gets, source]
            slot.fmi, slot.component, slot.do_step = native.fmi_version, native.component, native.do_step
            slot.get_boolean_status = native.get_boolean_status
            slot.get_real_status = native.get_real_status
            slot.n_sets, slot.sets = len(native.sets), sets
            slot.n_gets, slot.gets = len(native.gets), gets
            slot.n_inputs = len(source)
            slot.input_source = source.ctypes.data
            slot.input_values = view.ctypes.data if len(view) else base
        external_values = [np.ascontiguousarray(values, dtype=np.float64) for values, _ in external]
        for values in external_values:
            if len(values) < n_steps:
                raise ValueError(f"an external input has {len(values)} rows, the run {n_steps} steps")
        pointers = (c_void_p * max(len(external_values), 1))(*[v.ctypes.data for v in external_values])
        widths = np.array([v.shape[1] if v.ndim == 2 else 1 for v in external_values] or [0], dtype=np.int64)
        offsets = np.array([offset for _, offset in external] or [0], dtype=np.int64)
        limits = None if limits is None else np.ascontiguousarray(limits, dtype=np.float64)
        pre_index, post_index = _intp(pre_index), _intp(post_index)
        self._keep += [slots, external_values, pointers, widths, offsets, limits, pre_index,
                       post_index]
        run = _Run(z=base, slots=slots, n_slots=len(self.steps), jacobi=int(jacobi), t0=t0, h=h,
                   last_step=last_step, n_steps=n_steps, n_external=len(external_values),
                   check=int(limits is not None), external_values=ctypes.addressof(pointers),
                   external_width=widths.ctypes.data, external_offset=offsets.ctypes.data,
                   n_monitored=0 if limits is None else len(limits),
                   limits=None if limits is None else limits.ctypes.data,
                   rows=rows.ctypes.data, row_time=row_time.ctypes.data,
                   n_columns=rows.shape[1] if rows.ndim == 2 else 0,
                   n_pre=len(pre_index), n_post=len(post_index),
                   pre_index=pre_index.ctypes.data, post_index=post_index.ctypes.data,
                   decimation=decimation)
        self._terminated = np.zeros(len(self.steps), dtype=np.int32)
        self._has_last = np.zeros(len(self.steps), dtype=np.int32)
        self._last = np.zeros(len(self.steps))
        self._state = _State(k=0, n_rows=0, next_record=0, terminated=self._terminated.ctypes.data,
                             has_last_time=self._has_last.ctypes.data,
                             last_time=self._last.ctypes.data)
        self._run = run
        self.n_steps = n_steps
        self._per_step = None  # measured seconds per step, for the chunk size

    @staticmethod
    def _calls(calls) -> ctypes.Array:
        array = (_Call * max(len(calls), 1))()
        for c, call in zip(array, calls):
            if call.element not in _ELEMENT:
                raise ValueError(f"{call.function}: values of {call.element} are not exchanged")
            c.function, c.vrs, c.n = call.address, call.value_references, call.count
            c.type, c.values, c.buffer = _ELEMENT[call.element], call.values, call.buffer
        return array

    @property
    def k(self) -> int:
        """The step the loop stands at: the next one to run, or that of the last event."""
        return int(self._state.k)

    @property
    def n_rows(self) -> int:
        """Rows written into ``rows`` so far."""
        return int(self._state.n_rows)

    def run(self, k_stop: int | None = None) -> LoopEvent:
        """Run steps from :attr:`k` up to ``k_stop`` (default: a chunk of about 20 ms, at
        most to the last step) or to the first event."""
        state = self._state
        k = int(state.k)
        if k_stop is None:
            per_step = self._per_step
            size = 64 if per_step is None else max(1, min(1 << 20, int(_CHUNK_SECONDS / per_step)))
            k_stop = min(self.n_steps, k + size)
        self._terminated[:] = 0
        self._has_last[:] = 0
        started = time.perf_counter()
        code = self._library.avis_loop_run(ctypes.addressof(self._run), ctypes.addressof(state),
                                           int(k_stop))
        done = int(state.k) - k
        if code == _CHUNK and done > 0:
            self._per_step = max((time.perf_counter() - started) / done, 1e-8)
        k = int(state.k)
        if code == _CHUNK:
            return LoopEvent("chunk", k)
        if code == _DIVERGED:
            return LoopEvent("diverged", k)
        if code == _TERMINATED:
            which = tuple(int(i) for i in np.flatnonzero(self._terminated))
            return LoopEvent("terminated", k, terminated=which,
                             last_times=tuple(float(self._last[i]) if self._has_last[i] else None
                                              for i in which))
        if code == _FAILED:
            slot, call = int(state.slot), int(state.call)
            native = self.steps[slot][0]
            if call == _CALL_DO_STEP:
                function = f"fmi{native.fmi_version}DoStep"
            elif call >= _CALL_GET:
                function = native.gets[call - _CALL_GET].function
            else:
                function = native.sets[call].function
            return LoopEvent("failed", k, slot=slot, function=function, status=int(state.status))
        raise RuntimeError(f"the compiled loop returned the unknown event {code}")
