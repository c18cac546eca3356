"""Co-simulation: the master, systems and SSP files, results, base-motion disturbances.

The master co-simulates FMI 2.0 and 3.0 co-simulation FMUs loaded with fmpy, foreign ones in
worker processes, and steps the FMUs of its own process in C (:mod:`.fast_loop`) when it can
(docs/master.md);
:mod:`.disturbances` generates six-coordinate base motion (docs/disturbances.md);
:mod:`.transmissibility` measures Z2/Z1 by co-simulation as the paper did;
:mod:`.floor_source` puts the floor inside a system (and its .ssp) as a source FMU; :mod:`.cosim`
runs a system under a floor disturbance and summarises it (``avis cosim``).
"""

from .master import (CosimulationError, DivergenceError, DivergenceRule, FmuCrashError,
                     FmuStatusError, FmuTimeoutError, Master, run)
from .floor_source import floor_source_system
from .results import RunResult, load_run
from .ssp import SspExperiment, read_ssp, write_ssp
from .system import (Component, Connection, ExternalInput, Problem, System, SystemCheckError)

__all__ = ["CosimulationError", "DivergenceError", "DivergenceRule", "FmuCrashError",
           "FmuStatusError", "FmuTimeoutError", "Master",
           "run", "floor_source_system", "RunResult", "load_run", "SspExperiment", "read_ssp", "write_ssp", "Component", "Connection",
           "ExternalInput", "Problem", "System", "SystemCheckError"]
