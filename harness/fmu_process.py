"""An FMU in a worker process: its crash, exit or hang stops the worker, not the master.

:class:`IsolatedFmu` offers the interface of :class:`avis.harness.fmu_instance.FmuInstance`
and forwards every call to a worker process (:func:`worker_main`) that loads the
FMU with FMPy. A worker that dies (a signal such as SIGSEGV, or the FMU calling ``exit``)
raises :class:`FmuProcessDied`; a call that does not return within its timeout kills the
worker and raises :class:`FmuCallTimedOut`. Both name the FMI call under way, which the
worker records before every call in a small memory-mapped file that outlives it.

Protocol (two pipes, one message each way per call, native byte order):

* request: ``op`` (uint32), payload length (uint32), ``t`` and ``h`` (float64), payload;
* reply: kind (int32: 0 ok, 1 the FMU asked to stop, 2 an FMI call failed, 3 a Python
  error in the worker), FMI status (int32), call code (int32), payload length (uint32),
  last successful time (float64), payload.

The hot path, ``op = STEP``, carries the bound input values as raw float64 in the request
and the bound output values as raw float64 in the reply: one write and one read per step
and FMU on each side, no pickling (the worker sets, steps and gets in one go, batched per
FMI type). Other calls carry pickled arguments and results. In a Jacobi step the master
sends every isolated FMU its request before it waits for the first reply, so isolated
FMUs step in parallel.
"""

from __future__ import annotations

import ctypes
import faulthandler
import mmap
import os
import pickle
import select
import signal as signals
import struct
import subprocess
import sys
import traceback
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

if __package__:
    from .fmu_instance import (CALL_CODE, FMI_CALLS, STEP_OK, STEP_TERMINATED, FmiCallError,
                               open_instance)
else:  # in the worker, loaded as a script next to fmu_instance.py (see _WORKER)
    from fmu_instance import (CALL_CODE, FMI_CALLS, STEP_OK, STEP_TERMINATED, FmiCallError,
                              open_instance)

__all__ = ["DEFAULT_TIMEOUT", "STARTUP_TIMEOUT", "FmuCallTimedOut", "FmuProcessDied",
           "IsolatedFmu", "describe_exit", "worker_main"]

#: s, default time an FMI call (one step: set, doStep, get) may take in a worker.
DEFAULT_TIMEOUT = 20.0
#: s, time the worker may take to start Python and import FMPy before its first call.
STARTUP_TIMEOUT = 60.0

# The worker imports this file and fmu_instance.py from their folder, without the avis
# package: importing any avis module first runs avis/__init__.py, whose scipy import doubles
# the start-up (measured here: 1.0 s against 0.45 s for Python, numpy and FMPy alone).
_WORKER = ("import sys; sys.path.append({folder!r}); import fmu_process; "
           "fmu_process.worker_main(sys.argv[1:])")

_OP_STEP, _OP_CALL, _OP_QUIT = 1, 2, 3
_KIND_OK, _KIND_TERMINATED, _KIND_FMI_ERROR, _KIND_PYTHON_ERROR = 0, 1, 2, 3
_REQUEST = struct.Struct("=IIdd")
_REPLY = struct.Struct("=iiIId")


class FmuProcessDied(Exception):
    """The worker process ended during ``function`` (internal; the master raises
    :class:`~avis.errors.FmuCrashError`)."""

    def __init__(self, function: str, signal: int | None, exit_status: int | None, output: str):
        super().__init__(f"{describe_exit(signal, exit_status)} during {function}")
        self.function, self.signal, self.exit_status, self.output = function, signal, exit_status, output


class FmuCallTimedOut(Exception):
    """``function`` did not return within ``timeout`` s; the worker was killed (internal; the
    master raises :class:`~avis.errors.FmuTimeoutError`)."""

    def __init__(self, function: str, timeout: float):
        super().__init__(f"{function} did not return within {timeout:g} s")
        self.function, self.timeout = function, timeout


def describe_exit(signal: int | None, exit_status: int | None) -> str:
    """``"killed by signal 11 (SIGSEGV)"`` or ``"exited with status 0"``."""
    if signal is not None:
        try:
            name = signals.Signals(signal).name
        except ValueError:
            name = "unknown signal"
        return f"killed by signal {signal} ({name})"
    return f"exited with status {exit_status}"


# ----------------------------------------------------------------------------- pipes
def _write_all(fd: int, data) -> None:
    written = os.write(fd, data)
    if written < len(data):  # only for a message longer than the pipe takes at once
        view = memoryview(data)[written:]
        while view:
            view = view[os.write(fd, view):]


def _read_exact(fd: int, n: int) -> bytes | None:
    """``n`` bytes from ``fd``, or None at end of file."""
    chunks, left = [], n
    while left:
        chunk = os.read(fd, left)
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


# ----------------------------------------------------------------------------- master side
class IsolatedFmu:
    """The master's handle on an FMU running in a worker process (see the module docstring).

    ``timeout`` [s] bounds every call; ``fmu_path`` is only used in messages. The worker's
    standard output and error go to ``<workdir>/<name>.out``; the FMU's log lines to
    ``<workdir>/<name>.log``.
    """

    def __init__(self, name: str, model_description, unzip_dir: Path, workdir: Path, *,
                 timeout: float = DEFAULT_TIMEOUT):
        if not timeout > 0:
            raise ValueError(f"timeout must be a positive number of seconds, not {timeout!r}")
        self.name = name
        self.md = model_description
        self.timeout = float(timeout)
        self.dead = False
        self.last_successful_time: float | None = None
        self._variables = {v.name: v for v in model_description.modelVariables}
        workdir = Path(workdir)
        stem = f"worker_{os.getpid()}_{id(self):x}_{name}"
        self.log_path = workdir / f"{stem}.log"
        self.output_path = workdir / f"{stem}.out"
        self._crumb_path = workdir / f"{stem}.call"
        self._crumb_path.write_bytes(b"\0" * 8)
        with open(self._crumb_path, "r+b") as handle:
            self._crumb_map = mmap.mmap(handle.fileno(), 8)
        self._crumb = np.frombuffer(self._crumb_map, dtype=np.int32, count=1)
        request_read, self._request_fd = os.pipe()
        self._reply_fd, reply_write = os.pipe()
        with open(self.output_path, "wb") as output:
            self.process = subprocess.Popen(
                [sys.executable, "-c", _WORKER.format(folder=str(Path(__file__).resolve().parent)),
                 str(request_read), str(reply_write), str(self._crumb_path), str(self.log_path)],
                pass_fds=(request_read, reply_write), stdin=subprocess.DEVNULL, stdout=output,
                stderr=subprocess.STDOUT, close_fds=True)
        os.close(request_read)
        os.close(reply_write)
        self._poll = select.poll()
        self._poll.register(self._reply_fd, select.POLLIN | select.POLLHUP | select.POLLERR)
        self._busy = False  # a request is out and its reply not read: the pipe is mid-message
        try:
            self._call("open", name, str(unzip_dir), timeout=max(self.timeout, STARTUP_TIMEOUT))
        except BaseException:
            self._kill()
            self.close()
            raise

    # -- transport ---------------------------------------------------------------------------
    def _send(self, op: int, payload: bytes = b"", t: float = 0.0, h: float = 0.0) -> None:
        try:
            _write_all(self._request_fd, _REQUEST.pack(op, len(payload), t, h) + payload)
        except BrokenPipeError:
            self._died("(between calls)")

    def _wait(self, timeout: float, function: str) -> None:
        if not self._poll.poll(timeout * 1000.0):
            self._kill()
            called = FMI_CALLS[int(self._crumb[0])] if 0 < self._crumb[0] < len(FMI_CALLS) else function
            raise FmuCallTimedOut(called, timeout)

    def _receive(self, timeout: float, function: str, buffer: bytearray | None = None):
        """(kind, status, call code, last time, payload) of the next reply."""
        reply = self._receive_reply(timeout, function, buffer)
        self._busy = False
        return reply

    def _receive_reply(self, timeout: float, function: str, buffer: bytearray | None):
        self._wait(timeout, function)
        if buffer is not None:  # the hot path: one read of the expected size
            got = os.readv(self._reply_fd, [buffer])
            if got == len(buffer):
                kind, status, code, n, last = _REPLY.unpack_from(buffer)
                if _REPLY.size + n == got:
                    return kind, status, code, last, (None if kind <= _KIND_TERMINATED
                                                      else bytes(buffer[_REPLY.size:]))
            head = bytes(buffer[:got])
        else:
            head = b""
        if len(head) < _REPLY.size:
            rest = _read_exact(self._reply_fd, _REPLY.size - len(head))
            if rest is None:
                self._died(function)
            head += rest
        kind, status, code, n, last = _REPLY.unpack_from(head)
        payload = head[_REPLY.size:]
        if len(payload) < n:
            rest = _read_exact(self._reply_fd, n - len(payload))
            if rest is None:
                self._died(function)
            payload += rest
        return kind, status, code, last, payload

    def _died(self, function: str):
        self.dead = True
        code = self.process.wait(timeout=30)
        called = FMI_CALLS[int(self._crumb[0])] if 0 < self._crumb[0] < len(FMI_CALLS) else function
        raise FmuProcessDied(called, -code if code < 0 else None, code if code >= 0 else None,
                             self.process_output())

    def _kill(self) -> None:
        self.dead = True
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait(timeout=30)

    def _raise_for(self, kind: int, status: int, code: int, payload) -> None:
        if kind == _KIND_FMI_ERROR:
            self.dead = self.dead or status >= 4
            raise FmiCallError(FMI_CALLS[code], status, payload.decode() if payload else "")
        if kind == _KIND_PYTHON_ERROR:
            raise RuntimeError(f"the worker process of {self.name} failed:\n"
                               + pickle.loads(payload))

    def _call(self, method: str, *args, timeout: float | None = None):
        if self.dead:
            raise FmuProcessDied("(no call: the worker has ended)", None, None, "")
        self._busy = True
        self._send(_OP_CALL, pickle.dumps((method, args)))
        if timeout is None:
            timeout = self.timeout
        kind, status, code, last, payload = self._receive(timeout, method)
        if not np.isnan(last):
            self.last_successful_time = last
        self._raise_for(kind, status, code, payload)
        return pickle.loads(payload) if payload else None

    # -- the FmuInstance interface -------------------------------------------------------------
    def instantiate(self, logging_on: bool = True) -> None:
        self._call("instantiate", logging_on)

    def setup(self, start_time: float, stop_time: float | None) -> None:
        self._call("setup", start_time, stop_time)

    def enter_initialization(self) -> None:
        self._call("enter_initialization")

    def exit_initialization(self) -> None:
        self._call("exit_initialization")

    def write(self, variables: Sequence, values: Sequence) -> None:
        self._call("write", [v.name for v in variables], list(values))

    def read(self, variables: Sequence) -> list:
        return self._call("read", [v.name for v in variables])

    def bind(self, inputs: Sequence, outputs: Sequence, input_view: np.ndarray,
             output_view: np.ndarray) -> None:
        self._call("bind", [v.name for v in inputs], [v.name for v in outputs])
        self._input_view, self._output_view = input_view, output_view
        n_in, n_out = len(inputs), len(outputs)
        self._step_request = bytearray(_REQUEST.size + 8 * n_in)
        self._step_inputs = np.frombuffer(self._step_request, dtype=np.float64, offset=_REQUEST.size)
        self._step_reply = bytearray(_REPLY.size + 8 * n_out)
        self._step_outputs = np.frombuffer(self._step_reply, dtype=np.float64, offset=_REPLY.size)
        self._n_in_bytes = 8 * n_in

    def read_outputs(self) -> None:
        values = self._call("read_outputs")
        self._output_view[:] = values

    def set_inputs(self) -> None:
        self._call("set_inputs", self._input_view.tolist())

    def start_step(self, t: float, h: float) -> None:
        """Send the inputs and ``doStep(t, h)``; :meth:`finish_step` waits for the outputs."""
        if self.dead:
            raise FmuProcessDied("(no call: the worker has ended)", None, None, "")
        self._step_inputs[:] = self._input_view
        _REQUEST.pack_into(self._step_request, 0, _OP_STEP, self._n_in_bytes, t, h)
        self._busy = True
        try:
            _write_all(self._request_fd, self._step_request)
        except BrokenPipeError:
            self._died("fmi2DoStep" if self.md.fmiVersion.startswith("2") else "fmi3DoStep")

    def finish_step(self) -> int:
        """The outputs of the step started last (:data:`STEP_OK` or :data:`STEP_TERMINATED`)."""
        kind, status, code, last, payload = self._receive(self.timeout, "doStep", self._step_reply)
        if kind == _KIND_OK:
            self._output_view[:] = self._step_outputs
            return STEP_OK
        if kind == _KIND_TERMINATED:
            self._output_view[:] = np.frombuffer(payload, dtype=np.float64) if payload is not None \
                else self._step_outputs
            self.last_successful_time = None if np.isnan(last) else last
            return STEP_TERMINATED
        self._raise_for(kind, status, code, payload)
        raise RuntimeError(f"unknown reply kind {kind} from the worker of {self.name}")

    def stepper(self):
        start, finish = self.start_step, self.finish_step

        def step(t: float, h: float) -> int:
            start(t, h)
            return finish()
        return step

    def log_lines(self) -> list[str]:
        """The FMU's log lines (the last 50), read from the worker's log file."""
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return []
        return lines[-50:]

    def process_output(self) -> str:
        """What the worker process wrote last to its standard output and error: from a
        Python fatal-error report (a crash: the Python frames under way, the FMU's code
        among them) if there is one, else the last lines; at most 8 lines."""
        try:
            lines = [ln for ln in self.output_path.read_text(errors="replace").splitlines()
                     if ln.strip() and not ln.startswith("Extension modules:")]
        except OSError:
            return ""
        fatal = [i for i, ln in enumerate(lines) if ln.startswith("Fatal Python error")]
        return "\n".join(lines[fatal[-1]:][:8] if fatal else lines[-8:])

    def release(self) -> None:
        """Terminate and free the FMU, then end the worker (killed if a call is still under way,
        e.g. after Ctrl-C)."""
        if self._busy:
            self._kill()
        if not self.dead and self.process.poll() is None:
            try:
                self._call("release")
                self._send(_OP_QUIT)
            except (FmuProcessDied, FmuCallTimedOut, FmiCallError, RuntimeError, OSError):
                pass
        self.close()

    def close(self) -> None:
        """End the worker (killed if it does not quit within 5 s) and close the pipes."""
        if self._request_fd == -1:
            return  # closed already
        if self.process.poll() is None:
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=30)
        for fd in (self._request_fd, self._reply_fd):
            try:
                os.close(fd)
            except OSError:
                pass
        self._request_fd = self._reply_fd = -1
        del self._crumb
        try:
            self._crumb_map.close()
        except (BufferError, ValueError):
            pass
        self.dead = True

    def __del__(self):  # a master that failed half-way must not leave workers behind
        process = getattr(self, "process", None)
        if process is not None and process.poll() is None:
            process.kill()


# ----------------------------------------------------------------------------- worker side
class _Worker:
    """The worker's loop: one FMU instance, requests from the master, one reply each."""

    def __init__(self, request_fd: int, reply_fd: int, crumb_path: str, log_path: str):
        self.request_fd, self.reply_fd = request_fd, reply_fd
        with open(crumb_path, "r+b") as handle:
            self.crumb_map = mmap.mmap(handle.fileno(), 8)
        self.crumb = np.frombuffer(self.crumb_map, dtype=np.int32, count=1)
        self.log_file = open(log_path, "a", buffering=1, encoding="utf-8", errors="replace")
        self.instance = None
        self.step = None
        self.header = bytearray(_REQUEST.size)
        self.inputs_buffer = bytearray(0)
        self.reply = bytearray(_REPLY.size)

    def reply_with(self, kind: int, status: int = 0, code: int = 0, payload: bytes = b"",
                   last: float = float("nan")) -> None:
        _write_all(self.reply_fd, _REPLY.pack(kind, status, code, len(payload), last) + payload)

    def serve(self) -> None:
        while True:
            got = os.readv(self.request_fd, [self.header, self.inputs_buffer])
            if got == 0:
                return  # the master has gone
            if got >= _REQUEST.size:
                op, n, t, h = _REQUEST.unpack_from(self.header)
            else:
                data = bytes(self.header[:got])
                while len(data) < _REQUEST.size:
                    more = os.read(self.request_fd, _REQUEST.size - len(data))
                    if not more:
                        return
                    data += more
                op, n, t, h = _REQUEST.unpack(data)
            in_buffer = max(0, got - _REQUEST.size)
            if op == _OP_STEP and in_buffer == n == len(self.inputs_buffer):
                self.do_step(t, h)
                continue
            payload = bytes(self.inputs_buffer[:in_buffer])
            if len(payload) < n:
                more = _read_exact(self.request_fd, n - len(payload))
                if more is None:
                    return
                payload += more
            if op == _OP_QUIT:
                return
            if op == _OP_STEP:  # a step request read in pieces
                self.step_inputs[:] = np.frombuffer(payload, dtype=np.float64)
                self.do_step(t, h)
                continue
            self.do_call(payload)

    def do_step(self, t: float, h: float) -> None:
        done, flag = self.reported(self.step, t, h)
        if not done:
            return
        self.crumb[0] = 0
        if flag == STEP_OK:
            _write_all(self.reply_fd, self.reply)
        else:
            last = self.instance.last_successful_time
            self.reply_with(_KIND_TERMINATED, payload=self.step_outputs.tobytes(),
                            last=float("nan") if last is None else last)

    def reported(self, call: Callable, *args) -> tuple[bool, Any]:
        """``(True, call(*args))``; ``(False, None)`` when it raised, after replying with
        the error (an FMI status or a Python traceback: the master decides)."""
        try:
            return True, call(*args)
        except FmiCallError as error:
            self.reply_with(_KIND_FMI_ERROR, error.status, CALL_CODE[error.function],
                            error.detail.encode())
        except Exception:  # noqa: BLE001 - report, the master decides
            self.reply_with(_KIND_PYTHON_ERROR, payload=pickle.dumps(traceback.format_exc()))
        return False, None

    def do_call(self, payload: bytes) -> None:
        method, args = pickle.loads(payload)
        done, result = self.reported(lambda: getattr(self, f"call_{method}")(*args))
        if not done:
            return
        self.crumb[0] = 0
        last = getattr(self.instance, "last_successful_time", None)
        self.reply_with(_KIND_OK, payload=pickle.dumps(result) if result is not None else b"",
                        last=float("nan") if last is None else last)

    # -- calls ---------------------------------------------------------------------------------
    def call_open(self, name: str, unzip_dir: str) -> None:
        from fmpy import read_model_description

        md = read_model_description(str(Path(unzip_dir) / "modelDescription.xml"), validate=False)
        self.variables = {v.name: v for v in md.modelVariables}
        self.instance = open_instance(name, md, Path(unzip_dir), breadcrumb=self.crumb)
        log_file = self.log_file
        self.instance.log_sink = lambda line: log_file.write(line + "\n")

    def call_instantiate(self, logging_on: bool) -> None:
        self.instance.instantiate(logging_on)

    def call_setup(self, start_time: float, stop_time: float | None) -> None:
        self.instance.setup(start_time, stop_time)

    def call_enter_initialization(self) -> None:
        self.instance.enter_initialization()

    def call_exit_initialization(self) -> None:
        self.instance.exit_initialization()

    def call_write(self, names: list[str], values: list) -> None:
        self.instance.write([self.variables[n] for n in names], values)

    def call_read(self, names: list[str]) -> list:
        return self.instance.read([self.variables[n] for n in names])

    def call_bind(self, inputs: list[str], outputs: list[str]) -> None:
        self.inputs_buffer = bytearray(8 * len(inputs))
        self.step_inputs = np.frombuffer(self.inputs_buffer, dtype=np.float64)
        self.reply = bytearray(_REPLY.size + 8 * len(outputs))
        _REPLY.pack_into(self.reply, 0, _KIND_OK, 0, 0, 8 * len(outputs), float("nan"))
        self.step_outputs = np.frombuffer(self.reply, dtype=np.float64, offset=_REPLY.size)
        self.instance.bind([self.variables[n] for n in inputs], [self.variables[n] for n in outputs],
                           self.step_inputs, self.step_outputs)
        self.step = self.instance.stepper()

    def call_read_outputs(self) -> list[float]:
        self.instance.read_outputs()
        return self.step_outputs.tolist()

    def call_set_inputs(self, values: list[float]) -> None:
        self.step_inputs[:] = values
        self.instance.set_inputs()

    def call_release(self) -> None:
        self.instance.release()


def _die_with_the_master() -> None:
    """Linux: SIGKILL this worker when the master process ends, even while an FMU call hangs
    (a master killed with SIGKILL cannot stop its workers itself)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signals.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def worker_main(argv: Sequence[str]) -> None:
    """The worker process: serve one FMU over the pipes named in ``argv`` (request fd, reply
    fd, call-record file, log file) until the master quits or goes away."""
    request_fd, reply_fd, crumb_path, log_path = int(argv[0]), int(argv[1]), argv[2], argv[3]
    faulthandler.enable()  # a crash in the FMU prints the Python stack into the worker's output
    _die_with_the_master()
    signals.signal(signals.SIGINT, signals.SIG_IGN)  # Ctrl-C is the master's to handle
    try:
        _Worker(request_fd, reply_fd, crumb_path, log_path).serve()
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        # Skip interpreter finalisation: pythonfmu 0.7's export library may abort in its exit
        # handlers (see /work/shared/tools/README.md), which is no failure of the run.
        os._exit(0)

