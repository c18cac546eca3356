"""One FMU instance as the master and the contract checker drive it (FMI 2.0 and FMI 3.0).

:func:`open_instance` loads an extracted co-simulation FMU with FMPy (``FMU2Slave`` or
``FMU3Slave``) in this process and returns an :class:`FmuInstance`; the same interface is
offered by :class:`avis.harness.fmu_process.IsolatedFmu`, which runs the instance in a
worker process. Both expose:

* the control path (initialisation, checks): ``instantiate``, ``setup``, ``write``,
  ``read``, ``enter_initialization``, ``exit_initialization``, ``release``; FMI call
  failures raise :class:`FmiCallError` (function name, status);
* the hot path: :meth:`FmuInstance.bind` fixes which variables are set and read each step
  and the float64 arrays that hold their values; :meth:`FmuInstance.stepper` returns
  ``step(t, h)`` that makes one batched set per FMI type, ``doStep``, one batched get per
  type, and returns :data:`STEP_OK` or :data:`STEP_TERMINATED` (the FMU asked to stop:
  FMI 2 ``fmi2Discard`` with ``fmi2GetBooleanStatus(fmi2Terminated)`` true, FMI 3
  ``terminateSimulation``; outputs are read and :attr:`FmuInstance.last_successful_time`
  says until when the FMU computed);
* for the compiled loop (:mod:`avis.harness.fast_loop`): :meth:`FmuInstance.native_step`
  describes the same calls as C function addresses and arrays (:class:`NativeStep`), and
  :meth:`FmuInstance.failure` turns a status the compiled loop met into the
  :class:`FmiCallError` the stepper would have raised.

Values of every exchanged type travel as float64 (an Integer or Boolean is exact in a
double up to 2**53); Real/Float64 values are read and written in place, other types through
one typed buffer per type. String, Binary, Clock and array variables are not exchanged.

Where an FMU file goes: :func:`extract_fmu` unzips it into a directory whose name is
ASCII letters, digits and ``_`` only, because FMPy passes the resource location as a
``file:`` URI and a percent-encoded one (a file name with spaces, ``%`` or non-ASCII
letters) makes some FMUs (pythonfmu 0.7's) crash in ``fmi2Instantiate``.

Which FMUs avis built: :func:`is_avis_built` (the ``generationTool`` that
``avis.build_scripts.model_description`` writes).
"""

from __future__ import annotations

import importlib
import re
import tempfile
import zipfile
from collections import deque
from ctypes import (
    POINTER,
    addressof,
    byref,
    c_bool,
    c_double,
    c_float,
    c_int,
    c_int8,
    c_int16,
    c_int32,
    c_int64,
    c_uint,
    c_uint8,
    c_uint16,
    c_uint32,
    c_uint64,
    c_void_p,
    cast,
    pointer,
)
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence
from urllib.parse import quote

import numpy as np

from avis.build_scripts.model_description import GENERATION_TOOL
from avis.errors import InputError

# No avis import at module level: the worker process (avis.harness.fmu_process) loads this
# module without the avis package, whose import (scipy through avis.physics) would double
# the worker's start-up time.

__all__ = ["FMI_CALLS", "STEP_OK", "STEP_TERMINATED", "FmiCallError", "FmuInstance",
           "NativeCall", "NativeStep", "TypeInfo", "EXCHANGED_TYPES", "binary_member", "extract_fmu", "fmu_file_problems",
           "is_avis_built", "is_exchangeable", "open_instance", "status_label"]

STEP_OK, STEP_TERMINATED = 0, 1
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_FMI2_TERMINATED, _FMI2_LAST_SUCCESSFUL_TIME = 3, 2
_URI_SAFE = re.compile(r"^[A-Za-z0-9_./~-]+$")
_LOG_LINES = 50  # FMU log lines kept per instance

#: Every FMI call an instance makes, numbered for the worker's "call under way" record.
FMI_CALLS = (
    "(none)", "loading the binary", "fmi2Instantiate", "fmi2SetupExperiment",
    "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2DoStep", "fmi2Terminate",
    "fmi2FreeInstance", "fmi2GetStatus",
    "fmi3InstantiateCoSimulation", "fmi3EnterInitializationMode", "fmi3ExitInitializationMode",
    "fmi3DoStep", "fmi3Terminate", "fmi3FreeInstance",
) + tuple(f"fmi2{d}{t}" for d in ("Get", "Set") for t in ("Real", "Integer", "Boolean", "String")) \
  + tuple(f"fmi3{d}{t}" for d in ("Get", "Set")
          for t in ("Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
                    "Int64", "UInt64", "Boolean", "String", "Binary"))
CALL_CODE = {name: i for i, name in enumerate(FMI_CALLS)}


def status_label(status: int) -> str:
    """``fmi2OK`` ... ``fmi2Pending`` style label of a status code (without the prefix)."""
    return _STATUS[status].capitalize() if 0 <= status < len(_STATUS) else f"<illegal status {status}>"


class FmiCallError(Exception):
    """An FMI call returned a status worse than warning (internal: the master and the checker
    turn it into :class:`~avis.errors.FmuStatusError` or a contract problem)."""

    def __init__(self, function: str, status: int, detail: str = ""):
        super().__init__(detail or f"{function} returned {status_label(status)}")
        self.function = function
        self.status = status
        self.detail = detail


@dataclass(frozen=True)
class TypeInfo:
    """How values of one FMI type are exchanged: the ctypes element, the FMI function suffix."""

    ctype: Any
    suffix: str  # fmi2GetReal -> "Real", fmi3GetInt32 -> "Int32"


_FMI2_TYPES = {"Real": TypeInfo(c_double, "Real"), "Integer": TypeInfo(c_int, "Integer"),
               "Enumeration": TypeInfo(c_int, "Integer"), "Boolean": TypeInfo(c_int, "Boolean")}
_FMI3_TYPES = {"Float64": TypeInfo(c_double, "Float64"), "Float32": TypeInfo(c_float, "Float32"),
               "Int8": TypeInfo(c_int8, "Int8"), "UInt8": TypeInfo(c_uint8, "UInt8"),
               "Int16": TypeInfo(c_int16, "Int16"), "UInt16": TypeInfo(c_uint16, "UInt16"),
               "Int32": TypeInfo(c_int32, "Int32"), "UInt32": TypeInfo(c_uint32, "UInt32"),
               "Int64": TypeInfo(c_int64, "Int64"), "UInt64": TypeInfo(c_uint64, "UInt64"),
               "Enumeration": TypeInfo(c_int64, "Int64"), "Boolean": TypeInfo(c_bool, "Boolean")}
#: Types the master connects, sets from signals and records (as float64).
EXCHANGED_TYPES = frozenset(_FMI2_TYPES) | frozenset(_FMI3_TYPES)


@dataclass(frozen=True)
class NativeCall:
    """One batched get or set of :meth:`FmuInstance.bind` as addresses for C: the FMI
    function, the value-reference array (``count`` unsigned 32-bit), where the values are in
    the master's float64 array, and the typed buffer (None: float64, read and written in
    place). The arrays live as long as the instance stays bound."""

    function: str      # "fmi2SetReal", "fmi3GetInt32", ...
    address: int       # the C function
    value_references: int
    count: int
    element: Any       # ctypes type of one FMI value (c_double, c_int, c_bool, ...)
    values: int        # address of the first float64 value
    buffer: int | None


@dataclass(frozen=True)
class NativeStep:
    """What one step of an instance calls, for a compiled loop: the instance handle
    (``fmi2Component`` / ``fmi3Instance``), ``doStep``, FMI 2's status getters that tell a
    request to stop (None: not exported) and the batched calls before and after the step."""

    fmi_version: int
    component: int
    do_step: int
    get_boolean_status: int | None
    get_real_status: int | None
    sets: tuple[NativeCall, ...]
    gets: tuple[NativeCall, ...]


def _address(function) -> int:
    """The address of a ctypes function of a loaded library."""
    return cast(function, c_void_p).value


def is_exchangeable(variable) -> bool:
    """A scalar variable of a numeric or Boolean type (what the master can connect and record)."""
    return variable.type in EXCHANGED_TYPES and not getattr(variable, "dimensions", None)


def is_avis_built(model_description) -> bool:
    """True if the modelDescription's ``generationTool`` is the one avis writes
    (``"avis <version> (...)"``). A claim, not a proof: anyone can write that string, so an
    FMU from an untrusted source should be run with ``isolate="all"``."""

    tool = getattr(model_description, "generationTool", None) or ""
    return tool == GENERATION_TOOL or tool.startswith(GENERATION_TOOL + " ")


def _fmi_major(model_description) -> int:
    return int(str(model_description.fmiVersion).split(".")[0])


def binary_member(model_description) -> str:
    """The archive member that must hold the binary for this platform."""
    import fmpy

    identifier = model_description.coSimulation.modelIdentifier
    folder = fmpy.platform if _fmi_major(model_description) == 2 else fmpy.platform_tuple
    return f"binaries/{folder}/{identifier}{fmpy.sharedLibraryExtension}"


def fmu_file_problems(path: Path, model_description=None) -> list[str]:
    """Why ``path`` cannot be loaded as a co-simulation FMU here (empty: it can): not a file,
    not a zip archive, no binary for this platform."""
    path = Path(path)
    if not path.is_file():
        return [f"{path}: no such file"]
    if not zipfile.is_zipfile(path):
        return [f"{path}: not a zip archive, so not an FMU"]
    if model_description is None or model_description.coSimulation is None:
        return []
    member = binary_member(model_description)
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    if member not in names:
        found = sorted({n.split("/")[1] for n in names if n.startswith("binaries/") and n.count("/") >= 2})
        return [f"{path}: no binary {member} for this platform"
                + (f" (the archive has binaries for {', '.join(found)})" if found else
                   " (the archive has no binaries)")]
    return []


def _uri_safe(path: Path) -> bool:
    return bool(_URI_SAFE.match(str(path))) and quote(str(path)) == str(path)


def extract_fmu(fmu: Path, directory: Path, index: int) -> Path:
    """Unzip ``fmu`` into a new folder of ``directory`` whose full path needs no
    percent-encoding in a file URI (``<index>_<ASCII part of the file name>``); if
    ``directory`` itself is not such a path, into a new temporary folder under the system
    temporary directory (or ``/tmp``) instead. Returns the folder (the caller removes it)."""
    from fmpy import extract

    stem = re.sub(r"[^A-Za-z0-9_]+", "_", Path(fmu).stem).strip("_")[:40] or "fmu"
    directory = Path(directory)
    if not _uri_safe(directory.resolve()):
        for base in (tempfile.gettempdir(), "/tmp"):
            if _uri_safe(Path(base).resolve()):
                directory = Path(tempfile.mkdtemp(prefix="avis_fmu_", dir=base))
                break
        else:
            raise InputError(f"{fmu}: found no folder without spaces or special characters to "
                             f"extract it to ({directory} is not one); set TMPDIR")
    target = directory / f"{index}_{stem}"
    try:
        return Path(extract(str(fmu), str(target)))
    except zipfile.BadZipFile as error:
        raise InputError(f"{fmu}: not a valid zip archive, so not an FMU ({error})") from None
    except Exception as error:  # noqa: BLE001 - fmpy raises bare Exception for illegal members
        raise InputError(f"{fmu}: cannot be extracted: {error}") from None


def open_instance(name: str, model_description, unzip_dir: Path, *,
                  breadcrumb: np.ndarray | None = None) -> FmuInstance:
    """Load the FMU's binary in this process (FMI 2 or 3 from its model description).

    ``breadcrumb``: an int32 array of one element that receives the :data:`CALL_CODE` of
    every FMI call before it is made (the worker process shares it with the master, so a
    crash can be attributed to a call)."""
    cls = Fmi2Instance if _fmi_major(model_description) == 2 else Fmi3Instance
    return cls(name, model_description, Path(unzip_dir), breadcrumb)


class FmuInstance:
    """An FMU loaded in this process; see the module docstring. Subclasses: FMI 2, FMI 3."""

    major = 0
    _types: dict[str, TypeInfo] = {}
    #: the FMI type whose get/set functions carry Enumeration values
    _enumeration_as = ""

    def __init__(self, name: str, md, unzip_dir: Path, breadcrumb: np.ndarray | None):
        self.name = name
        self.md = md
        self.unzip_dir = unzip_dir
        self.log: deque[str] = deque(maxlen=_LOG_LINES)
        #: called with every log line as it arrives (the worker writes them to a file)
        self.log_sink: Callable[[str], None] | None = None
        self.breadcrumb = breadcrumb
        self.last_successful_time: float | None = None
        self.dead = False  # returned fatal: FMI allows no further call
        self.instantiated = False
        self._inputs: list = []
        self._outputs: list = []
        self._input_view = np.empty(0)
        self._output_view = np.empty(0)
        self._mark("loading the binary")
        self.fmu = self._load()

    # -- helpers ----------------------------------------------------------------------------
    def _mark(self, function: str) -> None:
        if self.breadcrumb is not None:
            self.breadcrumb[0] = CALL_CODE[function]

    def _call(self, function: str, call: Callable, *args):
        """Make one control-path call through FMPy's wrapper; FMPy raises on error."""
        from fmpy.fmi1 import FMICallException

        self._mark(function)
        try:
            return call(*args)
        except FMICallException as error:
            if error.status >= 4:
                self.dead = True
            raise FmiCallError(function, error.status) from None

    def _logger_line(self, status: int, message: bytes | str) -> None:
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        for part in text.rstrip().splitlines() or [""]:
            line = f"[{label}] {part}"
            self.log.append(line)
            if self.log_sink is not None:
                self.log_sink(line)

    def log_lines(self) -> list[str]:
        """The FMU's log messages of this instance (the last 50)."""
        return list(self.log)

    def _typed_groups(self, variables: Sequence, view: np.ndarray, direction: str):
        """[(function name, C function, args, typed buffer or None, view slice)] for one
        batched call per run of consecutive variables of one type."""
        groups, start = [], 0
        while start < len(variables):
            fmi_type = variables[start].type
            stop = start
            while stop < len(variables) and variables[stop].type == fmi_type:
                stop += 1
            info = self._types.get(fmi_type)
            if info is None:
                raise ValueError(f"{self.name}.{variables[start].name}: {fmi_type} variables are not "
                                 "exchanged by the master")
            n = stop - start
            vrs = (c_uint * n)(*[v.valueReference for v in variables[start:stop]])
            part = view[start:stop]
            if info.ctype is c_double:
                buffer, target = None, part.ctypes.data_as(POINTER(c_double))
            else:
                array = (info.ctype * n)()
                buffer, target = np.ctypeslib.as_array(array), array
            function = f"fmi{self.major}{direction}{info.suffix}"
            c_function = getattr(self.fmu.dll, function)
            args = (self.fmu.component, vrs, n, target) + ((n,) if self.major == 3 else ())
            groups.append((function, c_function, args, buffer, part))
            start = stop
        return groups

    # -- the interface ----------------------------------------------------------------------
    def bind(self, inputs: Sequence, outputs: Sequence, input_view: np.ndarray,
             output_view: np.ndarray) -> None:
        """Fix the variables set (``inputs``, values in ``input_view``) and read (``outputs``,
        into ``output_view``) by :meth:`read_outputs` and the stepper. Both views are float64
        arrays that must stay alive; consecutive variables of one type make one batched call."""
        if len(inputs) != len(input_view) or len(outputs) != len(output_view):
            raise ValueError("bind: one view element per variable")
        self._inputs, self._outputs = list(inputs), list(outputs)
        self._input_view, self._output_view = input_view, output_view
        self._sets = self._typed_groups(self._inputs, input_view, "Set")
        self._gets = self._typed_groups(self._outputs, output_view, "Get")

    def set_inputs(self) -> None:
        """One batched set per type of the bound inputs from the input view."""
        crumb = self.breadcrumb
        for function, c_function, args, buffer, part in self._sets:
            if buffer is not None:
                buffer[:] = part
            if crumb is not None:
                crumb[0] = CALL_CODE[function]
            status = c_function(*args)
            if status > 1:
                self._failed(function, status)

    def read_outputs(self) -> None:
        """One batched get per type of the bound outputs into the output view."""
        crumb = self.breadcrumb
        for function, c_function, args, buffer, part in self._gets:
            if crumb is not None:
                crumb[0] = CALL_CODE[function]
            status = c_function(*args)
            if status > 1:
                self._failed(function, status)
            if buffer is not None:
                part[:] = buffer

    def _direct_transfer(self, group) -> Callable[[], None]:
        """The transfer of one bound group of Real variables (no typed buffer) as one call,
        for the stepper's common case: what :meth:`set_inputs` or :meth:`read_outputs` does
        for it, without their loop over types."""
        function, c_function, args, _, _ = group
        crumb, code = self.breadcrumb, CALL_CODE[function]

        def transfer() -> None:
            if crumb is not None:
                crumb[0] = code
            status = c_function(*args)
            if status > 1:
                self._failed(function, status)
        return transfer

    def _failed(self, function: str, status: int):
        raise self.failure(function, status)

    def failure(self, function: str, status: int) -> FmiCallError:
        """The error for ``function`` returning ``status`` (worse than warning) in the hot
        path; after fmi2Fatal/fmi3Fatal no further call is made to the instance."""
        if status >= 4:
            self.dead = True
        return FmiCallError(function, status)

    def native_step(self) -> NativeStep:
        """The bound step's calls as C addresses (see :class:`NativeStep`); call after
        :meth:`instantiate` and :meth:`bind`."""
        def calls(groups) -> tuple[NativeCall, ...]:
            out = []
            for function, c_function, args, buffer, part in groups:
                vrs, count, target = args[1], args[2], args[3]
                typed = buffer is not None  # target: the typed ctypes array, else a pointer into z
                out.append(NativeCall(function, _address(c_function), addressof(vrs), count,
                                      target._type_ if typed else c_double, part.ctypes.data,
                                      addressof(target) if typed else None))
            return tuple(out)

        dll = self.fmu.dll
        status_getters = [getattr(dll, f"fmi2Get{kind}Status", None) if self.major == 2 else None
                          for kind in ("Boolean", "Real")]
        return NativeStep(self.major, int(self.fmu.component),
                          _address(getattr(dll, f"fmi{self.major}DoStep")),
                          *[None if f is None else _address(f) for f in status_getters],
                          calls(self._sets), calls(self._gets))

    def _step_bindings(self) -> tuple:
        """What a step closure binds as locals (for speed): the component, the C function
        fmiXDoStep and its breadcrumb code, the batched input and output transfers,
        whether there are any inputs and outputs, and the breadcrumb."""
        name = f"fmi{self.major}DoStep"
        return (self.fmu.component, getattr(self.fmu.dll, name), CALL_CODE[name],
                self.set_inputs, self.read_outputs, bool(self._sets), bool(self._gets),
                self.breadcrumb)

    def stepper(self) -> Callable[[float, float], int]:
        """``step(t, h)``: set the bound inputs, ``doStep(t, h)``, read the bound outputs;
        returns :data:`STEP_OK` or :data:`STEP_TERMINATED`; raises :class:`FmiCallError`."""
        raise NotImplementedError

    def write(self, variables: Sequence, values: Sequence) -> None:
        """Set ``values`` of ``variables`` (any type FMPy sets), one call per type."""
        typed: dict[str, tuple[list[int], list]] = {}
        for variable, value in zip(variables, values):
            vrs, vals = typed.setdefault(variable.type, ([], []))
            vrs.append(variable.valueReference)
            vals.append(value)
        for fmi_type, (vrs, vals) in typed.items():
            name, method = self._accessor("set", fmi_type)
            self._call(name, method, vrs, [self._convert(fmi_type, v) for v in vals])

    def read(self, variables: Sequence) -> list:
        """Values of ``variables`` (any type FMPy reads), one call per type, in order."""
        out: list = [None] * len(variables)
        typed: dict[str, list[int]] = {}
        for i, variable in enumerate(variables):
            typed.setdefault(variable.type, []).append(i)
        for fmi_type, positions in typed.items():
            name, method = self._accessor("get", fmi_type)
            values = self._call(name, method, [variables[i].valueReference for i in positions])
            for i, value in zip(positions, values):
                out[i] = value
        return out

    @staticmethod
    def _convert(fmi_type: str, value):
        if fmi_type in ("Real", "Float64", "Float32"):
            return float(value)
        if fmi_type == "Boolean":
            return bool(value)
        if fmi_type in ("String",):
            return str(value)
        if fmi_type == "Binary":
            return value
        return int(value)

    def _accessor(self, direction: str, fmi_type: str) -> tuple[str, Callable]:
        """The FMI function name and FMPy method that get or set ``fmi_type`` values."""
        suffix = self._enumeration_as if fmi_type == "Enumeration" else fmi_type
        return (f"fmi{self.major}{direction.capitalize()}{suffix}",
                getattr(self.fmu, f"{direction}{suffix}"))

    def _load(self):
        """FMPy's ``FMU2Slave`` or ``FMU3Slave`` over the unzipped FMU."""
        slave = getattr(importlib.import_module(f"fmpy.fmi{self.major}"), f"FMU{self.major}Slave")
        return slave(guid=self.md.guid, unzipDirectory=str(self.unzip_dir),
                     modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=self.name)

    def instantiate(self, logging_on: bool = True) -> None:
        raise NotImplementedError

    def setup(self, start_time: float, stop_time: float | None) -> None:
        raise NotImplementedError

    def enter_initialization(self) -> None:
        raise NotImplementedError

    def exit_initialization(self) -> None:
        self._call(f"fmi{self.major}ExitInitializationMode", self.fmu.exitInitializationMode)

    def release(self) -> None:
        """Terminate and free the instance (nothing after a fatal status, which FMI forbids)."""
        if self.dead or not self.instantiated:
            return
        for function, call in self._release_calls():
            self._mark(function)
            try:
                call()
            except Exception:  # noqa: BLE001 - an FMU in error state may refuse; free it anyway
                pass
        self.instantiated = False
        self._mark("(none)")

    def _release_calls(self):
        return ((f"fmi{self.major}Terminate", self.fmu.terminate),
                (f"fmi{self.major}FreeInstance", self.fmu.freeInstance))


class Fmi2Instance(FmuInstance):
    """An FMI 2.0 co-simulation instance (FMPy ``FMU2Slave``)."""

    major = 2
    _types = _FMI2_TYPES
    _enumeration_as = "Integer"

    def instantiate(self, logging_on: bool = True) -> None:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )
        from fmpy.logging import addLoggerProxy

        def logger(_env, _instance, status, _category, message):
            self._logger_line(status, message)

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(callbacks))
        self._callbacks = callbacks  # kept alive as long as the instance
        self._mark("fmi2Instantiate")
        try:
            self.fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
        except Exception:  # noqa: BLE001 - fmpy raises a bare Exception for a NULL instance
            raise FmiCallError("fmi2Instantiate", 3, "fmi2Instantiate returned NULL") from None
        self.instantiated = True

    def setup(self, start_time: float, stop_time: float | None) -> None:
        self._call("fmi2SetupExperiment", lambda: self.fmu.setupExperiment(
            startTime=start_time, stopTime=stop_time))

    def enter_initialization(self) -> None:
        self._call("fmi2EnterInitializationMode", self.fmu.enterInitializationMode)

    def stepper(self) -> Callable[[float, float], int]:
        (component, do_step, do_step_code, set_inputs, read_outputs, has_sets, has_gets,
         crumb) = self._step_bindings()
        # The common case, one Real set and one Real get, without the per-type loops.
        if (len(self._sets) <= 1 and len(self._gets) <= 1
                and all(g[3] is None for g in self._sets + self._gets)):
            if has_sets:
                set_inputs = self._direct_transfer(self._sets[0])
            if has_gets:
                read_outputs = self._direct_transfer(self._gets[0])

        def step(t: float, h: float) -> int:
            if has_sets:
                set_inputs()
            if crumb is not None:
                crumb[0] = do_step_code
            status = do_step(component, t, h, 1)
            if status > 1:
                return self._step_not_ok(status)
            if has_gets:
                read_outputs()
            return STEP_OK
        return step

    def _step_not_ok(self, status: int) -> int:
        """fmi2DoStep returned Discard, Error or Fatal: a request to stop ends the run."""
        from fmpy.fmi2 import fmi2Boolean, fmi2Real

        if status == 2:  # fmi2Discard: did the slave terminate (FMI 2.0, 4.2.3)?
            terminated = fmi2Boolean(0)
            self._mark("fmi2GetStatus")
            asked = self.fmu.dll.fmi2GetBooleanStatus(self.fmu.component, _FMI2_TERMINATED,
                                                      byref(terminated))
            if asked <= 1 and terminated.value:
                last = fmi2Real(0.0)
                if self.fmu.dll.fmi2GetRealStatus(self.fmu.component, _FMI2_LAST_SUCCESSFUL_TIME,
                                                  byref(last)) <= 1:
                    self.last_successful_time = float(last.value)
                self.read_outputs()
                return STEP_TERMINATED
        self._failed("fmi2DoStep", status)


class Fmi3Instance(FmuInstance):
    """An FMI 3.0 co-simulation instance (FMPy ``FMU3Slave``), without event mode."""

    major = 3
    _types = _FMI3_TYPES
    _enumeration_as = "Int64"

    def instantiate(self, logging_on: bool = True) -> None:
        def log_message(_env, status, _category, message):
            self._logger_line(status, message)

        self._mark("fmi3InstantiateCoSimulation")
        try:
            self.fmu.instantiate(loggingOn=logging_on, logMessage=log_message)
        except Exception:  # noqa: BLE001 - fmpy raises a bare Exception for a NULL instance
            raise FmiCallError("fmi3InstantiateCoSimulation", 3,
                               "fmi3InstantiateCoSimulation returned NULL") from None
        self.instantiated = True

    def setup(self, start_time: float, stop_time: float | None) -> None:
        self._experiment = (start_time, stop_time)  # FMI 3 passes them on entering initialisation

    def enter_initialization(self) -> None:
        start, stop = getattr(self, "_experiment", (0.0, None))
        self._call("fmi3EnterInitializationMode",
                   lambda: self.fmu.enterInitializationMode(startTime=start, stopTime=stop))

    def stepper(self) -> Callable[[float, float], int]:
        (component, do_step, code, set_inputs, read_outputs, has_sets, has_gets,
         crumb) = self._step_bindings()
        event, terminate, early, last = c_bool(False), c_bool(False), c_bool(False), c_double(0.0)
        pointers = (pointer(event), pointer(terminate), pointer(early), pointer(last))

        def step(t: float, h: float) -> int:
            if has_sets:
                set_inputs()
            if crumb is not None:
                crumb[0] = code
            status = do_step(component, t, h, True, *pointers)
            if status > 1:
                self._failed("fmi3DoStep", status)
            if has_gets:
                read_outputs()
            if terminate.value:
                self.last_successful_time = float(last.value)
                return STEP_TERMINATED
            return STEP_OK
        return step
