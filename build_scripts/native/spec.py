"""What a native FMU carries, whatever it models: its variables and its descriptor.

A :class:`NativeModelSpec` is the whole input of the native generator. The plant
(:mod:`.plant`) and the controllers (``avis.controllers.build``) each make one; the
generator never knows which it builds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from avis.physics.descriptor import Descriptor

__all__ = ["NativeVariable", "PositiveDefiniteCheck", "NativeModelSpec", "RULES"]

#: the values a parameter accepts (checked in C at the end of initialisation)
RULES = ("finite", "positive", "non-negative")


@dataclass(frozen=True)
class NativeVariable:
    """One Real variable.

    ``causality`` is input, output or parameter. For a parameter: ``rule`` (see RULES);
    ``bounds`` the accepted range (``None``: any value the rule accepts) and
    ``off_value`` a value accepted outside it (an effect's "off"); ``sample`` the range the
    generator draws from to verify that the model is affine in the parameter (``None``:
    around the start value).
    """

    name: str
    causality: str
    unit: str | None
    description: str
    start: float = 0.0
    rule: str = "finite"
    bounds: tuple[float, float] | None = None
    off_value: float | None = None
    sample: tuple[float, float] | None = None

    def __post_init__(self):
        if self.causality not in ("input", "output", "parameter"):
            raise ValueError(f"{self.name}: causality {self.causality!r}")
        if self.rule not in RULES:
            raise ValueError(f"{self.name}: rule {self.rule!r} (known: {', '.join(RULES)})")

    def sample_range(self) -> tuple[float, float]:
        """Where the affinity check draws values of this parameter."""
        if self.sample is not None:
            return self.sample
        if self.bounds is not None and all(np.isfinite(self.bounds)):
            return self.bounds
        p0 = float(self.start)
        if p0 == 0.0:
            return (0.0, 1.0) if self.rule != "finite" else (-1.0, 1.0)
        return (0.5 * p0, 1.5 * p0) if p0 > 0 else (1.5 * p0, 0.5 * p0)


@dataclass(frozen=True)
class PositiveDefiniteCheck:
    """A symmetric matrix of the parameters that must be positive definite
    (``lambda_min > 1e-9 max(lambda_max, 1)``), with the message when it is not."""

    message: str
    matrix: Callable[[Mapping[str, float]], np.ndarray]


@dataclass(frozen=True)
class NativeModelSpec:
    """Everything the native generator needs.

    ``variables`` in value-reference order: every input (in the descriptor's input
    order), every output (its output order), every parameter. ``descriptor(values)`` is
    the model for parameter values by name (the others at their start); it raises an
    :class:`avis.errors.InputError` for values that do not make a model.
    """

    model_identifier: str
    description: str
    variables: tuple[NativeVariable, ...]
    descriptor: Callable[[Mapping[str, float]], Descriptor]
    checks: tuple[PositiveDefiniteCheck, ...] = ()
    step_size: float = 1e-3
    stop_time: float = 10.0
    kind: str = "model"
    notes: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        order = {"input": 0, "output": 1, "parameter": 2}
        ranks = [order[v.causality] for v in self.variables]
        if ranks != sorted(ranks):
            raise ValueError(f"{self.model_identifier}: variables must come as inputs, outputs, "
                             "parameters (value-reference order)")
        names = [v.name for v in self.variables]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.model_identifier}: duplicate variable names")

    def of(self, causality: str) -> list[NativeVariable]:
        return [v for v in self.variables if v.causality == causality]

    @property
    def parameters(self) -> list[NativeVariable]:
        return self.of("parameter")
