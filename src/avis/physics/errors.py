"""Every exception avis raises on purpose, in one module, grouped by kind.

``avis.errors`` re-exports this module; it lives inside the physics core so that the
copy of the core an FMU embeds has it too (the core imports only numpy, scipy and the
standard library).

Two kinds, so that a caller (the CLI above all) can tell them apart:

* :class:`InputError` (a ``ValueError``): the input is wrong -- a file, a field, a
  parameter, an option. The message names it. The CLI exits with status 2.
* :class:`RunError` (a ``RuntimeError``): the input was accepted but a run did not
  complete -- an FMU failed, crashed or hung, a run diverged, a fit did not converge.
  Whatever was computed before is kept on the exception (``result``). The CLI exits
  with status 1.

Anything else that escapes is a bug in avis and the CLI shows its traceback.

:class:`ProblemsError` collects every problem of one input (``problems``: a list of
``(where, message)``) instead of stopping at the first, the way a validator should.
"""

from __future__ import annotations

from typing import Any, Iterable, Sequence

__all__ = [
    "AvisError", "InputError", "RunError", "ProblemsError",
    # physics
    "TableError", "EffectError", "ModelError",
    # identification and diagnosis
    "CampaignError", "IdentificationError",
    # controllers
    "DesignError", "LawError", "ControllerBuildError", "ControllerFileError",
    "ControllerDimensionError",
    # FMU building
    "UnitError", "ModelDescriptionError", "BuildError",
    # co-simulation
    "SystemCheckError", "DisturbanceError", "MeasureError", "CosimulationError",
    "DivergenceError", "FmuCallError", "FmuStatusError", "FmuCrashError", "FmuTimeoutError",
    "RunInterrupted",
]


class AvisError(Exception):
    """Base of every error avis raises on purpose."""


class InputError(AvisError, ValueError):
    """Bad input: the message names the file, field, parameter or option."""


class RunError(AvisError, RuntimeError):
    """A run that was set up correctly did not complete (see the module docstring)."""


class ProblemsError(InputError):
    """Every problem of one input at once.

    ``problems``: ``[(where, message)]`` (``where`` names the field, file and line);
    a bare string is taken as a message without a place. ``source`` names the input
    (a file, a table, a campaign).
    """

    #: what the input is, in the headline ("in the table description")
    what = "in the input"

    def __init__(self, problems: Iterable[tuple[str, str] | str], source: str = "<input>"):
        self.problems = [p if isinstance(p, tuple) else ("", str(p)) for p in problems]
        self.source = source
        lines = [f"{source}: {len(self.problems)} problem(s) {self.what}:"]
        lines += [f"  - {where}: {msg}" if where else f"  - {msg}" for where, msg in self.problems]
        super().__init__("\n".join(lines))

    @property
    def messages(self) -> list[str]:
        """The problems as ``"where: message"`` strings."""
        return [f"{w}: {m}" if w else m for w, m in self.problems]


# ----------------------------------------------------------------------------- physics
class TableError(ProblemsError):
    """A table description is invalid. ``problems`` lists ``(field, message)``."""

    what = "in the table description"

    def __init__(self, problems, source: str = "<table>"):
        super().__init__(problems, source)


class EffectError(ProblemsError):
    """An effect or its values are invalid. ``problems`` lists ``(field, message)``."""

    what = "in the effects"

    def __init__(self, problems, source: str = "<effect>"):
        super().__init__(problems, source)


class ModelError(ProblemsError):
    """A valid-looking description gives a model that is not physical (a mass matrix
    that is not positive definite, non-finite modes)."""

    what = "in the model"


# ----------------------------------------------------------------------------- data
class CampaignError(ProblemsError):
    """A malformed campaign. ``problems`` lists ``(where, message)``; ``where`` names the
    file and field or line."""

    what = "in the campaign"

    def __init__(self, problems, source: str = "<campaign>"):
        super().__init__(problems, source)


class IdentificationError(InputError):
    """The identification cannot be set up (unknown parameter, no test for a group...)."""


# ----------------------------------------------------------------------------- controllers
class DesignError(InputError):
    """A controller design cannot be made from the given model or options."""


class LawError(InputError):
    """Parameter values or matrices that do not make a controller law."""


class ControllerBuildError(InputError):
    """A controller FMU cannot be built from the given source."""


class ControllerFileError(ControllerBuildError):
    """A controller file (.npz, .mat) that cannot be read; the message names it."""


class ControllerDimensionError(ControllerBuildError):
    """A controller whose inputs or outputs do not match the table."""


# ----------------------------------------------------------------------------- FMU building
class UnitError(InputError):
    """A unit string that cannot be read."""


class ModelDescriptionError(ProblemsError):
    """A model description that fails validation; ``problems`` lists why."""

    what = "in modelDescription.xml"

    def __init__(self, fmu_path: Any, problems: Sequence[str]):
        super().__init__(problems, str(fmu_path))


class BuildError(RunError):
    """Building an FMU failed after its input was accepted (compiler, packager)."""


# ----------------------------------------------------------------------------- co-simulation
class SystemCheckError(InputError):
    """Every problem found in a co-simulation system before the first step."""

    def __init__(self, problems: Sequence[Any]):
        self.problems = list(problems)
        lines = "\n".join(f"  - {p}" for p in self.problems)
        super().__init__(f"{len(self.problems)} problem(s) in the co-simulation system:\n{lines}")


class DisturbanceError(InputError):
    """Bad input to a disturbance generator; ``problems`` lists every problem found."""

    def __init__(self, problems: str | Sequence[str]):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        shown = self.problems[:20]
        more = len(self.problems) - len(shown)
        text = "; ".join(shown) if len(shown) == 1 else "\n  " + "\n  ".join(shown)
        super().__init__(text + (f"\n  ... and {more} more" if more > 0 else ""))


class MeasureError(InputError):
    """Options or tests that cannot be measured; ``problems`` lists every reason."""

    def __init__(self, problems: Sequence[str]):
        self.problems = list(problems)
        super().__init__("cannot measure the campaign:\n"
                         + "\n".join(f"  - {p}" for p in self.problems))


class CosimulationError(RunError):
    """A run stopped early; ``result`` keeps everything recorded until then."""

    def __init__(self, message: str, result: Any, time: float, component: str | None):
        super().__init__(message)
        self.result = result
        self.time = time
        self.component = component


class DivergenceError(CosimulationError):
    """A monitored value was non-finite or beyond its limit."""

    def __init__(self, message, result, time, component, variable: str, value: float):
        super().__init__(message, result, time, component)
        self.variable = variable
        self.value = value


class FmuCallError(CosimulationError):
    """An FMI call failed; ``function`` is the FMI function (``fmi2DoStep``, ...). The
    subclasses say how: a status, a crash of the worker process, a timeout."""

    def __init__(self, message, result, time, component, function: str):
        super().__init__(message, result, time, component)
        self.function = function


class FmuStatusError(FmuCallError):
    """An FMU returned fmi2Discard, fmi2Error or fmi2Fatal (or raised through FMPy).
    ``log`` holds the FMU's own log lines of the run, when it logged any."""

    def __init__(self, message, result, time, component, function: str, status: int,
                 log: Sequence[str] = ()):
        if log:
            message = message + "\n  FMU log:\n" + "\n".join(f"    {line}" for line in log)
        super().__init__(message, result, time, component, function)
        self.status = status
        self.log = list(log)


class FmuCrashError(FmuCallError):
    """An FMU run in a worker process killed it (a signal) or made it exit; ``signal``
    or ``exit_status`` says how, ``function`` which FMI call was under way."""

    def __init__(self, message, result, time, component, function: str,
                 signal: int | None = None, exit_status: int | None = None):
        super().__init__(message, result, time, component, function)
        self.signal, self.exit_status = signal, exit_status


class FmuTimeoutError(FmuCallError):
    """An FMI call did not return within its timeout (the worker was stopped)."""

    def __init__(self, message, result, time, component, function: str, timeout: float):
        super().__init__(message, result, time, component, function)
        self.timeout = timeout


class RunInterrupted(RunError):
    """The user interrupted a run (Ctrl-C); ``result`` keeps what was computed and
    ``time`` the simulation time reached, when there is one."""

    def __init__(self, message: str, result: Any = None, time: float | None = None):
        super().__init__(message)
        self.result = result
        self.time = time
