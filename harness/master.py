"""Fixed-step co-simulation master for FMI 2.0 and FMI 3.0 co-simulation FMUs loaded with FMPy.

Semantics (docs/master.md has the full statement):

* Communication points are ``t_k = t0 + k*h`` computed from the integer ``k`` (no
  accumulated drift); the last step is clipped so that the run ends exactly at the stop time.
* Outputs read at ``t_k`` are the FMU's values at ``t_k``; inputs set at ``t_k`` are held
  over the step ``[t_k, t_k+1]``. External inputs at ``t0`` are applied after the outputs at
  ``t0`` are read (``inputs_at_start="after-outputs"``, the default) or in initialisation
  mode, before they are read (``"before-outputs"``, what OMSimulator and fmusim do).
* ``"jacobi"``: at ``t_k`` all inputs are set from the outputs at ``t_k``, then every FMU
  steps. ``"gauss-seidel"``: FMUs step one after the other in ``order``; an FMU later in
  the order receives the outputs that earlier FMUs produced by their step to ``t_k+1``.
* Per FMU and step: one batched set per FMI type of its inputs, one ``doStep``, one batched
  get per type of its connected outputs and recorded variables, through precomputed
  value-reference arrays and views of one flat float64 array (Real, Integer, Boolean and the
  FMI 3 numeric types; String and Binary are not exchanged).
* Isolation: an FMU that avis did not build (``isolate="foreign"``, the default) or every FMU
  (``"all"``) runs in a worker process (:mod:`avis.harness.fmu_process`); its crash, exit or
  a call longer than ``timeout`` ends the run with :class:`~avis.errors.FmuCrashError` or
  :class:`~avis.errors.FmuTimeoutError` instead of killing or hanging the master.
* An FMU that asks to stop (FMI 2 ``fmi2Discard`` with ``fmi2Terminated``, FMI 3
  ``terminateSimulation``) ends the run normally: ``metadata["status"] == "terminated"``.
* Divergence: see :class:`DivergenceRule`.
* The compiled loop: when every FMU is in this process and every external input is an
  array, the steps run in C (:mod:`avis.harness.fast_loop`), with the same calls and the
  same results; ``fast=False`` or ``AVIS_FAST_LOOP=0`` keeps the Python loop, and
  ``metadata["loop"]`` says which ran (``"loop_note"``: why not the compiled one).

Examples
--------
>>> from avis.harness.master import run                                   # doctest: +SKIP
>>> result = run(system, stop_time=60.0, step=1e-3, record=["plant.y"])   # doctest: +SKIP
"""

from __future__ import annotations

import atexit
import contextlib
import math
import os
import shutil
import signal
import tempfile
import threading
import time as _time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from avis import __version__ as avis_version
from avis.errors import (
    CosimulationError,
    DivergenceError,
    FmuCrashError,
    FmuStatusError,
    FmuTimeoutError,
    RunInterrupted,
)
from avis.progress import Progress

from . import fast_loop
from .fmu_instance import (
    STEP_TERMINATED,
    FmiCallError,
    extract_fmu,
    is_avis_built,
    is_exchangeable,
    open_instance,
    status_label,
)
from .fmu_process import DEFAULT_TIMEOUT, FmuCallTimedOut, FmuProcessDied, IsolatedFmu, describe_exit
from .results import RunResult, sha256_of_file
from .ssp import write_ssp
from .system import CheckedSystem, System, split_name, unit_of

__all__ = [
    "CosimulationError",
    "DEFAULT_TIMEOUT",
    "DivergenceError",
    "DivergenceRule",
    "FmuCrashError",
    "FmuStatusError",
    "FmuTimeoutError",
    "Isolation",
    "Master",
    "Ordering",
    "StartInputs",
    "reuse_extracted_fmus",
    "run",
]

Ordering = Literal["jacobi", "gauss-seidel"]
Isolation = Literal["foreign", "all", "none"]
StartInputs = Literal["after-outputs", "before-outputs"]
_ORDERINGS = ("jacobi", "gauss-seidel")
_ISOLATIONS = ("foreign", "all", "none")
_START_INPUTS = ("after-outputs", "before-outputs")
_INTEGER_TYPES = frozenset({"Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32",
                            "UInt32", "Int64", "UInt64"})


@dataclass(frozen=True)
class DivergenceRule:
    """When a run is declared divergent.

    Every communication point, each monitored value (every output the master reads: the
    connected outputs and the recorded variables, and every external input value) must be
    finite and satisfy ``|value| <= limit``. ``limit`` defaults to 1e10 in SI units, far
    beyond any physical signal of a vibration table (m, m/s, m/s^2, N) yet reached within a
    few dozen steps by an unstable loop; ``limits`` overrides it per ``"component.variable"``.
    ``enabled=False`` turns the check off (non-finite values then pass silently).
    """

    limit: float = 1e10
    limits: Mapping[str, float] = field(default_factory=dict)
    enabled: bool = True


@dataclass
class _Slot:
    """One component of a run: its FMU instance (in this process or a worker) and where its
    values live in the master's flat array."""

    name: str
    fmu: Path
    instance: Any  # FmuInstance or IsolatedFmu
    isolated: bool
    set_src: np.ndarray | None = None
    set_view: np.ndarray | None = None
    step: Any = None


class _ExtractedFmus:
    """FMUs unzipped once in this process and reused by every master (see
    :func:`reuse_extracted_fmus`), keyed by the archive's resolved path, size and
    modification time (a rebuilt FMU is unzipped again)."""

    def __init__(self) -> None:
        self.folders: dict[tuple[str, int, int], Path] = {}
        self.roots: list[Path] = []

    def folder(self, fmu: Path) -> Path:
        path = Path(fmu).resolve()
        st = path.stat()
        key = (str(path), st.st_size, st.st_mtime_ns)
        folder = self.folders.get(key)
        if folder is not None and folder.is_dir():
            return folder
        if not self.roots:
            self.roots.append(Path(tempfile.mkdtemp(prefix="avis_fmus_")))
        folder = extract_fmu(path, self.roots[0], len(self.folders))
        if folder.parent.resolve() != self.roots[0].resolve():
            self.roots.append(folder.parent)
        self.folders[key] = folder
        return folder

    def clear(self) -> None:
        for root in self.roots:
            shutil.rmtree(root, ignore_errors=True)
        self.roots.clear()
        self.folders.clear()


_REUSED: list[_ExtractedFmus] = []


def reuse_extracted_fmus(enabled: bool = True) -> None:
    """From now on every :class:`Master` in this process unzips an FMU file once and
    reuses the folder in later masters (until the file changes: its path, size and
    modification time are the key); ``False`` stops it and removes the folders, as does
    the process's exit. For a process that runs many co-simulations of the same FMUs
    (a sweep worker runs with it on): a 20 s closed loop of the native FMUs spends about
    a fifth of its time unzipping them (docs/performance.md). An FMU with ``canBeInstantiatedOnlyOncePerProcess`` is still
    unzipped for each master. Two masters running at once in one process share the
    loaded binary of a reused FMU, as two instances in one process do anyway."""
    if enabled and not _REUSED:
        _REUSED.append(_ExtractedFmus())
        atexit.register(_REUSED[0].clear)
    elif not enabled and _REUSED:
        _REUSED.pop().clear()


class Master:
    """Loads the FMUs of a :class:`System` and runs it; reusable for several runs.

    FMUs are extracted once into ``workdir`` (a temporary directory by default, removed by
    :meth:`close`); every :meth:`run` instantiates fresh FMU instances (and, for isolated
    FMUs, fresh worker processes). ``isolate``, ``timeout`` and ``fast`` are the defaults
    of :meth:`run`.
    """

    def __init__(self, system: System, *, workdir: str | Path | None = None,
                 isolate: Isolation = "foreign", timeout: float = DEFAULT_TIMEOUT,
                 fast: bool = True):
        _check_isolation(isolate, timeout)
        self.system = system
        self.isolate = isolate
        self.timeout = timeout
        self.fast = fast
        self._own_workdir = workdir is None
        self._given_workdir = None if workdir is None else Path(workdir)
        self._extracted: dict[Path, Path] = {}
        self._elsewhere: list[Path] = []  # extraction folders outside workdir (see extract_fmu)

    def __enter__(self) -> Master:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Remove the extracted FMUs (if the master created the directory)."""
        for folder in self._elsewhere:
            shutil.rmtree(folder, ignore_errors=True)
        self._elsewhere.clear()
        if self._own_workdir and self._given_workdir is not None:
            shutil.rmtree(self._given_workdir, ignore_errors=True)
            self._given_workdir = None

    @property
    def _workdir(self) -> Path:
        """The folder for extracted FMUs and worker files, made when first needed (a
        master whose FMUs are all reused, :func:`reuse_extracted_fmus`, makes none)."""
        if self._given_workdir is None:
            self._given_workdir = Path(tempfile.mkdtemp(prefix="avis_master_"))
        return self._given_workdir

    def _unzip(self, fmu: Path, model_description=None) -> Path:
        key = fmu.resolve()
        once = bool(getattr(getattr(model_description, "coSimulation", None),
                            "canBeInstantiatedOnlyOncePerProcess", False))
        if key not in self._extracted and _REUSED and not once:
            self._extracted[key] = _REUSED[0].folder(fmu)
        if key not in self._extracted:
            self._workdir.mkdir(parents=True, exist_ok=True)
            folder = extract_fmu(fmu, self._workdir, len(self._extracted))
            if folder.parent.resolve() != self._workdir.resolve():
                self._elsewhere.append(folder.parent)
            self._extracted[key] = folder
        return self._extracted[key]

    def run(
        self,
        stop_time: float,
        step: float,
        *,
        start_time: float = 0.0,
        ordering: Ordering = "jacobi",
        order: Sequence[str] | None = None,
        record: Iterable[str] | None = None,
        output_interval: float | None = None,
        divergence: DivergenceRule | None = None,
        progress: bool | None = None,
        seeds: Mapping[str, int] | None = None,
        ssp_path: str | Path | None = None,
        inputs_at_start: StartInputs = "after-outputs",
        isolate: Isolation | None = None,
        timeout: float | None = None,
        fast: bool | None = None,
    ) -> RunResult:
        """Co-simulate from ``start_time`` to ``stop_time`` [s] with communication step ``step`` [s].

        ``ordering`` is ``"jacobi"`` or ``"gauss-seidel"`` (``order``: component names, default
        the system's order). ``record`` names ``"component.variable"`` numeric or Boolean
        variables (default: every such output); ``output_interval`` [s] must be a multiple of
        ``step`` (default ``step``); the final point is always recorded. ``progress``: True
        shows progress on stderr (a bar on a terminal, a line every 10 % in a log:
        :class:`avis.progress.Progress`), False never, None after the run has taken 2 s. ``seeds``
        (the caller's random seeds) go into the metadata. ``ssp_path``: also write the system
        as an SSP archive there. ``inputs_at_start``: ``"after-outputs"`` (default: the
        outputs at ``t0`` are those after initialisation, external inputs at ``t0`` are set
        before the first step) or ``"before-outputs"`` (external inputs at ``t0`` are set in
        initialisation mode, so outputs at ``t0`` already see them). ``isolate``:
        ``"foreign"`` (FMUs avis did not build run in worker processes), ``"all"`` or
        ``"none"``; ``timeout`` [s]: how long one FMI call of an isolated FMU may take (one
        step: set, doStep and get). ``fast``: run the steps in the compiled loop when the
        run allows it (every FMU in this process, external inputs as arrays, a C compiler;
        :mod:`avis.harness.fast_loop`); False, or ``AVIS_FAST_LOOP=0`` in the environment,
        keeps the Python loop. Results are the same either way; ``metadata["loop"]`` says
        which ran. All three default to the master's.

        Raises :class:`~avis.harness.system.SystemCheckError` before any step,
        :class:`DivergenceError`, :class:`FmuStatusError`, :class:`FmuCrashError` or
        :class:`FmuTimeoutError` (each with ``.result``) during the run.
        """
        isolate = self.isolate if isolate is None else isolate
        timeout = self.timeout if timeout is None else timeout
        fast = self.fast if fast is None else fast
        _check_isolation(isolate, timeout)
        if ordering not in _ORDERINGS:
            raise ValueError(f"ordering must be one of {_ORDERINGS}, not {ordering!r}")
        if inputs_at_start not in _START_INPUTS:
            raise ValueError(f"inputs_at_start must be one of {_START_INPUTS}, not {inputs_at_start!r}")
        if not (step > 0 and math.isfinite(step)):
            raise ValueError(f"step must be a positive finite number of seconds, not {step!r}")
        if not stop_time > start_time:
            raise ValueError(f"stop_time ({stop_time}) must be after start_time ({start_time})")
        divergence = DivergenceRule() if divergence is None else divergence
        record_names = None if record is None else list(record)
        checked = self.system.check(record_names or ())
        if record_names is None:
            record_names = [f"{c.name}.{v.name}" for c in self.system.components
                            for v in checked.model_descriptions[c.name].modelVariables
                            if v.causality == "output" and is_exchangeable(v)]
        if ssp_path is not None:
            write_ssp(self.system, ssp_path, start_time=start_time, stop_time=stop_time, step=step)

        n_steps, last_step, end_time = _grid(start_time, stop_time, step)
        decimation = _decimation(output_interval, step)
        plan = _Plan(checked, record_names, divergence, n_steps)
        order_names = [c.name for c in self.system.components] if order is None else list(order)
        if sorted(order_names) != sorted(c.name for c in self.system.components):
            raise ValueError(f"order {order_names} must name every component exactly once")

        isolated = {c.name for c in self.system.components
                    if isolate == "all" or (isolate == "foreign"
                                            and not is_avis_built(checked.model_descriptions[c.name]))}
        metadata = self._metadata(checked, start_time, stop_time, step, ordering, order_names,
                                  decimation, seeds, divergence, record_names, plan)
        metadata.update(isolated=sorted(isolated), call_timeout=timeout if isolated else None,
                        inputs_at_start=inputs_at_start)
        library, note = _compiled_loop_library(fast, isolated, plan)
        metadata.update(loop="python" if library is None else "compiled", loop_note=note)
        slots: dict[str, _Slot] = {}
        try:
            for c in self.system.components:
                slots[c.name] = self._instantiate(c.name, checked, c.name in isolated, timeout,
                                                  start_time, metadata)
            plan.bind(slots)
            if inputs_at_start == "before-outputs" and (plan.external[0] or plan.external[1]):
                plan.fill_external(0, start_time)
            for c in self.system.components:
                self._initialise(slots[c.name], c.parameters, plan, start_time, stop_time,
                                 inputs_at_start, metadata)
            loop = _Loop(plan, [slots[n] for n in order_names], ordering, start_time, step,
                         n_steps, last_step, end_time, decimation, progress, library)
            return loop.run(metadata)
        finally:
            for slot in slots.values():
                slot.instance.release()

    def _instantiate(self, name: str, checked: CheckedSystem, isolated: bool, timeout: float,
                     start_time: float, metadata: dict) -> _Slot:
        component = self.system.component(name)
        md = checked.model_descriptions[name]
        unzipped = self._unzip(component.fmu, md)
        slot = _Slot(name, component.fmu, None, isolated)
        try:
            if isolated:
                workers = self._workdir / "workers"
                workers.mkdir(exist_ok=True)
                slot.instance = IsolatedFmu(name, md, unzipped, workers, timeout=timeout)
            else:
                slot.instance = open_instance(name, md, unzipped)
            slot.instance.instantiate(logging_on=True)
        except (FmiCallError, FmuProcessDied, FmuCallTimedOut) as error:
            if slot.instance is not None:
                slot.instance.release()
            raise _run_error(slot, error, start_time, None, "instantiation",
                             _empty_result(metadata, "fmu-error", "")) from None
        return slot

    @staticmethod
    def _initialise(slot: _Slot, parameters, plan: _Plan, start_time, stop_time, inputs_at_start,
                    metadata) -> None:
        instance = slot.instance
        variables = plan.checked.variables[slot.name]
        try:
            instance.setup(start_time, stop_time)
            if parameters:
                instance.write([variables[p] for p in parameters], list(parameters.values()))
            instance.enter_initialization()
            if inputs_at_start == "before-outputs":
                external = plan.external_targets_of(slot.name)
                if external:
                    instance.write([variables[split_name(n)[1]] for n, _ in external],
                                   [_typed(variables[split_name(n)[1]].type, plan.z[i])
                                    for n, i in external])
            instance.exit_initialization()
            instance.read_outputs()  # the outputs at t0
        except (FmiCallError, FmuProcessDied, FmuCallTimedOut) as error:
            raise _run_error(slot, error, start_time, None, "initialisation",
                             _empty_result(metadata, "fmu-error", "")) from None

    def _metadata(self, checked, start_time, stop_time, step, ordering, order_names, decimation,
                  seeds, divergence, record_names, plan) -> dict[str, Any]:
        import fmpy

        components = {}
        for c in self.system.components:
            md = checked.model_descriptions[c.name]
            components[c.name] = {
                "fmu": str(c.fmu), "fmu_sha256": sha256_of_file(c.fmu), "guid": md.guid,
                "fmi_version": md.fmiVersion, "model_name": md.modelName,
                "generation_tool": md.generationTool, "avis_built": is_avis_built(md),
                "parameters": dict(c.parameters),
            }
        return {
            "avis_version": avis_version, "fmpy_version": fmpy.__version__,
            "system": self.system.name, "components": components,
            "connections": [[c.start, c.end] for c in self.system.connections],
            "external_inputs": [list(e.targets) for e in self.system.external_inputs],
            "keep_start": list(self.system.keep_start),
            "start_time": start_time, "stop_time": stop_time, "step": step,
            "output_interval": step * decimation, "ordering": ordering,
            "order": order_names if ordering == "gauss-seidel" else None,
            "seeds": dict(seeds or {}),
            "divergence": {"limit": divergence.limit, "limits": dict(divergence.limits),
                           "enabled": divergence.enabled},
            "units": {n: unit_of(checked.variable(n)) for n in record_names},
            "types": {n: checked.variable(n).type for n in record_names},
            "created_utc": _time.strftime("%Y-%m-%dT%H:%M:%SZ", _time.gmtime()),
        }


def run(system: System, stop_time: float, step: float, **options) -> RunResult:
    """Run ``system`` once (see :meth:`Master.run` for the options) and clean up."""
    with Master(system) as master:
        return master.run(stop_time, step, **options)


def _check_isolation(isolate, timeout) -> None:
    if isolate not in _ISOLATIONS:
        raise ValueError(f"isolate must be one of {_ISOLATIONS}, not {isolate!r}")
    if not (isinstance(timeout, (int, float)) and timeout > 0 and math.isfinite(timeout)):
        raise ValueError(f"timeout must be a positive finite number of seconds, not {timeout!r}")


def _compiled_loop_library(fast: bool, isolated: set[str], plan: _Plan):
    """(the compiled loop's library, None) if the run can use it, else (None, why not)."""
    if not fast:
        return None, "fast=False: the Python loop was asked for"
    if os.environ.get(fast_loop.ENVIRONMENT, "").strip() == "0":
        return None, f"{fast_loop.ENVIRONMENT}=0: the Python loop was asked for"
    if isolated:
        return None, (f"{', '.join(sorted(isolated))} run(s) in worker processes, which the "
                      "compiled loop does not drive")
    if plan.external[1]:
        return None, "an external input is a callable, evaluated in Python at every step"
    try:
        return fast_loop.load_library(), None
    except fast_loop.LoopUnavailable as why:
        return None, f"{why}; the Python loop ran"


def _typed(fmi_type: str, value: float):
    if fmi_type == "Boolean":
        return bool(value)
    if fmi_type in _INTEGER_TYPES:
        return int(value)
    return float(value)


def _grid(start_time: float, stop_time: float, step: float) -> tuple[int, float, float]:
    """(number of steps N, size of the last step, end time t_N) for t_k = t0 + k*h."""
    span = (stop_time - start_time) / step
    nearest = round(span)
    if nearest >= 1 and abs(span - nearest) <= 1e-9 * max(1.0, span):
        return nearest, step, start_time + nearest * step
    n_steps = math.ceil(span)
    return n_steps, stop_time - (start_time + (n_steps - 1) * step), stop_time


def _decimation(output_interval: float | None, step: float) -> int:
    if output_interval is None:
        return 1
    ratio = output_interval / step
    decimation = round(ratio)
    if decimation < 1 or abs(ratio - decimation) > 1e-9 * ratio:
        raise ValueError(f"output_interval {output_interval!r} s must be a positive integer multiple "
                         f"of the step {step!r} s")
    return decimation


def _type_rank(fmi_type: str) -> tuple[int, str]:
    """Sort key that puts each FMU's float64 variables first, then one run per other type."""
    return (0, "") if fmi_type in ("Real", "Float64") else (1, fmi_type)


class _Plan:
    """Layout of the flat value array ``z`` shared by all FMUs of a run.

    ``z = [outputs read from FMU 1 | ... | FMU n | external inputs | inputs set on FMU 1 | ...]``.
    The read blocks come first so that one contiguous view covers every monitored value.
    Within an FMU's read block and its input block, variables are grouped by FMI type (one
    batched call per type).
    """

    def __init__(self, checked: CheckedSystem, record: list[str], rule: DivergenceRule, n_steps: int):
        system = checked.system
        self.checked = checked
        connected_inputs = {c.end: c.start for c in system.connections}
        external_targets = [t for e in system.external_inputs for t in e.targets]
        input_names = set(connected_inputs) | set(external_targets)
        read: dict[str, list[str]] = {c.name: [] for c in system.components}
        for name in list(connected_inputs.values()) + [r for r in record if r not in input_names]:
            component, variable = split_name(name)
            if variable not in read[component] and checked.variable(name).causality != "input":
                read[component].append(variable)
        # Recorded inputs that nobody drives stay at their start value: read them from the FMU.
        for name in record:
            component, variable = split_name(name)
            if name not in input_names and variable not in read[component]:
                read[component].append(variable)

        index: dict[str, int] = {}
        names: list[str] = []
        self.read_blocks: dict[str, tuple[int, int]] = {}
        for c in system.components:
            start = len(names)
            variables = checked.variables[c.name]
            for variable in sorted(read[c.name], key=lambda v: _type_rank(variables[v].type)):
                index[f"{c.name}.{variable}"] = len(names)
                names.append(f"{c.name}.{variable}")
            self.read_blocks[c.name] = (start, len(names))
        self.external_start = len(names)
        for target in external_targets:
            index[target] = len(names)  # the target input takes the external value directly
            names.append(target)
        self.external_stop = len(names)
        self.input_blocks: dict[str, tuple[int, int, list[int]]] = {}
        for c in system.components:
            start = len(names)
            driven = []
            for v in checked.model_descriptions[c.name].modelVariables:
                full = f"{c.name}.{v.name}"
                if full in connected_inputs:
                    driven.append((v, index[connected_inputs[full]]))
                elif full in external_targets:
                    driven.append((v, index[full]))
            driven.sort(key=lambda pair: _type_rank(pair[0].type))
            names.extend(f"{c.name}.{v.name}" for v, _ in driven)
            self.input_blocks[c.name] = (start, len(names), [source for _, source in driven])
        for c in system.components:
            start, stop, _ = self.input_blocks[c.name]
            for i in range(start, stop):
                index.setdefault(names[i], i)  # external targets keep their external slot
        self.names = names
        self.index = index
        self.z = np.zeros(len(names))
        self.monitored = self.z[:self.external_stop]

        # Recording: values known at t_k before the FMUs step (read + external blocks), and
        # inputs, known once all inputs of step k are set (after the FMU loop in Gauss-Seidel).
        pre = [(i, n) for i, n in enumerate(record) if index[n] < self.external_stop]
        post = [(i, n) for i, n in enumerate(record) if index[n] >= self.external_stop]
        self.record_names = record
        self.pre_index = np.array([index[n] for _, n in pre], dtype=np.intp)
        self.post_index = np.array([index[n] for _, n in post], dtype=np.intp)
        self.column_order = np.array([i for i, _ in pre] + [i for i, _ in post], dtype=np.intp)

        unknown = sorted(set(rule.limits) - set(names[:self.external_stop]))
        if unknown:
            raise ValueError(f"divergence limits for {unknown}: not values the master reads "
                             f"(monitored: {names[:self.external_stop]})")
        limits = np.full(self.external_stop, float(rule.limit))
        for name, value in rule.limits.items():
            limits[index[name]] = float(value)
        self.limits = limits
        self.rule = rule
        self.weighted = bool(rule.limits)
        self.inverse_limits = 1.0 / limits
        # The sum-of-squares prefilter may trip with every value within its limit (the exact
        # test then decides), never the reverse: its bound lies some roundings below the
        # limit, and a limit whose square would under- or overflow gets the exact test
        # alone. So the rule is exactly "every |v| <= its limit", as the compiled loop tests.
        self.prefilter = self.weighted or 1e-150 < rule.limit < 1e150
        self.prefilter_bound = ((1.0 if self.weighted else float(rule.limit) ** 2) * (1.0 - 1e-12)
                                if self.prefilter else 0.0)
        self.external = self._external_sources(system, n_steps)

    def _external_sources(self, system: System, n_steps: int):
        """(stacked array rows for array signals, slot slice), [(callable, slot slice, name of
        every integer or Boolean target)]."""
        arrays, callables, slot = [], [], self.external_start
        problems = []
        for external in system.external_inputs:
            width = len(external.targets)
            slots = slice(slot, slot + width)
            slot += width
            kinds = [self.checked.variable(t).type for t in external.targets]
            discrete = [(j, t, k) for j, (t, k) in enumerate(zip(external.targets, kinds))
                        if k == "Boolean" or k in _INTEGER_TYPES]
            if callable(external.signal):
                callables.append((external.signal, slots, discrete))
                continue
            values = np.asarray(external.signal, dtype=float).reshape(-1, width)
            if len(values) < n_steps:
                problems.append(f"external input {', '.join(external.targets)}: {len(values)} samples, "
                                f"the run needs {n_steps} (one per step) or {n_steps + 1}")
                continue
            for j, target, kind in discrete:
                problems += _discrete_problems(values[:n_steps + 1, j], target, kind)
            if len(values) == n_steps:  # hold the last value at the final point
                values = np.vstack([values, values[-1:]])
            arrays.append((values[:n_steps + 1], slots))
        if problems:
            raise ValueError("; ".join(problems))
        return arrays, callables

    def fill_external(self, k: int, t: float) -> None:
        """External input values at ``t_k`` into their slots of ``z``."""
        z = self.z
        arrays, callables = self.external
        for values, slots in arrays:
            z[slots] = values[k]
        for source, slots, discrete in callables:
            z[slots] = source(k, t)
            for j, target, kind in discrete:
                problems = _discrete_problems(z[slots][j:j + 1], target, kind)
                if problems:
                    raise ValueError(f"at t = {t!r} s (step {k}): {problems[0]}")

    def external_targets_of(self, component: str) -> list[tuple[str, int]]:
        """(target name, slot in z) of the external inputs driving ``component``."""
        return [(n, i) for i, n in enumerate(self.names[self.external_start:self.external_stop],
                                             self.external_start)
                if split_name(n)[0] == component]

    def bind(self, slots: Mapping[str, _Slot]) -> None:
        """Give every FMU its variables and its views of ``z``."""
        variables = self.checked.variables
        for name, slot in slots.items():
            r_start, r_stop = self.read_blocks[name]
            outputs = [variables[name][split_name(n)[1]] for n in self.names[r_start:r_stop]]
            i_start, i_stop, sources = self.input_blocks[name]
            inputs = [variables[name][split_name(n)[1]] for n in self.names[i_start:i_stop]]
            slot.set_view = self.z[i_start:i_stop]
            slot.set_src = np.array(sources, dtype=np.intp)
            slot.instance.bind(inputs, outputs, slot.set_view, self.z[r_start:r_stop])


def _discrete_problems(values: np.ndarray, target: str, kind: str) -> list[str]:
    finite = np.isfinite(values)
    if kind == "Boolean":
        bad = ~finite | ((values != 0) & (values != 1))
        what = "0 or 1 (false or true)"
    else:
        bad = ~finite | (values != np.round(values))
        what = "whole numbers"
    if not bad.any():
        return []
    first = int(np.flatnonzero(bad)[0])
    return [f"external input {target} is {kind}: its values must be {what}, sample {first} is "
            f"{values[first]!r}"]


class _Loop:
    """The stepping loop of one run; kept separate so that its hot path reads only locals.
    With ``library`` (the compiled loop, :mod:`avis.harness.fast_loop`) the steps run in C;
    everything around them (final row, stop requests, errors, Ctrl-C) is shared."""

    def __init__(self, plan: _Plan, ordered: list[_Slot], ordering: str, t0: float, h: float,
                 n_steps: int, last_step: float, end_time: float, decimation: int, progress,
                 library=None):
        self.plan = plan
        self.library = library
        self.interrupt = _SigintSeen()
        self.ordered = ordered
        self.ordering = ordering
        self.t0, self.h, self.n_steps = t0, h, n_steps
        self.last_step, self.end_time = last_step, end_time
        self.decimation = decimation
        self.progress = Progress(n_steps, "co-simulation", unit="steps", show=progress)
        n_rows = (n_steps - 1) // decimation + 2  # rows at k % decimation == 0, final point
        self.rows = np.empty((n_rows + 1, len(plan.record_names)))  # +1: a divergence point
        self.row_time = np.empty(n_rows + 1)
        self.n_rows = 0

    # -- recording -------------------------------------------------------------------------
    def _record_pre(self, t: float) -> None:
        plan, row = self.plan, self.rows[self.n_rows]
        self.row_time[self.n_rows] = t
        np.take(plan.z, plan.pre_index, out=row[:len(plan.pre_index)])

    def _record_post(self) -> None:
        plan, row = self.plan, self.rows[self.n_rows]
        np.take(plan.z, plan.post_index, out=row[len(plan.pre_index):])
        self.n_rows += 1

    def _gather_inputs(self) -> None:
        z = self.plan.z
        for slot in self.ordered:
            np.take(z, slot.set_src, out=slot.set_view)

    def result(self, metadata: dict, status: str, reason: str | None, **extra) -> RunResult:
        n = self.n_rows
        columns = np.empty((n, len(self.plan.record_names)))
        columns[:, self.plan.column_order] = self.rows[:n]
        signals = {name: columns[:, i].copy() for i, name in enumerate(self.plan.record_names)}
        metadata = dict(metadata, status=status, stop_reason=reason,
                        recorded_points=n, steps_total=self.n_steps, **extra)
        return RunResult(self.row_time[:n].copy(), signals, metadata)

    # -- failure paths -----------------------------------------------------------------------
    def _diverged(self, k: int, t: float, metadata: dict) -> DivergenceError:
        plan = self.plan
        values = plan.monitored
        bad = np.flatnonzero(~(np.abs(values) <= plan.limits))
        if len(bad) == 0:
            return None  # the sum-of-squares prefilter tripped, no value is beyond its limit
        self._gather_inputs()
        if self.n_rows == 0 or self.row_time[self.n_rows - 1] != t:
            self._record_pre(t)
            self._record_post()
        first = int(bad[0])
        name = plan.names[first]
        component = split_name(name)[0]
        kind = "non-finite" if not math.isfinite(values[first]) else f"beyond the limit {plan.limits[first]:g}"
        others = [plan.names[i] for i in bad[1:6]]
        message = (f"divergence at t = {t!r} s (step {k}): {name} = {float(values[first])!r} is {kind}"
                   + (f"; also {', '.join(others)}" + (" ..." if len(bad) > 6 else "") if others else "")
                   + f". {self.n_rows} recorded point(s) kept in .result.")
        return DivergenceError(message, self.result(metadata, "diverged", message), t, component,
                               name, float(values[first]))

    # -- the loop ------------------------------------------------------------------------------
    def run(self, metadata: dict) -> RunResult:
        with _sigint_watch() as interrupt:
            self.interrupt = interrupt
            try:
                if self.library is not None:
                    return self._run_compiled(metadata)
                return self._run(metadata)
            except _StepFailure as failure:
                if interrupt.seen:  # Ctrl-C inside an FMU's own Python code (pythonfmu
                    # turns the KeyboardInterrupt into fmi2Fatal): an interrupt, not a failure
                    raise self._interrupted(failure.args[2], metadata) from None
                raise self._step_failure(failure, metadata) from None
            except _Interrupted as stop:
                raise self._interrupted(stop.args[0], metadata) from None
            except _Tripped as tripped:
                error = self._diverged(*tripped.args, metadata)
                if error is None:  # cannot happen: the loop only trips on a confirmed value
                    raise RuntimeError("divergence prefilter tripped without a value") from None
                raise error from None

    def _interrupted(self, t: float, metadata: dict) -> RunInterrupted:
        message = (f"interrupted at t = {float(t):.6g} s (Ctrl-C); {self.n_rows} recorded "
                   "point(s) kept in .result, marked interrupted")
        return RunInterrupted(message, self.result(metadata, "interrupted", message), float(t))

    def _step_failure(self, failure: "_StepFailure", metadata: dict) -> CosimulationError:
        slot, error, t, h = failure.args
        kept = f". {self.n_rows} recorded point(s) kept in .result."
        return _run_error(slot, error, t, h, None, None, kept,
                          lambda status, reason: self.result(metadata, status, reason))

    def _run(self, metadata: dict) -> RunResult:
        plan = self.plan
        z = plan.z
        take = np.take
        jacobi = self.ordering == "jacobi"
        slots = [(s, s.instance.stepper(), s.set_src, s.set_view, len(s.set_src) > 0)
                 for s in self.ordered]
        # Jacobi: isolated FMUs get their step request first and are collected last, so that
        # they step in parallel with each other and with the FMUs in this process.
        isolated = [(s, s.instance.start_step, s.instance.finish_step)
                    for s in self.ordered if s.isolated] if jacobi else []
        local = [(s, step) for (s, step, *_r) in slots if not (jacobi and s.isolated)]
        gathers = [(src, view) for (_s, _st, src, view, has) in slots if has]
        t0, h, n_steps, decimation = self.t0, self.h, self.n_steps, self.decimation
        last_step = self.last_step
        has_external = bool(plan.external[0] or plan.external[1])
        fill_external = plan.fill_external
        check = plan.rule.enabled
        monitored = plan.monitored
        weighted, inverse_limits, limits = plan.weighted, plan.inverse_limits, plan.limits
        scratch = np.empty_like(monitored)
        prefilter, bound = plan.prefilter, plan.prefilter_bound
        rows, row_time = self.rows, self.row_time
        all_index = np.concatenate([plan.pre_index, plan.post_index])
        pre_index, post_index, n_pre = plan.pre_index, plan.post_index, len(plan.pre_index)
        has_post = len(post_index) > 0
        progress = self.progress
        next_record = 0
        self.n_rows = 0
        terminated: list[_Slot] = []
        current = None
        t = hk = t0
        try:
            for k in range(n_steps):
                t = t0 + k * h
                hk = h if k < n_steps - 1 else last_step
                if has_external:
                    fill_external(k, t)
                if check:
                    if not prefilter:
                        square = math.inf
                    elif weighted:
                        np.multiply(monitored, inverse_limits, out=scratch)
                        square = scratch.dot(scratch)
                    else:
                        square = monitored.dot(monitored)
                    if not square <= bound and not (np.abs(monitored) <= limits).all():
                        raise _Tripped(k, t)
                recording = k == next_record
                if jacobi:
                    for src, view in gathers:
                        take(z, src, out=view)
                    if recording:
                        row_time[self.n_rows] = t
                        take(z, all_index, out=rows[self.n_rows])
                        self.n_rows += 1
                        next_record += decimation
                    for current, start, _finish in isolated:
                        start(t, hk)
                    for current, step in local:
                        if step(t, hk) == STEP_TERMINATED:
                            terminated.append(current)
                    for current, _start, finish in isolated:
                        if finish() == STEP_TERMINATED:
                            terminated.append(current)
                else:
                    if recording:
                        row = rows[self.n_rows]
                        row_time[self.n_rows] = t
                        take(z, pre_index, out=row[:n_pre])
                    for current, step, src, view, has_inputs in slots:
                        if has_inputs:
                            take(z, src, out=view)
                        if step(t, hk) == STEP_TERMINATED:
                            terminated.append(current)
                    if recording:
                        if has_post:
                            take(z, post_index, out=row[n_pre:])
                        self.n_rows += 1
                        next_record += decimation
                if terminated:
                    break
                if not k & 1023:
                    progress.update(k)
        except (FmiCallError, FmuProcessDied, FmuCallTimedOut) as error:
            raise _StepFailure(current, error, t, hk) from None
        except KeyboardInterrupt:
            raise _Interrupted(t) from None
        if terminated:
            return self._finish_terminated(terminated, k, t, hk, metadata)
        return self._completed(metadata)

    def _run_compiled(self, metadata: dict) -> RunResult:
        """The steps in C, a chunk of about 20 ms per call; the same failure paths as
        :meth:`_run` (the C loop stops at the step of the event, in the state the Python loop
        raises in)."""
        plan, ordered, t0, h = self.plan, self.ordered, self.t0, self.h
        steps = [(s.instance.native_step(), s.set_src, s.set_view) for s in ordered]
        loop = fast_loop.CompiledLoop(
            self.library, plan.z, steps, jacobi=self.ordering == "jacobi", t0=t0, h=h,
            n_steps=self.n_steps, last_step=self.last_step,
            external=[(values, slots.start) for values, slots in plan.external[0]],
            limits=plan.limits if plan.rule.enabled else None, rows=self.rows,
            row_time=self.row_time, pre_index=plan.pre_index, post_index=plan.post_index,
            decimation=self.decimation)
        try:
            while True:
                event = loop.run()
                self.n_rows = loop.n_rows
                k = event.k
                t = t0 + k * h
                if event.kind == "chunk":
                    if self.interrupt.seen:  # a Ctrl-C that an FMU's callback swallowed
                        raise _Interrupted(t)
                    self.progress.update(k)
                    if k >= self.n_steps:
                        return self._completed(metadata)
                    continue
                hk = h if k < self.n_steps - 1 else self.last_step
                if event.kind == "diverged":
                    raise _Tripped(k, t)
                if event.kind == "failed":
                    slot = ordered[event.slot]
                    raise _StepFailure(slot, slot.instance.failure(event.function, event.status),
                                       t, hk)
                terminated = [ordered[i] for i in event.terminated]
                for slot, last in zip(terminated, event.last_times):
                    if last is not None:
                        slot.instance.last_successful_time = last
                return self._finish_terminated(terminated, k, t, hk, metadata)
        except KeyboardInterrupt:
            self.n_rows = loop.n_rows
            raise _Interrupted(t0 + loop.k * h) from None

    def _completed(self, metadata: dict) -> RunResult:
        # Final point t_N: outputs are known; inputs shown are those that would be applied next.
        self._final_row(self.n_steps, self.end_time)
        self.progress.close(self.n_steps)
        return self.result(metadata, "completed", None)

    def _final_row(self, k: int, t_end: float) -> None:
        plan = self.plan
        if plan.external[0] or plan.external[1]:
            plan.fill_external(k, t_end)
        if plan.rule.enabled and not (np.abs(plan.monitored) <= plan.limits).all():
            raise _Tripped(k, t_end)
        self._gather_inputs()
        self._record_pre(t_end)
        self._record_post()

    def _finish_terminated(self, terminated: list[_Slot], k: int, t: float, hk: float,
                           metadata: dict) -> RunResult:
        """An FMU asked to stop in the step from ``t``: a last row, then a normal end."""
        t_next = t + hk if k < self.n_steps - 1 else self.end_time
        times = [s.instance.last_successful_time for s in terminated]
        known = [x for x in times if x is not None and t < x <= t_next]
        t_end = min(known) if known else t_next
        try:
            self._final_row(k + 1, t_end)
        except _Tripped as tripped:
            raise self._diverged(*tripped.args, metadata) from None
        self.progress.close(k + 1)
        names = ", ".join(s.name for s in terminated)
        how = {2: "fmi2DoStep returned fmi2Discard and fmi2Terminated is true",
               3: "fmi3DoStep set terminateSimulation"}
        reasons = "; ".join(f"{s.name}: {how.get(_major(s), 'it asked to stop')}" for s in terminated)
        note = (f"{names} asked to end the simulation in the step from t = {t!r} s ({reasons}); "
                f"the run ends there normally with a last row at t = {t_end!r} s, before the "
                f"stop time {metadata['stop_time']!r} s")
        return self.result(metadata, "terminated", note, terminated_by=[s.name for s in terminated],
                           end_time=t_end)


def _major(slot: _Slot) -> int:
    return int(str(slot.instance.md.fmiVersion).split(".")[0])


class _StepFailure(Exception):
    """Internal: an FMI call failed, crashed or hung in the loop (slot, error, t, step)."""


class _Tripped(Exception):
    """Internal: a monitored value is non-finite or beyond its limit at (k, t)."""


class _Interrupted(Exception):
    """Internal: Ctrl-C in the loop at (t)."""


class _SigintSeen:
    seen = False


@contextlib.contextmanager
def _sigint_watch():
    """Note a Ctrl-C during the loop (then raise KeyboardInterrupt as usual), so that an
    interrupt that an FMU turned into an error status is still told as an interrupt."""
    flag = _SigintSeen()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    previous = signal.getsignal(signal.SIGINT)
    if not callable(previous):  # SIGINT ignored or left to C code: leave it so
        yield flag
        return

    def handler(signum, frame):
        flag.seen = True
        previous(signum, frame)  # the default handler raises KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)


def _run_error(slot: _Slot, error: Exception, t: float, h: float | None, stage: str | None,
               result: RunResult | None, kept: str = "", make_result=None) -> CosimulationError:
    """The avis error for an FMI failure, a dead worker or a call that timed out."""
    where = f"at t = {t!r} s" + (f" (step size {h!r} s)" if h is not None else "")
    during = f" during {stage}" if stage else ""
    fmu = f" [FMU {slot.fmu}" + (", in a worker process]" if slot.isolated else "]")
    if isinstance(error, FmiCallError):
        major = _major(slot)
        label = f"fmi{major}{status_label(error.status)}"
        what = error.detail or f"{error.function} returned {label}"
        message = f"{slot.name}: {what} {where}{during}{fmu}" + kept
        status, function, log = "fmu-error", error.function, slot.instance.log_lines()
    elif isinstance(error, FmuProcessDied):
        message = (f"{slot.name}: the FMU's worker process {describe_exit(error.signal, error.exit_status)} "
                   f"in {error.function} {where}{during}{fmu}" + kept)
        status, function, log = "fmu-crashed", error.function, slot.instance.log_lines()
    else:
        message = (f"{slot.name}: {error.function} {where}{during} did not return within "
                   f"{error.timeout:g} s; the worker process was stopped{fmu}" + kept)
        status, function, log = "fmu-timeout", error.function, slot.instance.log_lines()
    if result is None:
        result = make_result(status, message)
    else:
        result.metadata.update(status=status, stop_reason=message)
    if isinstance(error, FmiCallError):
        return FmuStatusError(message, result, t, slot.name, function, error.status, log=log)
    if isinstance(error, FmuProcessDied):
        text = message + "".join(f"\n  {title}:\n" + "\n".join(f"    {line}" for line in lines)
                                 for title, lines in (("worker output", error.output.splitlines()),
                                                      ("FMU log", log)) if lines)
        return FmuCrashError(text, result, t, slot.name, function, signal=error.signal,
                             exit_status=error.exit_status)
    return FmuTimeoutError(message, result, t, slot.name, function, error.timeout)


def _empty_result(metadata: dict, status: str, reason: str) -> RunResult:
    names = list(metadata.get("units", {}))
    return RunResult(np.empty(0), {n: np.empty(0) for n in names},
                     dict(metadata, status=status, stop_reason=reason, recorded_points=0))


