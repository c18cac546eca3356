"""The Effect interface, parameter specifications, the registry and loading by path.

An effect is a physical mechanism the rigid-body model of the seed paper leaves out.
It is a class with metadata (``id``, ``explanation``, parameters with units, bounds
and off values) and one method, :meth:`Effect.apply`, that changes an
:class:`~.system.ExtendedSystem` (new coordinates, changed matrices, a frequency-domain
factor, an output filter or a nonlinear contact). Effects are stateless: the same
instance serves every model.

Effects are applied in order of their ``stage`` (table geometry first, then
structure, damping, contacts, the base, the drive path and the sensors), and in the
user's order within one stage. The canonical order is what makes a combination well
defined: ``reaction_mass`` after ``plate_mode`` couples the reaction mass to the
plate's mode, ``base_compliance`` after every other mechanical effect collects all
the forces that push the lower plate.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Mapping

from ..errors import EffectError

if TYPE_CHECKING:  # pragma: no cover
    from ..table import TableDescription
    from .system import ExtendedSystem

__all__ = ["EffectError", "ParameterSpec", "OptionSpec", "ClaimQuantity", "Effect", "Stage",
           "register_effect",
           "get_effect", "available_effects", "load_effect", "resolve_effect"]


class Stage:
    """Order in which effects are applied (lower first)."""

    TABLE = 0        # geometry of the table description (cm_offset, misalignment)
    FLEXIBLE = 10    # coordinates of the upper plate itself (plate_mode)
    STRUCTURE = 20   # bodies attached to the plate (reaction_mass)
    DAMPING = 30     # matrices between existing bodies (mount_damping, back_emf)
    CONTACT = 40     # nonlinear contacts (friction)
    BASE = 50        # the lower plate as a body (base_compliance)
    DRIVE = 60       # voltage -> force path (actuator_lag)
    SIGNAL = 70      # delays and sensor filters (time_delay, sensor_highpass)


@dataclass(frozen=True)
class ClaimQuantity:
    """A quantity derived from an effect's parameters whose ``off`` value means the
    effect is absent: one claim group (``Effect.claim_groups``) judged by how many
    standard errors ``value(parameters)`` lies from ``off`` (its variance from the fit's
    covariance, to first order). For effects whose parameters the data fix only in a
    combination: an inertial reaction mass of 0.1 kg at 1.8 Hz is seen as its
    resonance, s^2 / (s^2 + 2 zeta w s + w^2) on the force, while its mass and its
    spring may each be anything in a ratio."""

    name: str
    unit: str
    parameters: tuple[str, ...]
    value: Callable[[Mapping[str, float]], float]
    off: float = 0.0


@dataclass(frozen=True)
class ParameterSpec:
    """One numeric parameter of an effect.

    ``default`` is the value that turns the effect off (or a neutral shape value such
    as a damping ratio); ``bounds`` (lower, upper) is the physically sensible range a
    fit may explore, ``typical`` a realistic magnitude to start a fit from. A value
    must lie within ``bounds`` or equal ``default``. ``fitted`` is False for numerical
    settings (a smoothing scale) that a fit should leave alone. ``floor`` is True when
    the lower bound is a physical floor and not the way to off: an off value below the
    bounds that the effect does not tend to as the parameter falls (a reaction mass of
    a few grams on its spring still takes the actuator's force; a fit that ends there
    is standing in for something else). Otherwise a fit that ends on the bound nearest
    an off value outside the bounds is taken as tending to off (a lag of 10 us).
    ``dissipative`` is True for a damping (a modal damping ratio, a dashpot): fitted
    alone, the effect may raise it to stand in for another dissipation of the table
    (see ``Effect.adds_damping``).
    """
    name: str
    unit: str
    default: float
    bounds: tuple[float, float]
    description: str
    typical: float | None = None
    fitted: bool = True
    floor: bool = False
    dissipative: bool = False

    @property
    def start_value(self) -> float:
        """Where a fit starts without a better guess: ``typical``, else the default when it
        lies within the bounds and is not zero, else the middle of the bounds (geometric
        for a positive range)."""
        if self.typical is not None:
            return float(self.typical)
        lo, hi = self.bounds
        if lo <= self.default <= hi and self.default:
            return float(self.default)
        return math.sqrt(max(lo, 1e-12) * hi) if lo > 0 else 0.5 * (lo + hi)

    def check(self, value: Any, where: str) -> list[tuple[str, str]]:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return [(where, f"must be a number ({self.unit}), got {value!r}")]
        value = float(value)
        if not math.isfinite(value):
            return [(where, f"must be finite, got {value!r}")]
        lo, hi = self.bounds
        if value != self.default and not (lo <= value <= hi):
            return [(where, f"{value!r} {self.unit} is outside the bounds [{lo:g}, {hi:g}] "
                            f"(or {self.default:g} for off)")]
        return []


@dataclass(frozen=True)
class OptionSpec:
    """A non-numeric setting of an effect (never fitted), e.g. which actuator is tilted."""
    name: str
    default: str
    description: str
    choices: tuple[str, ...] | None = None  # None: checked by the effect against the table


class Effect:
    """Base class of every effect. Subclasses set the class attributes and :meth:`apply`.

    Attributes
    ----------
    id : str
        Registry name, also the ``id`` of an ``[[effect]]`` entry of a table file.
    title : str
        One line.
    explanation : str
        The physics in a few sentences (what the mechanism is, what it looks like in a
        frequency response); the class docstring unless set.
    stage : int
        A :class:`Stage` value: when the effect is applied relative to others.
    parameters : tuple of ParameterSpec
    options : tuple of OptionSpec
    amplitude_dependent : bool
        True when the frequency response depends on the drive level (friction).
    adds_damping : bool
        True when the effect is itself a dissipation (dashpots, a coil's back-EMF,
        friction): beside it, another effect's ``dissipative`` parameters may have
        absorbed its damping when fitted alone.
    time_domain : str
        How the plant FMU realises the effect.
    """
    id: ClassVar[str] = ""
    title: ClassVar[str] = ""
    explanation: ClassVar[str] = ""
    stage: ClassVar[int] = Stage.DAMPING
    parameters: ClassVar[tuple[ParameterSpec, ...]] = ()
    options: ClassVar[tuple[OptionSpec, ...]] = ()
    amplitude_dependent: ClassVar[bool] = False
    adds_damping: ClassVar[bool] = False
    time_domain: ClassVar[str] = "linear: through the extended state-space matrices"

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "explanation" not in cls.__dict__:  # the class docstring is the physics
            cls.explanation = cls.__doc__ or ""

    # -- values ----------------------------------------------------------------------------
    def parameter(self, name: str) -> ParameterSpec:
        spec = next((p for p in self.parameters if p.name == name), None)
        if spec is None:
            raise KeyError(f"{self.id} has no parameter {name!r} "
                           f"(known: {', '.join(p.name for p in self.parameters)})")
        return spec

    def defaults(self) -> dict[str, Any]:
        return {**{o.name: o.default for o in self.options},
                **{p.name: p.default for p in self.parameters}}

    def resolve(self, values: Mapping[str, Any] | None = None,
                source: str | None = None) -> dict[str, Any]:
        """Every parameter and option with defaults filled in, checked; raises
        :class:`EffectError` listing every problem."""
        values = dict(values or {})
        where = source or self.id
        problems: list[tuple[str, str]] = []
        known = {p.name for p in self.parameters} | {o.name for o in self.options}
        for k in values:
            if k not in known:
                problems.append((f"{where}.{k}", f"unknown parameter (known: "
                                 f"{', '.join(sorted(known)) or 'none'})"))
        out = self.defaults()
        for p in self.parameters:
            if p.name in values:
                errors = p.check(values[p.name], f"{where}.{p.name}")
                problems += errors
                if not errors:
                    out[p.name] = float(values[p.name])
        for o in self.options:
            if o.name in values:
                v = values[o.name]
                if not isinstance(v, str):
                    problems.append((f"{where}.{o.name}", f"must be a string, got {v!r}"))
                elif o.choices is not None and v not in o.choices:
                    problems.append((f"{where}.{o.name}", f"{v!r} is not one of "
                                     f"{', '.join(o.choices)}"))
                else:
                    out[o.name] = v
        if problems:
            raise EffectError(problems, source=where)
        return out

    #: Groups of parameters whose values say the effect is there at all (e.g. a centre
    #: of mass offset's dx, dy, dz): a diagnosis claims the effect only when each group
    #: is, jointly, at least three standard errors away from its off values
    #: (``ParameterSpec.default``). A group may instead be one :class:`ClaimQuantity`, a
    #: quantity derived from several parameters, where the data fix that quantity and
    #: not the parameters apart (a reaction mass's own resonance frequency). Empty:
    #: every fitted parameter is one group.
    claim_groups: ClassVar[tuple[tuple[str, ...] | "ClaimQuantity", ...]] = ()

    def fitted_parameters(self, options: Mapping[str, Any] | None = None) -> tuple[ParameterSpec, ...]:
        """The parameters a fit varies for these options (default: every ``fitted``
        one). An effect whose options make a parameter unused leaves it out (a
        first-order high-pass has no damping ratio)."""
        return tuple(p for p in self.parameters if p.fitted)

    def claim_parameter_groups(self, options: Mapping[str, Any] | None = None
                               ) -> tuple[tuple[str, ...] | "ClaimQuantity", ...]:
        """:attr:`claim_groups` restricted to the parameters fitted with ``options`` (a
        :class:`ClaimQuantity` is kept while any of its parameters is fitted)."""
        fitted = {p.name for p in self.fitted_parameters(options)}
        groups = self.claim_groups or (tuple(sorted(fitted)),)
        out: list = []
        for grp in groups:
            if isinstance(grp, ClaimQuantity):
                if fitted & set(grp.parameters):
                    out.append(grp)
            elif kept := tuple(n for n in grp if n in fitted):
                out.append(kept)
        return tuple(out)

    def implausible(self, values: Mapping[str, Any], table: "TableDescription") -> list[str]:
        """Reasons why fitted ``values`` are not a physical instance of the effect (beyond
        the bounds), in words; empty when they are plausible. A diagnosis does not claim
        an effect with reasons here."""
        return []

    def is_off(self, values: Mapping[str, Any]) -> bool:
        """True when the values leave the model unchanged (then :meth:`apply` is skipped).
        Default: every fitted parameter equals its off value."""
        return all(float(values[p.name]) == p.default for p in self.parameters if p.fitted)

    def check_table(self, table: "TableDescription", values: Mapping[str, Any]) -> list[tuple[str, str]]:
        """Problems of the values against a table (e.g. an unknown actuator name)."""
        return []

    # -- the model change ------------------------------------------------------------------
    def apply(self, system: "ExtendedSystem", table: "TableDescription",
              values: Mapping[str, Any]) -> "ExtendedSystem":
        """The system with this effect added. ``table`` is the table the system was
        built from (after table-stage effects); ``values`` are resolved."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<effect {self.id}>"


# --------------------------------------------------------------------------- registry
_REGISTRY: dict[str, type[Effect]] = {}


def register_effect(cls: type[Effect]) -> type[Effect]:
    """Class decorator: add an effect class to the registry under its ``id``."""
    if not cls.id or not cls.id.isidentifier():
        raise EffectError([(cls.__name__, f"effect id must be an identifier, got {cls.id!r}")])
    existing = _REGISTRY.get(cls.id)
    if existing is not None and existing.__qualname__ != cls.__qualname__:
        raise EffectError([(cls.id, f"already registered by {existing.__qualname__}")])
    _REGISTRY[cls.id] = cls
    return cls


def available_effects() -> dict[str, Effect]:
    """The registered effects by id (one instance each), in registration order."""
    return {k: cls() for k, cls in _REGISTRY.items()}


def get_effect(effect_id: str) -> Effect:
    cls = _REGISTRY.get(effect_id)
    if cls is None:
        raise EffectError([("id", f"unknown effect {effect_id!r} (known: "
                            f"{', '.join(_REGISTRY)}); a user effect is loaded with "
                            "load_effect('path/to/file.py:ClassName')")])
    return cls()


def resolve_effect(effect: "str | Effect | type[Effect]") -> Effect:
    """An Effect instance from an id, a ``path.py:ClassName`` spec, a class or an instance."""
    if isinstance(effect, Effect):
        return effect
    if isinstance(effect, type) and issubclass(effect, Effect):
        return effect()
    if isinstance(effect, str):
        if ":" in effect and effect.split(":", 1)[0].endswith(".py"):
            return load_effect(effect)
        return get_effect(effect)
    raise EffectError([("effect", f"expected an effect id, spec or Effect, got {effect!r}")])


def load_effect(spec: str, register: bool = False) -> Effect:
    """Load a user's effect class from ``path/to/file.py:ClassName``.

    The file is imported as a module of its own (named after its path, so two files
    with the same name do not clash) and must define ``ClassName``, a subclass of
    :class:`Effect` with an ``id``. With ``register=True`` the class is also added to
    the registry, so tables naming its ``id`` resolve.
    """
    path_text, sep, class_name = spec.rpartition(":")
    if not sep or not path_text or not class_name:
        raise EffectError([("spec", f"expected 'path/to/file.py:ClassName', got {spec!r}")])
    path = Path(path_text).expanduser().resolve()
    if not path.is_file():
        raise EffectError([("spec", f"no such file: {path}")])
    module_name = f"avis_user_effect_{hashlib.sha256(str(path).encode()).hexdigest()[:10]}"
    module_spec = importlib.util.spec_from_file_location(module_name, path)
    if module_spec is None or module_spec.loader is None:
        raise EffectError([("spec", f"cannot import {path}")])
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[module_name] = module
    try:
        module_spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[module_name]
        raise EffectError([("spec", f"importing {path} failed: {type(exc).__name__}: {exc}")]) from exc
    cls = getattr(module, class_name, None)
    if not (isinstance(cls, type) and issubclass(cls, Effect)):
        raise EffectError([("spec", f"{path} has no Effect subclass named {class_name!r}")])
    if not cls.id:
        raise EffectError([("spec", f"{class_name} has no id")])
    if register:
        register_effect(cls)
    return cls()
