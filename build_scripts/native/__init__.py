"""The native FMU generator: C generated from the physics core, one generic C runtime.

:func:`build_native_fmu` turns a :class:`NativeModelSpec` (variables and a descriptor
function; :func:`plant_spec` for the plant, ``avis.controllers.build`` for controllers)
into an FMI 2.0 or 3.0 co-simulation FMU whose binary needs only the C library: the
runtime in fmu_src/native does what ``Descriptor.to_state_space`` and
``avis.physics.PlantStepper`` do, the generated model data holds the descriptor as an
affine function of the settable parameters (verified by :func:`affine_model`).
"""

from .affine import TOLERANCE, AffineModel, affine_model
from .fmu import STRUCTURAL_NOTE, NativeBuild, build_native_fmu, fmu_platforms, runtime_dir
from .plant import plant_spec
from .spec import NativeModelSpec, NativeVariable, PositiveDefiniteCheck

__all__ = ["TOLERANCE", "AffineModel", "affine_model", "STRUCTURAL_NOTE", "NativeBuild",
           "build_native_fmu", "fmu_platforms", "runtime_dir", "plant_spec",
           "NativeModelSpec", "NativeVariable", "PositiveDefiniteCheck"]
