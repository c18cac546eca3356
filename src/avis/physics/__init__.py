"""The physics core of avis: table descriptions, the model and its step (pure numpy/scipy).

Nothing here knows about FMI. The plant FMU embeds a copy of this package, so it
must import only numpy, scipy and the standard library, with relative imports.

* :mod:`.table`: the table description (data, validated);
* :mod:`.rigid_body`: the paper's Eq. 3 matrices;
* :mod:`.effects`: the catalog of physical effects the rigid-body model leaves out;
* :mod:`.model`: :class:`TableModel`, the one model class (with or without effects):
  frequency responses, modes, the time-domain descriptor;
* :mod:`.descriptor`, :mod:`.stepper`: the time-domain model and the communication
  step every FMU backend performs;
* :mod:`.errors`: every exception avis raises on purpose.
"""

from .descriptor import Descriptor, Realisation
from .discretization import StepMatrices, held_input_step, ramp_hold_step
from .errors import AvisError, EffectError, InputError, ModelError, RunError, TableError
from .model import TableModel
from .responses import QUANTITY_UNITS, Modes, Response, base_pattern, direction_vector
from .rigid_body import (COORDINATES, COORDINATE_UNITS, actuator_matrix, damping_matrix,
                         mass_matrix, point_jacobian, stiffness_matrix)
from .stepper import PlantStepper, StepperState
from .table import (PARAMETER_UNITS, Accelerometer, Actuator, Inertia, MeasurementPoint,
                    Suspension, TableDescription, load_table, reference_table,
                    save_table, table_from_dict, table_to_toml)

__all__ = [
    "Descriptor", "Realisation", "StepMatrices", "held_input_step", "ramp_hold_step",
    "AvisError", "EffectError", "InputError", "ModelError", "RunError", "TableError",
    "TableModel", "QUANTITY_UNITS", "Modes", "Response", "base_pattern", "direction_vector",
    "COORDINATES", "COORDINATE_UNITS", "actuator_matrix", "damping_matrix", "mass_matrix",
    "point_jacobian", "stiffness_matrix", "PlantStepper", "StepperState",
    "PARAMETER_UNITS", "Accelerometer", "Actuator", "Inertia", "MeasurementPoint",
    "Suspension", "TableDescription", "load_table", "reference_table",
    "save_table", "table_from_dict", "table_to_toml",
]
