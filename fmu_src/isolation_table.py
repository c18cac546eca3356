"""The plant FMU: a pythonfmu co-simulation slave over the avis physics core.

The slave is only an adapter. Every number comes from the physics core
(``avis.physics``), of which the build embeds a private copy in the FMU's
resources (``avis_physics_<hash>``); the build rewrites ``PHYSICS_PACKAGE`` below to
that name, so a built FMU never imports an installed avis.

The step semantics (the contract of docs/interfaces.md), the effects' time-domain
model (linear effects in the state space, the time delay as a delay line, friction with
its sub-steps) and the outputs are those of :class:`avis.physics.PlantStepper` over
:meth:`avis.physics.TableModel.realisation`; this module only maps FMI calls onto them.
Each effect parameter is an FMU parameter named ``<effect>_<param>`` (a repeated effect
id is numbered: ``misalignment2_tilt_a``); options (strings such as a misalignment's
target) are fixed by the table.

Bad values
----------
pythonfmu 0.7 maps a Python exception to ``fmi2Fatal`` and logs the exception text;
it has no way to return ``fmi2Error`` from Python (``do_step`` returning False gives
``fmi2Discard``). A NaN or infinite input or parameter is therefore rejected in
``fmi2SetReal`` with ``fmi2Fatal`` and a message naming the variable, and a
non-physical parameter (``ks = -1``, ``m = 0``) in ``fmi2ExitInitializationMode``.
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path

import numpy as np
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

__all__ = ["IsolationTable", "PlantVariable", "plant_variables", "TABLE_RESOURCE",
           "PHYSICS_PACKAGE"]

PHYSICS_PACKAGE = "avis.physics"  # rewritten by avis.build_scripts.build_plant
TABLE_RESOURCE = "table.toml"

physics = importlib.import_module(PHYSICS_PACKAGE)
errors = importlib.import_module(PHYSICS_PACKAGE + ".errors")

plant_interface = importlib.import_module(PHYSICS_PACKAGE + ".plant_interface")
PlantVariable = plant_interface.PlantVariable
plant_variables = plant_interface.plant_variables


class IsolationTable(Fmi2Slave):

    author = "avis"
    description = ("Six-degree-of-freedom active vibration isolation table (rigid upper "
                   "plate on four springs, eight electrodynamic actuators); exact "
                   "discretisation of the linear model over each communication step")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        table_file = Path(self.resources) / TABLE_RESOURCE if self.resources else None
        if table_file is not None and table_file.is_file():
            self._base_table = physics.load_table(table_file)
        else:  # a slave instantiated from the source tree, outside an FMU
            self._base_table = physics.reference_table()
        self._plant = plant_interface.PlantInterface(self._base_table)
        self.variables = self._plant.variables
        kinds = [v.causality for v in self.variables]
        self._n_in = kinds.count("input")
        self._n_out = kinds.count("output")
        self._names = [v.name for v in self.variables]
        # One flat array holds every value, indexed by value reference:
        # [inputs | outputs | parameters]. get_real is a single fancy index.
        self._values = np.zeros(len(self.variables))
        self._inputs = self._values[:self._n_in]
        self._outputs = self._values[self._n_in:self._n_in + self._n_out]
        self._parameters = self._values[self._n_in + self._n_out:]
        self._parameter_names = self._names[self._n_in + self._n_out:]
        self._parameters[:] = [self._plant.start[n] for n in self._parameter_names]
        self._is_parameter = [k == "parameter" for k in kinds]
        self._settable_running = frozenset(i for i, k in enumerate(kinds) if k == "input")
        self._settable_initialising = frozenset(i for i, k in enumerate(kinds)
                                                if k in ("input", "parameter"))
        self._model_parameters: np.ndarray | None = None
        self._initialising = True  # parameters may be set until initialisation ends
        self._outputs_stale = True
        self._build_model()
        self._refresh_initial_outputs()

        for vr, v in enumerate(self.variables):
            self.register_variable(Real(
                v.name,
                causality=getattr(Fmi2Causality, v.causality),
                variability=(Fmi2Variability.fixed if v.causality == "parameter"
                             else Fmi2Variability.continuous),
                description=v.description,
                getter=(lambda i=vr: float(self._values[i])),
                setter=(lambda value, i=vr: self.set_real([i], [value]))))

    # -- model -----------------------------------------------------------------------------
    def _build_model(self) -> None:
        """The stepper for the parameters as set; ParameterError names the bad ones."""
        values = dict(zip(self._parameter_names, map(float, self._parameters)))
        self._stepper = physics.PlantStepper(self._plant.realisation(values))
        self._model_parameters = self._parameters.copy()

    def _refresh_initial_outputs(self) -> None:
        """Outputs at initialisation: zero state, start inputs."""
        self._outputs[:] = self._stepper.initial_outputs(self._inputs)
        self._outputs_stale = False

    # -- FMI -------------------------------------------------------------------------------
    def enter_initialization_mode(self):
        self._initialising = True

    def exit_initialization_mode(self):
        try:
            self._build_model()
        except errors.TableError as exc:
            raise ValueError(f"{self.instance_name}: invalid parameters: "
                             + "; ".join(m for _, m in exc.problems)) from None
        self._refresh_initial_outputs()
        self._initialising = False

    def do_step(self, current_time: float, step_size: float) -> bool:
        self._outputs[:] = self._stepper.step(float(current_time), float(step_size), self._inputs)
        return True

    def get_real(self, vrs: list[int]) -> list[float]:
        if self._initialising and self._outputs_stale:
            self._refresh_in_initialization()
        return self._values[vrs].tolist()

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        # A plain loop beats numpy for the 1-20 values a master sets per call.
        settable = self._settable_initialising if self._initialising else self._settable_running
        if not (settable.issuperset(vrs) and all(map(math.isfinite, values))):
            raise ValueError(self._rejection(vrs, values, settable))
        store = self._values
        for vr, value in zip(vrs, values):
            store[vr] = value
        if self._initialising:
            self._outputs_stale = True

    def _rejection(self, vrs, values, settable) -> str:
        problems = []
        for vr, value in zip(vrs, values):
            if not 0 <= vr < len(self._names):
                problems.append(f"no variable has value reference {vr}")
            elif vr not in settable:
                why = ("is a parameter (variability fixed) and cannot change after "
                       "initialisation" if self._is_parameter[vr] else "is an output and cannot be set")
                problems.append(f"{self._names[vr]} {why}")
            elif not math.isfinite(value):
                problems.append(f"{self._names[vr]} = {value!r} is not a finite number")
        return f"{self.instance_name}: fmi2SetReal rejected: " + "; ".join(problems)

    def _refresh_in_initialization(self) -> None:
        """Outputs read in initialisation mode follow the start values set so far;
        invalid parameters are reported by exit_initialization_mode, not here."""
        if self._model_parameters is None or not np.array_equal(self._model_parameters,
                                                                self._parameters):
            try:
                self._build_model()
            except errors.TableError:
                return
        self._refresh_initial_outputs()
