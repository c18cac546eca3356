"""The effect catalog: composable extensions of the rigid-body table model.

Each effect is a physical mechanism the seed paper's model leaves out (its section
2.2 names the actuator's reaction mass and the friction at the contacts, section 3.2
ground motion and the accelerometer's low-frequency response). An effect has an
``id``, an ``explanation``, parameters with units, bounds and off values, and changes
an :class:`ExtendedSystem`; :class:`avis.physics.TableModel` turns the result into
frequency responses (for fitting) and a time-domain model (for the plant FMU).

>>> from avis.physics import TableModel, reference_table
>>> model = TableModel(reference_table()).with_effect("reaction_mass", m_a=0.3, k_a=2000.0)
>>> model.system.coordinates[6:8]
('reaction_A1', 'reaction_A2')

See docs/effects.md for the catalog and how to write an effect of your own.
"""

from .base import (ClaimQuantity, Effect, EffectError, OptionSpec, ParameterSpec, Stage,
                   available_effects, get_effect, load_effect, register_effect, resolve_effect)
from .system import (ExtendedSystem, FlexibleShape, FrictionContact, OutputFilter,
                     SensorRotation, nominal_system)
from . import signal_path, geometry, structure, damping, base_compliance  # noqa: F401  (register)
from .base_compliance import BaseCompliance
from .damping import BackEmf, Friction, MountDamping, mount_parameter_names, spring_damping_matrix
from .geometry import CmOffset, Misalignment, shifted_table, tilt_rotation
from .entries import (EffectEntry, effect_parameter_names, effects_to_table, parse_effects,
                      table_effects)
from .signal_path import (ActuatorLag, SensorHighpass, TimeDelay,
                          first_order_highpass_realisation, highpass_realisation)
from .structure import PlateMode, ReactionMass, plate_shape, twist_shape, twist_values

__all__ = [
    "ClaimQuantity", "Effect", "EffectError", "OptionSpec", "ParameterSpec", "Stage",
    "available_effects", "get_effect", "load_effect", "register_effect", "resolve_effect",
    "ExtendedSystem", "FlexibleShape", "FrictionContact", "OutputFilter", "SensorRotation",
    "nominal_system",
    "EffectEntry", "effect_parameter_names", "effects_to_table", "parse_effects", "table_effects",
    "BaseCompliance", "BackEmf", "Friction", "MountDamping", "spring_damping_matrix",
    "mount_parameter_names",
    "CmOffset", "Misalignment", "shifted_table", "tilt_rotation",
    "ActuatorLag", "SensorHighpass", "TimeDelay", "highpass_realisation",
    "first_order_highpass_realisation",
    "PlateMode", "ReactionMass", "plate_shape", "twist_shape", "twist_values",
]
