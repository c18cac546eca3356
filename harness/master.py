"""Fixed-step co-simulation master for FMI 2.0 co-simulation FMUs loaded with FMPy.

Semantics (docs/master.md has the full statement):

* Communication points are ``t_k = t0 + k*h`` computed from the integer ``k`` (no
  accumulated drift); the last step is clipped so that the run ends exactly at the stop time.
* Outputs read at ``t_k`` are the FMU's values at ``t_k``; inputs set at ``t_k`` are held
  over the step ``[t_k, t_k+1]``.
* ``"jacobi"``: at ``t_k`` all inputs are set from the outputs at ``t_k``, then every FMU
  steps. ``"gauss-seidel"``: FMUs step one after the other in ``order``; an FMU later in
  the order receives the outputs that earlier FMUs produced by their step to ``t_k+1``.
* Per FMU and step: one ``fmi2SetReal`` (its inputs), one ``fmi2DoStep``, one
  ``fmi2GetReal`` (its connected outputs and recorded variables), through precomputed
  value-reference and value arrays; values are gathered with one ``numpy.take`` per FMU.
* Divergence: see :class:`DivergenceRule`.

Examples
--------
>>> from avis.harness.master import run                                   # doctest: +SKIP
>>> result = run(system, stop_time=60.0, step=1e-3, record=["plant.y"])   # doctest: +SKIP
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time as _time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from ctypes import POINTER, byref, c_double, c_uint
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from .results import RunResult, sha256_of_file
from .system import CheckedSystem, System, split_name, unit_of
from avis.errors import CosimulationError, DivergenceError, FmuStatusError
from avis.progress import Progress

__all__ = [
    "CosimulationError",
    "DivergenceError",
    "DivergenceRule",
    "FmuStatusError",
    "Master",
    "Ordering",
    "run",
]

Ordering = Literal["jacobi", "gauss-seidel"]
_ORDERINGS = ("jacobi", "gauss-seidel")
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_FMI2_WARNING = 1
_FMI2_FATAL = 4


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
class _Instance:
    """One loaded FMU and the master's precomputed exchange arrays for it."""

    name: str
    fmu: Any  # fmpy.fmi2.FMU2Slave
    md: Any
    log: deque
    callbacks: Any = None
    dead: bool = False  # returned fmi2Fatal: no further FMI call is allowed
    get_vr: Any = None
    get_n: int = 0
    get_ptr: Any = None
    set_vr: Any = None
    set_n: int = 0
    set_ptr: Any = None
    set_src: np.ndarray | None = None
    set_view: np.ndarray | None = None


class Master:
    """Loads the FMUs of a :class:`System` and runs it; reusable for several runs.

    FMUs are extracted once into ``workdir`` (a temporary directory by default, removed by
    :meth:`close`); every :meth:`run` instantiates fresh FMU instances.
    """

    def __init__(self, system: System, *, workdir: str | Path | None = None):
        self.system = system
        self._own_workdir = workdir is None
        self._workdir = Path(tempfile.mkdtemp(prefix="avis_master_") if workdir is None else workdir)
        self._extracted: dict[Path, Path] = {}

    def __enter__(self) -> Master:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Remove the extracted FMUs (if the master created the directory)."""
        if self._own_workdir:
            shutil.rmtree(self._workdir, ignore_errors=True)

    def _unzip(self, fmu: Path) -> Path:
        from fmpy import extract

        key = fmu.resolve()
        if key not in self._extracted:
            target = self._workdir / f"{len(self._extracted)}_{fmu.stem}"
            self._extracted[key] = Path(extract(str(fmu), str(target)))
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
    ) -> RunResult:
        """Co-simulate from ``start_time`` to ``stop_time`` [s] with communication step ``step`` [s].

        ``ordering`` is ``"jacobi"`` or ``"gauss-seidel"`` (``order``: component names, default
        the system's order). ``record`` names ``"component.variable"`` Real variables (default:
        every output); ``output_interval`` [s] must be a multiple of ``step`` (default ``step``);
        the final point is always recorded. ``progress``: True shows progress on stderr (a bar on a
        terminal, a line every 10 % in a log: :class:`avis.progress.Progress`), False never, None
        after the run has taken 2 s. ``seeds`` (the caller's random seeds) go into
        the metadata. ``ssp_path``: also write the system as an SSP archive there.

        Raises :class:`~avis.harness.system.SystemCheckError` before any step,
        :class:`DivergenceError` or :class:`FmuStatusError` (with ``.result``) during the run.
        """
        if ordering not in _ORDERINGS:
            raise ValueError(f"ordering must be one of {_ORDERINGS}, not {ordering!r}")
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
                            if v.causality == "output" and v.type == "Real"]
        if ssp_path is not None:
            from .ssp import write_ssp
            write_ssp(self.system, ssp_path, start_time=start_time, stop_time=stop_time, step=step)

        n_steps, last_step, end_time = _grid(start_time, stop_time, step)
        decimation = _decimation(output_interval, step)
        plan = _Plan(checked, record_names, divergence, n_steps)
        order_names = [c.name for c in self.system.components] if order is None else list(order)
        if sorted(order_names) != sorted(c.name for c in self.system.components):
            raise ValueError(f"order {order_names} must name every component exactly once")

        metadata = self._metadata(checked, start_time, stop_time, step, ordering, order_names,
                                  decimation, seeds, divergence, record_names, plan)
        instances = {c.name: self._instantiate(c.name, checked) for c in self.system.components}
        try:
            plan.bind(instances)
            for c in self.system.components:
                self._initialise(instances[c.name], c.parameters, start_time, stop_time, metadata)
            loop = _Loop(plan, [instances[n] for n in order_names], ordering, start_time, step,
                         n_steps, last_step, end_time, decimation, progress)
            return loop.run(metadata)
        finally:
            for instance in instances.values():
                _release(instance)

    def _instantiate(self, name: str, checked: CheckedSystem) -> _Instance:
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy

        component = self.system.component(name)
        md = checked.model_descriptions[name]
        log: deque = deque(maxlen=20)

        def logger(_env, _instance, status, category, message):
            label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
            log.append(f"[{label}] {message.decode('utf-8', 'replace')}")

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(byref(callbacks))
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(self._unzip(component.fmu)),
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        fmu.instantiate(callbacks=callbacks, loggingOn=False)
        return _Instance(name, fmu, md, log, callbacks)

    @staticmethod
    def _initialise(instance: _Instance, parameters, start_time, stop_time, metadata) -> None:
        fmu = instance.fmu
        by_name = {v.name: v for v in instance.md.modelVariables}
        typed: dict[str, tuple[list[int], list[Any]]] = {}
        for pname, value in parameters.items():
            var = by_name[pname]
            vrs, values = typed.setdefault(var.type, ([], []))
            vrs.append(var.valueReference)
            values.append(value)
        try:
            fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
            for fmi_type, (vrs, values) in typed.items():
                if fmi_type == "Real":
                    fmu.setReal(vrs, [float(v) for v in values])
                elif fmi_type in ("Integer", "Enumeration"):
                    fmu.setInteger(vrs, [int(v) for v in values])
                elif fmi_type == "Boolean":
                    fmu.setBoolean(vrs, [bool(v) for v in values])
                elif fmi_type == "String":
                    fmu.setString(vrs, [str(v) for v in values])
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
        except Exception as error:
            status = getattr(error, "status", 3)
            instance.dead = status >= _FMI2_FATAL
            message = (f"{instance.name}: initialisation failed at t = {start_time!r} s: {error}"
                       + _log_tail(instance))
            raise FmuStatusError(message, _empty_result(metadata, "fmu-error", message), start_time,
                                 instance.name, getattr(error, "function", "initialisation"),
                                 status) from error

    def _metadata(self, checked, start_time, stop_time, step, ordering, order_names, decimation,
                  seeds, divergence, record_names, plan) -> dict[str, Any]:
        import fmpy

        try:
            from avis import __version__ as avis_version
        except Exception:  # noqa: BLE001 - metadata must not stop a run
            avis_version = None
        components = {}
        for c in self.system.components:
            md = checked.model_descriptions[c.name]
            components[c.name] = {
                "fmu": str(c.fmu), "fmu_sha256": sha256_of_file(c.fmu), "guid": md.guid,
                "model_name": md.modelName, "generation_tool": md.generationTool,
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
            "created_utc": _time.strftime("%Y-%m-%dT%H:%M:%SZ", _time.gmtime()),
        }


def run(system: System, stop_time: float, step: float, **options) -> RunResult:
    """Run ``system`` once (see :meth:`Master.run` for the options) and clean up."""
    with Master(system) as master:
        return master.run(stop_time, step, **options)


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


class _Plan:
    """Layout of the flat value array ``z`` shared by all FMUs of a run.

    ``z = [outputs read from FMU 1 | ... | FMU n | external inputs | inputs set on FMU 1 | ...]``.
    The read blocks come first so that one contiguous view covers every monitored value.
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
            for variable in read[c.name]:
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
            sources = []
            for v in checked.model_descriptions[c.name].modelVariables:
                full = f"{c.name}.{v.name}"
                if full in connected_inputs:
                    sources.append(index[connected_inputs[full]])
                elif full in external_targets:
                    sources.append(index[full])
                else:
                    continue
                names.append(full)
            self.input_blocks[c.name] = (start, len(names), sources)
        for c in system.components:
            start, stop, _ = self.input_blocks[c.name]
            for i in range(start, stop):
                index.setdefault(names[i], i)  # external targets keep their external slot
        self.names = names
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
        self.external = self._external_sources(system, n_steps)

    def _external_sources(self, system: System, n_steps: int):
        """(stacked array rows for array signals, slot slice), [(callable, slot slice)]."""
        arrays, callables, slot = [], [], self.external_start
        problems = []
        for external in system.external_inputs:
            width = len(external.targets)
            slots = slice(slot, slot + width)
            slot += width
            if callable(external.signal):
                callables.append((external.signal, slots))
                continue
            values = np.asarray(external.signal, dtype=float).reshape(-1, width)
            if len(values) < n_steps:
                problems.append(f"external input {', '.join(external.targets)}: {len(values)} samples, "
                                f"the run needs {n_steps} (one per step) or {n_steps + 1}")
                continue
            if len(values) == n_steps:  # hold the last value at the final point
                values = np.vstack([values, values[-1:]])
            arrays.append((values[:n_steps + 1], slots))
        if problems:
            raise ValueError("; ".join(problems))
        return arrays, callables

    def bind(self, instances: Mapping[str, _Instance]) -> None:
        """Precompute value-reference arrays and pointers into ``z`` for every FMU."""
        variables = self.checked.variables
        for name, instance in instances.items():
            start, stop = self.read_blocks[name]
            vrs = [variables[name][split_name(n)[1]].valueReference for n in self.names[start:stop]]
            instance.get_n = len(vrs)
            instance.get_vr = (c_uint * len(vrs))(*vrs)
            instance.get_ptr = self.z[start:stop].ctypes.data_as(POINTER(c_double))
            start, stop, sources = self.input_blocks[name]
            vrs = [variables[name][split_name(n)[1]].valueReference for n in self.names[start:stop]]
            instance.set_n = len(vrs)
            instance.set_vr = (c_uint * len(vrs))(*vrs)
            instance.set_view = self.z[start:stop]
            instance.set_ptr = instance.set_view.ctypes.data_as(POINTER(c_double))
            instance.set_src = np.array(sources, dtype=np.intp)


class _Loop:
    """The stepping loop of one run; kept separate so that its hot path reads only locals."""

    def __init__(self, plan: _Plan, ordered: list[_Instance], ordering: str, t0: float, h: float,
                 n_steps: int, last_step: float, end_time: float, decimation: int, progress):
        self.plan = plan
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
        for instance in self.ordered:
            np.take(z, instance.set_src, out=instance.set_view)

    def _fill_external(self, k: int, t: float) -> None:
        z = self.plan.z
        arrays, callables = self.plan.external
        for values, slots in arrays:
            z[slots] = values[k]
        for signal, slots in callables:
            z[slots] = signal(k, t)

    def result(self, metadata: dict, status: str, reason: str | None) -> RunResult:
        n = self.n_rows
        columns = np.empty((n, len(self.plan.record_names)))
        columns[:, self.plan.column_order] = self.rows[:n]
        signals = {name: columns[:, i].copy() for i, name in enumerate(self.plan.record_names)}
        metadata = dict(metadata, status=status, stop_reason=reason,
                        recorded_points=n, steps_total=self.n_steps)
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

    def _failed(self, instance: _Instance, function: str, status: int, t: float, h: float,
                metadata: dict) -> FmuStatusError:
        if status >= _FMI2_FATAL:
            instance.dead = True
        label = _STATUS[status] if 0 <= status < len(_STATUS) else f"illegal status {status}"
        message = (f"{instance.name}: {function} returned fmi2{label.capitalize()} at t = {t!r} s "
                   f"(step size {h!r} s)" + _log_tail(instance)
                   + f". {self.n_rows} recorded point(s) kept in .result.")
        return FmuStatusError(message, self.result(metadata, "fmu-error", message), t,
                              instance.name, function, status)

    # -- the loop ------------------------------------------------------------------------------
    def run(self, metadata: dict) -> RunResult:
        try:
            return self._run(metadata)
        except _StepFailure as failure:
            raise self._failed(*failure.args, metadata) from None
        except _Tripped as tripped:
            error = self._diverged(*tripped.args, metadata)
            if error is None:  # cannot happen: the loop only trips on a confirmed value
                raise RuntimeError("divergence prefilter tripped without a value") from None
            raise error from None

    def _run(self, metadata: dict) -> RunResult:
        plan = self.plan
        z = plan.z
        take = np.take
        jacobi = self.ordering == "jacobi"
        fmus = [(i, i.fmu.component, i.fmu.dll.fmi2SetReal, i.set_vr, i.set_n, i.set_ptr,
                 i.set_src, i.set_view, i.fmu.dll.fmi2DoStep, i.fmu.dll.fmi2GetReal, i.get_vr,
                 i.get_n, i.get_ptr) for i in self.ordered]
        setters = [(i, c, set_, svr, sn, sptr, src, view)
                   for (i, c, set_, svr, sn, sptr, src, view, *_rest) in fmus if sn]
        steppers = [(i, c, do_step) for (i, c, *_s, do_step, _g, _gv, _gn, _gp) in fmus]
        getters = [(i, c, get, gvr, gn, gptr)
                   for (i, c, *_s, _d, get, gvr, gn, gptr) in fmus if gn]
        for instance, c, get, vr, n, ptr in getters:  # outputs at t0, after initialisation
            status = get(c, vr, n, ptr)
            if status > _FMI2_WARNING:
                raise _StepFailure(instance, "fmi2GetReal", status, self.t0, 0.0)
        t0, h, n_steps, decimation = self.t0, self.h, self.n_steps, self.decimation
        last_step = self.last_step
        has_external = bool(plan.external[0] or plan.external[1])
        fill_external = self._fill_external
        check = plan.rule.enabled
        monitored = plan.monitored
        weighted, inverse_limits, limits = plan.weighted, plan.inverse_limits, plan.limits
        scratch = np.empty_like(monitored)
        bound = 1.0 if weighted else plan.rule.limit ** 2
        rows, row_time = self.rows, self.row_time
        # Jacobi: outputs at t_k and the inputs set at t_k are all in z after the set phase, so
        # one take records a row. Gauss-Seidel: values at t_k before the FMU loop, inputs after.
        all_index = np.concatenate([plan.pre_index, plan.post_index])
        pre_index, post_index, n_pre = plan.pre_index, plan.post_index, len(plan.pre_index)
        has_post = len(post_index) > 0
        progress = self.progress
        next_record = 0
        self.n_rows = 0
        for k in range(n_steps):
            t = t0 + k * h
            hk = h if k < n_steps - 1 else last_step
            if has_external:
                fill_external(k, t)
            if check:
                if weighted:
                    np.multiply(monitored, inverse_limits, out=scratch)
                    square = scratch.dot(scratch)
                else:
                    square = monitored.dot(monitored)
                if not square <= bound and not (np.abs(monitored) <= limits).all():
                    raise _Tripped(k, t)
            recording = k == next_record
            if jacobi:
                for instance, c, set_, svr, sn, sptr, src, view in setters:
                    take(z, src, out=view)
                    status = set_(c, svr, sn, sptr)
                    if status > _FMI2_WARNING:
                        raise _StepFailure(instance, "fmi2SetReal", status, t, hk)
                if recording:
                    row_time[self.n_rows] = t
                    take(z, all_index, out=rows[self.n_rows])
                    self.n_rows += 1
                    next_record += decimation
                for instance, c, do_step in steppers:
                    status = do_step(c, t, hk, 1)
                    if status > _FMI2_WARNING:
                        raise _StepFailure(instance, "fmi2DoStep", status, t, hk)
                for instance, c, get, gvr, gn, gptr in getters:
                    status = get(c, gvr, gn, gptr)
                    if status > _FMI2_WARNING:
                        raise _StepFailure(instance, "fmi2GetReal", status, t + hk, hk)
            else:
                if recording:
                    row = rows[self.n_rows]
                    row_time[self.n_rows] = t
                    take(z, pre_index, out=row[:n_pre])
                for (instance, c, set_, svr, sn, sptr, src, view, do_step, get, gvr, gn,
                     gptr) in fmus:
                    if sn:
                        take(z, src, out=view)
                        status = set_(c, svr, sn, sptr)
                        if status > _FMI2_WARNING:
                            raise _StepFailure(instance, "fmi2SetReal", status, t, hk)
                    status = do_step(c, t, hk, 1)
                    if status > _FMI2_WARNING:
                        raise _StepFailure(instance, "fmi2DoStep", status, t, hk)
                    if gn:
                        status = get(c, gvr, gn, gptr)
                        if status > _FMI2_WARNING:
                            raise _StepFailure(instance, "fmi2GetReal", status, t + hk, hk)
                if recording:
                    if has_post:
                        take(z, post_index, out=row[n_pre:])
                    self.n_rows += 1
                    next_record += decimation
            if not k & 1023:
                progress.update(k)
        # Final point t_N: outputs are known; inputs shown are those that would be applied next.
        t_end = self.end_time
        if has_external:
            fill_external(n_steps, t_end)
        if check and not (np.abs(monitored) <= limits).all():
            raise _Tripped(n_steps, t_end)
        self._gather_inputs()
        self._record_pre(t_end)
        self._record_post()
        progress.close(n_steps)
        return self.result(metadata, "completed", None)


class _StepFailure(Exception):
    """Internal: an FMI call failed in the loop (instance, function, status, t, step)."""


class _Tripped(Exception):
    """Internal: a monitored value is non-finite or beyond its limit at (k, t)."""


def _log_tail(instance: _Instance) -> str:
    if not instance.log:
        return ""
    return "; FMU log: " + " | ".join(list(instance.log)[-5:])


def _empty_result(metadata: dict, status: str, reason: str) -> RunResult:
    names = list(metadata.get("units", {}))
    return RunResult(np.empty(0), {n: np.empty(0) for n in names},
                     dict(metadata, status=status, stop_reason=reason, recorded_points=0))


def _release(instance: _Instance) -> None:
    """Terminate and free an FMU instance unless it returned fmi2Fatal (then no call is allowed)."""
    if instance.dead:
        return
    fmu = instance.fmu
    try:
        fmu.terminate()
    except Exception:  # noqa: BLE001 - an FMU in error state may refuse; free it anyway
        pass
    try:
        fmu.freeInstance()
    except Exception:  # noqa: BLE001
        pass
