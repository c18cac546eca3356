"""Small pythonfmu FMUs for the co-simulation master tests, built from source in the test session.

Each toy is a few lines of Python whose exact discrete behaviour the tests derive by hand:

* ``avis_toy_lowpass``: first-order low-pass plant, exact discretisation for an input held
  over the step: ``y <- a*y + (1 - a)*gain*u`` with ``a = exp(-h/tau)``.
  Input ``u`` [N], output ``y`` [m], parameters ``tau`` [s], ``gain`` [m/N], ``y0`` [m].
* ``avis_toy_gain``: proportional controller computed in the step from the input held over
  it: ``u <- k*(r - y)``. Inputs ``y`` [m], ``r`` [m], output ``u`` [N], parameter ``k`` [N/m].
* ``avis_toy_gain_init``: the same law, also evaluated when initialisation ends, so its
  output at ``t0`` depends on the inputs set during initialisation.
* ``avis_toy_probe``: records what the master does to it: the communication point of the
  last ``doStep`` (``t_seen`` [s]), the number of ``fmi2GetReal``/``fmi2SetReal`` calls
  received during the previous step (``get_calls``, ``set_calls``), an Integer output
  ``steps`` and a Real input ``x`` [m] that it echoes to ``x_seen`` [m].
* ``avis_toy_failing``: its ``do_step`` raises once the communication point reaches
  ``fail_time`` [s] (pythonfmu turns this into an fmi2Fatal/fmi2Error status).

:func:`build_crashing_controller` builds controllers that follow the contract until their
``doStep`` crashes the process (SIGSEGV), exits it (``os._exit(0)``) or never returns.

Module names are unique because all pythonfmu FMUs in one process share one interpreter.
"""

from __future__ import annotations

import re
import textwrap
import zipfile
from pathlib import Path

from avis.build_scripts.model_description import GENERATION_TOOL, finalize_model_description
from avis.harness.system import Component, Connection, System

__all__ = ["FAILURE_KINDS", "TOY_SOURCES", "build_all_toys", "build_crashing_controller",
           "build_toy", "probe_loop", "set_generation_tool"]

# pythonfmu 0.7 has no unit attribute; this adapter adds one to the generated XML only.
# Toy: the toys' base; it registers the Real variables of VARIABLES (value references in
# that order), variable() sets one attribute and registers it. pythonfmu builds the Fmi2Slave class of longest hierarchy.
_UNIT_ADAPTER = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real


class RealWithUnit(Real):
    def __init__(self, name, unit=None, **kwargs):
        super().__init__(name, **kwargs)
        self._unit = unit

    def to_xml(self):
        node = super().to_xml()
        if self._unit is not None:
            node.find("Real").set("unit", self._unit)
        return node


def parameter(name, unit):
    return RealWithUnit(name, unit=unit, causality=Fmi2Causality.parameter,
                        variability=Fmi2Variability.tunable)


class Toy(Fmi2Slave):
    author = "avis tests"
    VARIABLES = ()  # (name, unit, causality[, start]) in value-reference order

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for spec in self.VARIABLES:
            self.variable(*spec)

    def variable(self, name, unit, causality, start=0.0):
        setattr(self, name, start)
        if causality == "parameter":
            self.register_variable(parameter(name, unit))
        else:
            self.register_variable(RealWithUnit(name, unit=unit,
                                                causality=getattr(Fmi2Causality, causality)))
'''

_GAIN = _UNIT_ADAPTER + '''


class Gain(Toy):
    description = "proportional controller u = k (r - y), computed in the step"

    VARIABLES = (("k", "N/m", "parameter", 1.0), ("y", "m", "input"), ("r", "m", "input"),
                 ("u", "N", "output"))

    def law(self):
        return self.k * (self.r - self.y)

    def do_step(self, current_time, step_size):
        self.u = self.law()
        return True
'''

TOY_SOURCES: dict[str, str] = {
    "avis_toy_lowpass": _UNIT_ADAPTER + '''
import math


class LowPass(Toy):
    description = "first-order low-pass plant, exact for an input held over the step"

    VARIABLES = (("tau", "s", "parameter", 0.01), ("gain", "m/N", "parameter", 1.0),
                 ("y0", "m", "parameter"), ("u", "N", "input"), ("y", "m", "output"))

    def exit_initialization_mode(self):
        self.y = self.y0

    def do_step(self, current_time, step_size):
        a = math.exp(-step_size / self.tau)
        self.y = a * self.y + (1.0 - a) * self.gain * self.u
        return True
''',
    "avis_toy_gain": _GAIN,
    "avis_toy_gain_init": _GAIN + '''


class GainInit(Gain):
    description = "u = k (r - y), computed in the step and also when initialisation ends"

    def exit_initialization_mode(self):
        self.u = self.law()
''',
    "avis_toy_probe": _UNIT_ADAPTER + '''


class Probe(Toy):
    description = "records communication points and FMI call counts"

    VARIABLES = (("x", "m", "input"), ("x_seen", "m", "output"), ("t_seen", "s", "output", -1.0),
                 ("get_calls", None, "output"), ("set_calls", None, "output"))

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._get = 0
        self._set = 0
        self.steps = 0
        self.register_variable(Integer("steps", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete))

    def get_real(self, vrs):
        self._get += 1
        return super().get_real(vrs)

    def set_real(self, vrs, values):
        self._set += 1
        return super().set_real(vrs, values)

    def do_step(self, current_time, step_size):
        self.t_seen = current_time
        self.x_seen = self.x
        self.get_calls = float(self._get)
        self.set_calls = float(self._set)
        self._get = 0
        self._set = 0
        self.steps += 1
        return True
''',
    "avis_toy_failing": _UNIT_ADAPTER + '''


class Failing(Toy):
    description = "raises in do_step from fail_time on"

    VARIABLES = (("fail_time", "s", "parameter", 0.5), ("y", "m", "output"))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_time - 1e-12:
            raise RuntimeError("toy failure")
        self.y = current_time + step_size
        return True
''',
}


# Controllers that follow docs/controller-contract.md (acc1..acc8 in, v_A1..v_A8 out) until
# the communication point reaches fail_time [s], then crash the process, exit it or hang.
# Before that, every output after a step is the time at the end of the step.
_FAILURES = {
    "segfault": "import ctypes\n            ctypes.string_at(0)  # reads address 0: SIGSEGV",
    "exit": "import os\n            os._exit(0)  # ends the host process, status 0",
    "hang": "import time\n            while True:\n                time.sleep(0.05)",
}

_CRASHING_CONTROLLER = _UNIT_ADAPTER + '''


class {cls}(Toy):
    description = "a contract-conforming controller whose do_step will {kind} from fail_time on"

    VARIABLES = (("fail_time", "s", "parameter", 0.005),) + tuple(
        v for i in range(1, 9) for v in ((f"acc{{i}}", "m/s2", "input"), (f"v_A{{i}}", "V", "output")))

    def do_step(self, current_time, step_size):
        if current_time >= self.fail_time - 1e-12:
            {failure}
        for i in range(1, 9):
            setattr(self, f"v_A{{i}}", current_time + step_size)
        return True
'''

#: kinds of :func:`build_crashing_controller`
FAILURE_KINDS = tuple(_FAILURES)


def _build(name: str, source: str, directory: Path) -> Path:
    """The pythonfmu FMU ``directory/<name>.fmu`` of the script ``source``."""
    from pythonfmu import FmuBuilder

    directory = Path(directory)
    source_dir = directory / "src"
    source_dir.mkdir(parents=True, exist_ok=True)
    script = source_dir / f"{name}.py"
    script.write_text(source)
    return Path(FmuBuilder.build_FMU(script, dest=directory / f"{name}.fmu"))


def build_crashing_controller(kind: str, directory: Path, *, foreign: bool = True) -> Path:
    """A controller FMU ``avis_toy_<kind>.fmu`` (kind: ``segfault``, ``exit``, ``hang``)
    that conforms to the contract until its ``doStep`` at ``t >= fail_time`` (parameter,
    default 0.005 s) crashes the process with SIGSEGV, calls ``os._exit(0)`` or never
    returns. It carries pythonfmu's generationTool (a foreign FMU) unless ``foreign=False``."""
    fmu = _build(f"avis_toy_{kind}", textwrap.dedent(_CRASHING_CONTROLLER).format(
        cls=kind.capitalize() + "Controller", kind=kind, failure=_FAILURES[kind]), directory)
    # A well-formed FMU (units, InitialUnknowns: fmpy validates it), so the checker reaches the run.
    units = {"fail_time": "s", **{f"acc{i}": "m/s2" for i in range(1, 9)},
             **{f"v_A{i}": "V" for i in range(1, 9)}}
    finalize_model_description(fmu, units, output_dependencies={f"v_A{i}": () for i in range(1, 9)})
    set_generation_tool(fmu, "PythonFMU 0.7.0" if foreign else f"{GENERATION_TOOL} test toy (PythonFMU)")
    return fmu


def build_toy(name: str, directory: Path, *, foreign: bool = False) -> Path:
    """Build the toy FMU ``name`` (a key of :data:`TOY_SOURCES`) into ``directory``.

    The toys are the project's own test FMUs, so they carry avis's generationTool and the
    master runs them in its process; ``foreign=True`` keeps pythonfmu's generationTool, as
    another team's FMU would have, so that the master runs it in a worker process."""
    fmu = _build(name, textwrap.dedent(TOY_SOURCES[name]), directory)
    if not foreign:
        set_generation_tool(fmu, f"{GENERATION_TOOL} test toy (PythonFMU)")
    return fmu


def set_generation_tool(fmu: Path, tool: str) -> Path:
    """Rewrite the generationTool attribute of ``fmu``'s modelDescription.xml in place."""
    with zipfile.ZipFile(fmu) as zf:
        members = [(info, zf.read(info)) for info in zf.infolist()]
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as zf:
        for info, data in members:
            if info.filename == "modelDescription.xml":
                data = re.sub(rb'generationTool="[^"]*"', f'generationTool="{tool}"'.encode(), data,
                              count=1)
            zf.writestr(info, data)
    return fmu


def build_all_toys(directory: Path) -> dict[str, Path]:
    """Build every toy into ``directory``; returns {toy name: FMU path}."""
    return {name: build_toy(name, directory) for name in TOY_SOURCES}


def probe_loop(toys: dict[str, Path]) -> System:
    """Low-pass plant (y0 = 1) -> probe -> gain controller -> plant: the probe counts the
    calls it gets and echoes the plant's output to the controller."""
    return System(
        [Component("plant", toys["avis_toy_lowpass"], {"y0": 1.0}),
         Component("probe", toys["avis_toy_probe"]),
         Component("controller", toys["avis_toy_gain"])],
        [Connection("plant.y", "probe.x"), Connection("probe.x_seen", "controller.y"),
         Connection("controller.u", "plant.u")],
        keep_start=["controller.r"])
