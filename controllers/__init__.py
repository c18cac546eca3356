"""Controllers for the isolation table: designs, analytic closed loops and controller FMUs.

:mod:`.design` (python-control) makes the passive, decentralized SISO and MIMO
designs and their stability reports; :mod:`.sampled_loop` is the exact discrete
closed loop of a co-simulation; :mod:`.build` turns a design, a python-control
system or an A, B, C, D file into a controller FMU; :mod:`.contract` checks a
foreign controller FMU against docs/controller-contract.md; :mod:`.systems` lets every
loop function take python-control plants and controllers. :mod:`.laws` and
:mod:`.controller_slave` are embedded in the FMUs.
"""

from .build import (ControllerBuildError, ControllerDimensionError, ControllerFileError,
                    build_controller_fmu)
from .contract import (CONTROLLER_INPUTS, CONTROLLER_OUTPUTS, Problem, check_controller_fmu,
                       error_count)
from .design import (DesignError, LoopMargins, MimoDesign, PassiveDesign, SisoDesign,
                     StabilityReport, closed_loop_continuous, closed_loop_transmissibility,
                     loop_check, loop_margins, mimo_design, passive_design, siso_design,
                     stability_report)
from .sampled_loop import closed_loop_discrete, sampled_transmissibility
from .systems import (LoopPlant, load_state_space, loop_plant, save_plant_state_space,
                      save_state_space, zoh_to_continuous)

__all__ = ["ControllerBuildError", "ControllerDimensionError", "ControllerFileError",
           "build_controller_fmu", "CONTROLLER_INPUTS", "CONTROLLER_OUTPUTS", "Problem",
           "check_controller_fmu", "error_count", "DesignError", "LoopMargins", "MimoDesign",
           "PassiveDesign", "SisoDesign", "StabilityReport", "closed_loop_continuous",
           "closed_loop_transmissibility", "loop_margins", "mimo_design", "passive_design",
           "siso_design", "stability_report", "loop_check", "closed_loop_discrete",
           "sampled_transmissibility", "LoopPlant", "loop_plant", "load_state_space",
           "save_state_space", "save_plant_state_space", "zoh_to_continuous"]
