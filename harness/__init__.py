"""Co-simulation: the master, systems and SSP files, results, base-motion disturbances.

The master co-simulates FMI 2.0 and 3.0 co-simulation FMUs loaded with fmpy, foreign ones in
worker processes, and steps the FMUs of its own process in C (:mod:`.fast_loop`) when it can
(docs/master.md);
:mod:`.disturbances` generates six-coordinate base motion (docs/disturbances.md);
:mod:`.transmissibility` measures Z2/Z1 by co-simulation as the paper did;
:mod:`.floor_source` puts the floor inside a system (and its .ssp) as a source FMU; :mod:`.cosim`
runs a system under a floor disturbance and summarises it (``avis cosim``).
"""

from __future__ import annotations

import importlib

#: what the package exports, by the module that defines it. They are imported on first use
#: (PEP 562), so that importing one light module of the package (``avis.harness.measure_options``
#: for ``avis measure --help``) does not load the master and its dependencies.
_EXPORTS = {
    "master": ("CosimulationError", "DivergenceError", "DivergenceRule", "FmuCrashError",
               "FmuStatusError", "FmuTimeoutError", "Master", "run"),
    "floor_source": ("floor_source_system",),
    "results": ("RunResult", "load_run"),
    "ssp": ("SspExperiment", "read_ssp", "write_ssp"),
    "system": ("Component", "Connection", "ExternalInput", "Problem", "System",
               "SystemCheckError"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = [name for names in _EXPORTS.values() for name in names]


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
