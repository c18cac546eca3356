"""The sweep specification (SPEC.toml): what one run is and what varies (docs/sweeps.md).

:func:`load_spec` reads a TOML file, applies overrides (``{"cosim.duration_s": 5}``),
checks every field and reports *all* problems in one :class:`SweepSpecError`, each
naming the field. :meth:`SweepSpec.assignments` expands the variations into the list of
runs, each a mapping ``variable -> value``:

* ``[[grid]]`` axes: every combination (full factorial), the first axis varying slowest;
* ``[[case]]`` tables: an explicit list of runs;
* ``[random]``: ``draws`` random draws with a ``seed`` -- ``uniform``, ``normal`` and
  ``lognormal`` variables, and ``[random.covariance]``: the table parameters of an
  identification result (``avis identify --out DIR`` writes DIR/result.json) drawn from
  its covariance.

The three combine as a product (grid x cases x draws); an absent one counts as one empty
run. A variable may be named by one of them only.

Variables (``kind = "cosim"``)
------------------------------
``table.<p>``        a plant FMU parameter (``m``, ``ks``, ``d1``, ``e1``, ...; SI);
``design.<o>``       a design option: SISO ``stiffness_ratio``, ``damping_ratio``,
                     ``leak_hz``; MIMO ``damping_ratio``, ``observer_speedup``;
``controller.<p>``   a controller FMU parameter (``kp_A1``, ``wc``, ``K[1,1]``, ...);
``floor.seed``       the floor motion's random seed (an integer);
``floor.level``      the floor motion's amplitude factor (1 = on the VC curve).

Kinds ``identify`` and ``diagnose`` (one run per campaign) are parsed by
:mod:`avis.sweep.studies`; their variables are ``table.<p>``, ``noise.seed``,
``noise.averages``, ``campaign`` and (diagnose) ``hidden.<effect>.<p>``.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from avis.errors import ProblemsError
from avis.physics import TableError, reference_table, table_from_dict, table_to_toml
from avis.physics.effects import EffectError, parse_effects

from . import fields
from .designs import nominal_design
from .studies import NOISE_VARIABLES, parse_diagnose, parse_identify

__all__ = ["FORMAT", "KINDS", "METRICS", "SweepSpecError", "SweepSpec", "CosimSetup",
           "FloorSpec", "OutputSpec", "GridAxis", "RandomVariable", "CovarianceSource",
           "RandomSpec", "load_spec", "spec_from_dict", "parse_override"]

FORMAT = "avis-sweep/1"
KINDS = ("cosim", "identify", "diagnose")
CONTROLLERS = ("passive", "siso", "mimo")
ORDERINGS = ("jacobi", "gauss-seidel")
#: metrics a cosim run can report, in the order of the results' columns
METRICS = ("transmissibility", "band_rms", "vc", "stability", "margins")
#: metrics of each kind of run
KIND_METRICS = {"cosim": METRICS, "identify": ("parameters", "fit"), "diagnose": ("verdict",)}
DESIGN_OPTIONS = {"passive": (), "siso": ("stiffness_ratio", "damping_ratio", "leak_hz"),
                  "mimo": ("damping_ratio", "observer_speedup")}
FLOOR_VARIABLES = ("seed", "level")
VC_CURVE_NAMES = ("VC-A", "VC-B", "VC-C", "VC-D", "VC-E")
DISTRIBUTIONS = ("uniform", "normal", "lognormal")
SPACES = ("log", "linear")


class SweepSpecError(ProblemsError):
    """A sweep spec is invalid; ``problems`` lists ``(field, message)``."""

    what = "in the sweep spec"


@dataclass(frozen=True)
class FloorSpec:
    """Random floor motion on a vibration-criterion curve, along one translation."""

    curve: str = "VC-C"
    axis: str = "z"
    seed: int = 1
    level: float = 1.0


@dataclass(frozen=True)
class OutputSpec:
    """What each run reports and where it is measured."""

    metrics: tuple[str, ...] = ("transmissibility", "band_rms", "vc", "stability")
    point: str = "M1"
    peak_band_hz: tuple[float, float] = (1.0, 50.0)
    rms_band_hz: tuple[float, float] = (1.0, 80.0)
    vc_bands_hz: tuple[float, float] = (1.0, 80.0)
    vc_target: str = "VC-E"
    artefacts: bool = False


@dataclass(frozen=True)
class CosimSetup:
    """One closed-loop co-simulation: plant table, controller, floor, duration."""

    table_source: str  # "reference" or the table file's path
    table_text: str  # TOML text of the table (what the plant FMU is built from)
    controller: str
    design: Mapping[str, float]
    duration_s: float
    step_s: float
    ordering: str
    settle_s: float
    segment_s: float
    floor: FloorSpec
    plant_fmu: Path | None = None
    controller_fmu: Path | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain data that identifies what a run computes (file paths excluded)."""
        return {"table_text": self.table_text, "controller": self.controller,
                "design": dict(self.design), "duration_s": self.duration_s,
                "step_s": self.step_s, "ordering": self.ordering, "settle_s": self.settle_s,
                "segment_s": self.segment_s, "floor": vars(self.floor).copy()}


@dataclass(frozen=True)
class GridAxis:
    variable: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class RandomVariable:
    """``distribution`` uniform (low, high), normal (mean, standard deviation) or
    lognormal (median, standard deviation of ln)."""

    variable: str
    distribution: str
    a: float
    b: float


@dataclass(frozen=True)
class CovarianceSource:
    """Table parameters drawn from an identification result's covariance.

    ``space="log"`` draws ln p ~ N(ln p_hat, C / (p_hat p_hat^T)) -- the fit's own
    parameterisation, always positive; ``"linear"`` draws p ~ N(p_hat, C)."""

    path: Path
    parameters: tuple[str, ...]
    values: np.ndarray
    covariance: np.ndarray
    space: str = "log"


@dataclass(frozen=True)
class RandomSpec:
    draws: int
    seed: int
    variables: tuple[RandomVariable, ...] = ()
    covariance: CovarianceSource | None = None

    @property
    def names(self) -> list[str]:
        names = [v.variable for v in self.variables]
        if self.covariance is not None:
            names += [f"table.{p}" for p in self.covariance.parameters]
        return names

    def sample(self) -> list[dict[str, float]]:
        """``draws`` assignments; draw i depends only on the seed and the spec, not on how
        many runs are done (the whole matrix is drawn at once, in a fixed order)."""
        rng = np.random.default_rng(self.seed)
        columns: dict[str, np.ndarray] = {}
        for v in self.variables:
            if v.distribution == "uniform":
                columns[v.variable] = rng.uniform(v.a, v.b, self.draws)
            elif v.distribution == "normal":
                columns[v.variable] = rng.normal(v.a, v.b, self.draws)
            else:
                columns[v.variable] = v.a * np.exp(rng.normal(0.0, v.b, self.draws))
        c = self.covariance
        if c is not None:
            if c.space == "log":
                cov_ln = c.covariance / np.outer(c.values, c.values)
                z = rng.multivariate_normal(np.zeros(len(c.values)), cov_ln, self.draws,
                                            method="eigh")
                samples = c.values * np.exp(z)
            else:
                samples = rng.multivariate_normal(c.values, c.covariance, self.draws,
                                                  method="eigh")
            for j, p in enumerate(c.parameters):
                columns[f"table.{p}"] = samples[:, j]
        return [{k: float(col[i]) for k, col in columns.items()} for i in range(self.draws)]


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (build with :func:`load_spec` or :func:`spec_from_dict`)."""

    name: str
    description: str
    kind: str
    setup: Any  # CosimSetup, or studies.IdentifySetup / DiagnoseSetup
    outputs: OutputSpec
    grid: tuple[GridAxis, ...] = ()
    cases: tuple[Mapping[str, Any], ...] = ()
    random: RandomSpec | None = None
    source: str = "<spec>"
    raw: Mapping[str, Any] = field(default_factory=dict, compare=False)
    #: the folder that relative paths in the spec (a varied ``campaign``) start from
    base_dir: Path = Path(".")

    @property
    def variables(self) -> list[str]:
        """Every varied variable, in column order: grid axes, case keys, random ones."""
        names = [a.variable for a in self.grid]
        for case in self.cases:
            names += [k for k in case if k not in names]
        if self.random is not None:
            names += self.random.names
        return names

    def assignments(self) -> list[dict[str, Any]]:
        """The runs, in a fixed order: grid (first axis slowest) x cases x draws."""
        grid = [{}]
        for axis in self.grid:
            grid = [dict(g, **{axis.variable: v}) for g in grid for v in axis.values]
        cases = [dict(c) for c in self.cases] or [{}]
        draws = self.random.sample() if self.random is not None else [{}]
        return [dict(g, **c, **d) for g in grid for c in cases for d in draws]

    def describe(self) -> dict[str, Any]:
        """Plain data for sweep.json and the report: variations and their kinds."""
        return {
            "format": FORMAT, "name": self.name, "description": self.description,
            "kind": self.kind, "source": self.source,
            "grid": [{"variable": a.variable, "values": list(a.values)} for a in self.grid],
            "cases": [dict(c) for c in self.cases],
            "random": None if self.random is None else {
                "draws": self.random.draws, "seed": self.random.seed,
                "variables": self.random.names},
            "variables": self.variables,
            "metrics": list(self.outputs.metrics),
            "spec": _jsonable(self.raw),
        }


# ----------------------------------------------------------------------------- loading
def parse_override(text: str) -> tuple[str, Any]:
    """``"cosim.duration_s=5"`` -> ``("cosim.duration_s", 5)``: the value is read as a TOML
    value (numbers, booleans, strings in quotes, arrays), else taken as a bare string."""
    key, eq, value = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise SweepSpecError([("--set", f"{text!r} is not KEY=VALUE")], "command line")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    return key, parsed


def _apply_overrides(data: dict, overrides: Mapping[str, Any], problems: list) -> None:
    for key, value in overrides.items():
        parts = key.split(".")
        node = data
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                problems.append((f"override {key}", f"{part} is not a table in the spec"))
                break
            node = child
        else:
            node[parts[-1]] = value


def load_spec(path: str | Path, overrides: Mapping[str, Any] | None = None) -> SweepSpec:
    """Read and check a SPEC.toml; paths in it are relative to the file's folder."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepSpecError([("", "no such file")], str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepSpecError([("", f"cannot read: {exc}")], str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepSpecError([("", f"not valid TOML: {exc}")], str(path)) from None
    return spec_from_dict(data, base_dir=path.parent, source=str(path), overrides=overrides)


def spec_from_dict(data: Mapping[str, Any], *, base_dir: str | Path = ".",
                   source: str = "<spec>", overrides: Mapping[str, Any] | None = None
                   ) -> SweepSpec:
    """Check a spec given as plain data (the TOML layout); see :func:`load_spec`."""
    data = json.loads(json.dumps(data))  # a private deep copy for the overrides
    problems: list[tuple[str, str]] = []
    _apply_overrides(data, overrides or {}, problems)
    base_dir = Path(base_dir)
    known_top = {"format", "name", "description", "kind", "cosim", "identify", "diagnose",
                 "outputs", "grid", "case", "random"}
    for key in data:
        if key not in known_top:
            problems.append((key, f"unknown field (known: {', '.join(sorted(known_top))})"))
    fmt = data.get("format", FORMAT)
    if fmt != FORMAT:
        problems.append(("format", f"{fmt!r} is not {FORMAT!r}"))
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        problems.append(("name", "must be a non-empty string"))
        name = "sweep"
    description = data.get("description", "")
    if not isinstance(description, str):
        problems.append(("description", "must be a string"))
        description = ""
    kind = data.get("kind", "cosim")
    if kind not in KINDS:
        problems.append(("kind", f"{kind!r} is not one of {', '.join(KINDS)}"))
        raise SweepSpecError(problems, source)

    for other in KINDS:
        if other != kind and other in data:
            problems.append((other, f"a [{other}] section in a spec of kind {kind!r}"))
    if kind == "cosim":
        setup = _cosim(_section(data, "cosim", problems), base_dir, problems)
    elif kind == "identify":
        setup = parse_identify(_section(data, "identify", problems), base_dir, problems)
    else:
        setup = parse_diagnose(_section(data, "diagnose", problems), base_dir, problems)
    outputs = _outputs(_section(data, "outputs", problems), setup, kind, problems)
    table = _table(setup, problems)
    if kind == "cosim" and table is not None and outputs.point not in table.point_names:
        problems.append(("outputs.point", f"{outputs.point!r} is not a measurement point of the "
                         f"table (points: {', '.join(table.point_names)})"))
    checker = _VariableChecker(setup, table, problems, base_dir)
    grid = _grid(data.get("grid", []), checker, problems)
    cases = _cases(data.get("case", []), checker, problems)
    random = _random(data.get("random"), checker, base_dir, table, setup, problems)
    seen: dict[str, str] = {}
    for where, names in ([("grid", [a.variable for a in grid])]
                         + [("case", sorted({k for c in cases for k in c}))]
                         + [("random", random.names if random else [])]):
        for n in names:
            if n in seen and seen[n] != where:
                problems.append((where, f"{n} is varied by [{seen[n]}] too; a variable may be "
                                        "varied in one place only"))
            elif where == "grid" and n in seen:
                problems.append(("grid", f"{n} is a grid axis twice"))
            seen.setdefault(n, where)
    if problems:
        raise SweepSpecError(problems, source)
    return SweepSpec(name, description, kind, setup, outputs, tuple(grid), tuple(cases),
                     random, source, data, base_dir)


# ----------------------------------------------------------------------------- sections
def _section(data: Mapping[str, Any], key: str, problems: list) -> dict:
    value = data.get(key, {})
    if not isinstance(value, dict):
        problems.append((key, "must be a table"))
        return {}
    return value


def _number(section: Mapping, key: str, where: str, problems: list, default: Any = None, *,
            positive: bool = True, minimum: float | None = None) -> float:
    value = section.get(key, default)
    if value is None:
        problems.append((f"{where}.{key}", "missing"))
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        problems.append((f"{where}.{key}", f"{value!r} is not a finite number"))
        return math.nan
    if positive and value <= 0:
        problems.append((f"{where}.{key}", f"{value!r} must be positive"))
    if minimum is not None and value < minimum:
        problems.append((f"{where}.{key}", f"{value!r} must be at least {minimum}"))
    return float(value)


def _choice(section: Mapping, key: str, where: str, choices: Sequence[str], default: str,
            problems: list) -> str:
    value = section.get(key, default)
    if value not in choices:
        problems.append((f"{where}.{key}", f"{value!r} is not one of {', '.join(choices)}"))
        return default
    return value


def _cosim(section: Mapping, base_dir: Path, problems: list) -> CosimSetup:
    known = ("table", "controller", "design", "duration_s", "step_s", "ordering", "settle_s",
             "segment_s", "floor", "plant_fmu", "controller_fmu")
    fields.unknown(section, known, "cosim", problems)
    table_source = section.get("table", "reference")
    table_text = ""
    if not isinstance(table_source, str):
        problems.append(("cosim.table", "must be 'reference' or a table file path"))
        table_source = "reference"
    if table_source == "reference":
        table_text = table_to_toml(reference_table())
    else:
        table_path = base_dir / table_source
        try:
            table_text = table_path.read_text(encoding="utf-8")
            table_source = str(table_path)
        except OSError as exc:
            problems.append(("cosim.table", f"{table_path}: cannot read ({exc.strerror or exc})"))
    controller = _choice(section, "controller", "cosim", CONTROLLERS, "siso", problems)
    design = _section(section, "design", problems)
    design_options = {}
    for key, value in design.items():
        if key not in DESIGN_OPTIONS[controller]:
            problems.append((f"cosim.design.{key}", f"not an option of the {controller} design "
                             f"(options: {', '.join(DESIGN_OPTIONS[controller]) or 'none'})"))
            continue
        design_options[key] = _number(design, key, "cosim.design", problems, positive=False,
                                      minimum=0.0)
    duration = _number(section, "duration_s", "cosim", problems, 20.0)
    step = _number(section, "step_s", "cosim", problems, 1e-3)
    ordering = _choice(section, "ordering", "cosim", ORDERINGS, "jacobi", problems)
    settle = _number(section, "settle_s", "cosim", problems, 2.0, positive=False, minimum=0.0)
    segment = _number(section, "segment_s", "cosim", problems, 4.0)
    if all(math.isfinite(x) for x in (duration, settle, segment)) and duration - settle < segment:
        problems.append(("cosim.duration_s", f"{duration:g} s less settle_s {settle:g} s leaves "
                         f"less than one Welch segment (segment_s = {segment:g} s)"))
    floor_section = _section(section, "floor", problems)
    fields.unknown(floor_section, ("curve", "axis", "seed", "level"), "cosim.floor", problems)
    curve = str(floor_section.get("curve", "VC-C")).upper()
    if curve not in VC_CURVE_NAMES:
        problems.append(("cosim.floor.curve", f"{curve!r} is not one of {', '.join(VC_CURVE_NAMES)}"))
    axis = _choice(floor_section, "axis", "cosim.floor", ("x", "y", "z"), "z", problems)
    seed = floor_section.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        problems.append(("cosim.floor.seed", f"{seed!r} must be a non-negative integer"))
        seed = 1
    level = _number(floor_section, "level", "cosim.floor", problems, 1.0)
    fmus = {}
    for key in ("plant_fmu", "controller_fmu"):
        value = section.get(key)
        if value is None:
            fmus[key] = None
            continue
        p = base_dir / str(value)
        if not p.is_file():
            problems.append((f"cosim.{key}", f"{p}: no such file"))
        fmus[key] = p
    if controller == "passive" and fmus["controller_fmu"] is not None:
        problems.append(("cosim.controller_fmu", "the passive table has no controller FMU"))
    return CosimSetup(table_source, table_text, controller, design_options, duration, step,
                      ordering, settle, segment, FloorSpec(curve, axis, seed, level),
                      fmus["plant_fmu"], fmus["controller_fmu"])


def _outputs(section: Mapping, setup, kind: str, problems: list) -> OutputSpec:
    known = ("metrics", "point", "peak_band_hz", "rms_band_hz", "vc_bands_hz", "vc_target",
             "artefacts") if kind == "cosim" else ("metrics",)
    fields.unknown(section, known, "outputs", problems)
    d = OutputSpec()
    allowed = KIND_METRICS[kind]
    default = list(d.metrics) if kind == "cosim" else list(allowed)
    metrics = section.get("metrics", default)
    if not isinstance(metrics, list) or not metrics:
        problems.append(("outputs.metrics", f"must be a non-empty list of {', '.join(allowed)}"))
        metrics = default
    for m in metrics:
        if m not in allowed:
            problems.append(("outputs.metrics", f"{m!r} is not one of {', '.join(allowed)} "
                                                f"(a {kind} run)"))
    metrics = [m for m in allowed if m in metrics]
    if kind != "cosim":
        return OutputSpec(tuple(metrics))
    point = section.get("point", d.point)
    if not isinstance(point, str):
        problems.append(("outputs.point", "must be a measurement point name"))
        point = d.point
    target = str(section.get("vc_target", d.vc_target)).upper()
    if target not in VC_CURVE_NAMES:
        problems.append(("outputs.vc_target", f"{target!r} is not one of {', '.join(VC_CURVE_NAMES)}"))
    artefacts = section.get("artefacts", False)
    if not isinstance(artefacts, bool):
        problems.append(("outputs.artefacts", "must be true or false"))
        artefacts = False
    peak = fields.band(section, "peak_band_hz", "outputs", d.peak_band_hz, problems)
    rms = fields.band(section, "rms_band_hz", "outputs", d.rms_band_hz, problems)
    vc = fields.band(section, "vc_bands_hz", "outputs", d.vc_bands_hz, problems)
    nyquist = 0.5 / setup.step_s if setup.step_s > 0 else math.inf
    for key, band in (("peak_band_hz", peak), ("rms_band_hz", rms), ("vc_bands_hz", vc)):
        if band[1] >= nyquist:
            problems.append((f"outputs.{key}", f"{band[1]:g} Hz is not below the Nyquist "
                             f"frequency {nyquist:g} Hz of cosim.step_s"))
    return OutputSpec(tuple(metrics), point, peak, rms, vc, target, artefacts)


def _table(setup: CosimSetup, problems: list):
    if not setup.table_text:
        return None
    where = f"{setup.kind if hasattr(setup, 'kind') else 'cosim'}.table"
    try:
        table = table_from_dict(tomllib.loads(setup.table_text), source=setup.table_source)
    except tomllib.TOMLDecodeError as exc:
        problems.append((where, f"{setup.table_source}: not valid TOML: {exc}"))
        return None
    except TableError as exc:
        problems += [(where, m) for m in exc.messages]
        return None
    return table


class _VariableChecker:
    """Knows which variable names a cosim run accepts and checks values."""

    def __init__(self, setup, table, problems: list, base_dir: Path = Path(".")):
        self.setup = setup
        self.table = table
        self.problems = problems
        self.base_dir = base_dir
        self._controller: set[str] | None = None

    def controller_parameters(self) -> set[str]:
        if self._controller is None:
            if self.table is None or self.setup.controller == "passive":
                self._controller = set()
            else:
                try:
                    design = nominal_design(self.setup.table_text, self.setup.controller,
                                            dict(self.setup.design))
                    self._controller = set(design.parameters())
                except Exception as exc:  # noqa: BLE001 - reported as a spec problem
                    self.problems.append(("cosim.design", f"the nominal design fails: {exc}"))
                    self._controller = set()
        return self._controller

    @property
    def kind(self) -> str:
        return getattr(self.setup, "kind", "cosim")

    def check(self, name: Any, where: str) -> bool:
        if self.kind != "cosim":
            return self._check_study(name, where)
        if not isinstance(name, str) or "." not in name:
            self.problems.append((where, f"{name!r} is not a variable name "
                                         "(table.P, design.O, controller.P, floor.seed|level)"))
            return False
        space, _, key = name.partition(".")
        if space == "table":
            if self.table is not None and key not in self.table.parameters():
                self.problems.append((where, f"{name}: {key!r} is not a table parameter "
                                             f"(known: {', '.join(self.table.parameters())})"))
                return False
        elif space == "design":
            options = DESIGN_OPTIONS[self.setup.controller]
            if key not in options:
                self.problems.append((where, f"{name}: not an option of the "
                                             f"{self.setup.controller} design (options: "
                                             f"{', '.join(options) or 'none'})"))
                return False
        elif space == "controller":
            known = self.controller_parameters()
            if key not in known:
                shown = ", ".join(sorted(known)[:20]) + (" ..." if len(known) > 20 else "")
                self.problems.append((where, f"{name}: not a parameter of the "
                                             f"{self.setup.controller} controller FMU "
                                             f"(known: {shown or 'none'})"))
                return False
        elif space == "floor":
            if key not in FLOOR_VARIABLES:
                self.problems.append((where, f"{name}: the floor varies by "
                                             f"{', '.join('floor.' + k for k in FLOOR_VARIABLES)}"))
                return False
        else:
            self.problems.append((where, f"{name}: unknown namespace {space!r} "
                                         "(table, design, controller, floor)"))
            return False
        return True

    def _check_study(self, name: Any, where: str) -> bool:
        kind = self.kind
        spaces = "table.P, noise.seed|averages, campaign" + (
            ", hidden.EFFECT.P" if kind == "diagnose" else "")
        if name == "campaign":
            return True
        if not isinstance(name, str) or "." not in name:
            self.problems.append((where, f"{name!r} is not a variable name of a {kind} run "
                                         f"({spaces})"))
            return False
        space, _, key = name.partition(".")
        if space == "table":
            if self.table is None:
                self.problems.append((where, f"{name}: table.* variables need {kind}.table"))
                return False
            if key not in self.table.parameters():
                self.problems.append((where, f"{name}: {key!r} is not a table parameter "
                                             f"(known: {', '.join(self.table.parameters())})"))
                return False
        elif space == "noise":
            if key not in NOISE_VARIABLES:
                self.problems.append((where, f"{name}: the noise varies by noise.seed, "
                                             "noise.averages"))
                return False
            if self.setup.campaign != "analytic":
                self.problems.append((where, f"{name}: only an analytic campaign has noise"))
                return False
        elif space == "hidden" and kind == "diagnose":
            effect_id, _, param = key.partition(".")
            try:
                entries = parse_effects([dict(h) for h in self.setup.hidden])
            except EffectError:
                return False  # reported with [[diagnose.hidden]]
            known = {e.id: [p.name for p in e.parameters] for e, _ in entries}
            if effect_id not in known or param not in known[effect_id]:
                listed = ", ".join(f"hidden.{i}.{p}" for i, ps in known.items() for p in ps)
                self.problems.append((where, f"{name}: not a parameter of a [[diagnose.hidden]] "
                                             f"effect (known: {listed or 'none'})"))
                return False
        else:
            self.problems.append((where, f"{name}: unknown namespace {space!r} ({spaces})"))
            return False
        return True

    def check_value(self, name: str, value: Any, where: str) -> bool:
        if name == "campaign":
            if value == "analytic":
                return True
            if not isinstance(value, str) or not (self.base_dir / value).exists():
                self.problems.append((where, f"campaign = {value!r}: no such campaign folder "
                                             f"({self.base_dir / str(value)})"))
                return False
            return True
        if name in ("noise.seed", "noise.averages"):
            if isinstance(value, bool) or not isinstance(value, int) or value < (
                    0 if name == "noise.seed" else 1):
                self.problems.append((where, f"{name} = {value!r} must be a "
                                             + ("non-negative" if name == "noise.seed"
                                                else "positive") + " integer"))
                return False
            return True
        if name == "floor.seed":
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                self.problems.append((where, f"{name} = {value!r} must be a non-negative integer"))
                return False
            return True
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.problems.append((where, f"{name} = {value!r} is not a finite number"))
            return False
        return True


def _grid(entries: Any, checker: _VariableChecker, problems: list) -> list[GridAxis]:
    axes = []
    for where, entry in fields.table_entries(entries, "grid", problems,
                                             "a table with variable and values"):
        fields.unknown(entry, ("variable", "values", "linspace", "logspace"), where, problems)
        name = entry.get("variable")
        if not checker.check(name, f"{where}.variable"):
            continue
        given = [k for k in ("values", "linspace", "logspace") if k in entry]
        if len(given) != 1:
            problems.append((where, "give exactly one of values, linspace = [start, stop, n], "
                                    "logspace = [start, stop, n]"))
            continue
        how = given[0]
        raw = entry[how]
        if how == "values":
            if not isinstance(raw, list) or not raw:
                problems.append((f"{where}.values", "must be a non-empty list"))
                continue
            values = raw
        else:
            ok = (isinstance(raw, list) and len(raw) == 3
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in raw)
                  and isinstance(raw[2], int) and raw[2] >= 1)
            if not ok or (how == "logspace" and not (raw[0] > 0 and raw[1] > 0)):
                problems.append((f"{where}.{how}", f"{raw!r} must be [start, stop, n] with an "
                                 "integer n >= 1" + (" and positive ends" if how == "logspace" else "")))
                continue
            if how == "linspace":
                values = [float(v) for v in np.linspace(raw[0], raw[1], raw[2])]
            else:
                values = [float(v) for v in np.geomspace(raw[0], raw[1], raw[2])]
        if all(checker.check_value(name, v, f"{where}.{how}") for v in values):
            if len(set(map(repr, values))) != len(values):
                problems.append((f"{where}.{how}", "repeats a value"))
            axes.append(GridAxis(name, tuple(values)))
    return axes


def _cases(entries: Any, checker: _VariableChecker, problems: list) -> list[dict]:
    cases = []
    for where, entry in fields.table_entries(entries, "case", problems,
                                             "a non-empty table of variable = value",
                                             empty_ok=False):
        # TOML reads "table.m" = 1 as a quoted key; table.m = 1 (bare dotted key) nests
        flat = _flatten(entry)
        good = True
        for name, value in flat.items():
            good &= checker.check(name, where) and checker.check_value(name, value, where)
        if good:
            cases.append(flat)
    return cases


def _flatten(entry: Mapping, prefix: str = "") -> dict:
    out = {}
    for k, v in entry.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _random(section: Any, checker: _VariableChecker, base_dir: Path, table, setup: CosimSetup,
            problems: list) -> RandomSpec | None:
    if section is None:
        return None
    if not isinstance(section, dict):
        problems.append(("random", "must be a table"))
        return None
    fields.unknown(section, ("draws", "seed", "variable", "covariance"), "random", problems)
    draws = section.get("draws")
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
        problems.append(("random.draws", f"{draws!r} must be a positive integer"))
        draws = 1
    seed = section.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        problems.append(("random.seed", f"{seed!r} must be a non-negative integer (the draws "
                                        "must be reproducible)"))
        seed = 0
    entries = section.get("variable", [])
    if isinstance(entries, dict):
        entries = [entries]
    variables = []
    for i, entry in enumerate(entries if isinstance(entries, list) else []):
        where = f"random.variable[{i}]"
        if not isinstance(entry, dict):
            problems.append((where, "must be a table"))
            continue
        fields.unknown(entry, ("variable",) + DISTRIBUTIONS, where, problems)
        name = entry.get("variable")
        if not checker.check(name, f"{where}.variable"):
            continue
        if name in ("floor.seed", "noise.seed", "noise.averages", "campaign"):
            problems.append((where, f"{name} is not a continuous quantity; vary it by [[grid]] "
                                    "or [[case]]"))
            continue
        given = [k for k in DISTRIBUTIONS if k in entry]
        if len(given) != 1:
            problems.append((where, f"give exactly one of {', '.join(DISTRIBUTIONS)}"))
            continue
        how = given[0]
        raw = entry[how]
        if (not isinstance(raw, list) or len(raw) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                           and math.isfinite(v) for v in raw)):
            problems.append((f"{where}.{how}", f"{raw!r} must be two numbers"))
            continue
        a, b = float(raw[0]), float(raw[1])
        if how == "uniform" and not a < b:
            problems.append((f"{where}.uniform", f"{raw!r}: [low, high] needs low < high"))
            continue
        if how == "normal" and not b > 0:
            problems.append((f"{where}.normal", f"{raw!r}: [mean, standard deviation] needs a "
                                                "positive standard deviation"))
            continue
        if how == "lognormal" and not (a > 0 and b > 0):
            problems.append((f"{where}.lognormal", f"{raw!r}: [median, standard deviation of ln] "
                                                   "needs both positive"))
            continue
        variables.append(RandomVariable(name, how, a, b))
    names = [v.variable for v in variables]
    for n in set(names):
        if names.count(n) > 1:
            problems.append(("random.variable", f"{n} is drawn twice"))
    covariance = None
    if "covariance" in section:
        covariance = _covariance(section["covariance"], base_dir, table, problems)
        if covariance is not None:
            for p in covariance.parameters:
                if f"table.{p}" in names:
                    problems.append(("random.covariance", f"table.{p} is also a random.variable"))
    if not variables and covariance is None:
        problems.append(("random", "draws nothing: add [[random.variable]] or [random.covariance]"))
    return RandomSpec(draws, seed, tuple(variables), covariance)


def _covariance(section: Any, base_dir: Path, table, problems: list) -> CovarianceSource | None:
    where = "random.covariance"
    if not isinstance(section, dict):
        problems.append((where, "must be a table with result = \"path/to/result.json\""))
        return None
    fields.unknown(section, ("result", "parameters", "space"), where, problems)
    space = _choice(section, "space", where, SPACES, "log", problems)
    if "result" not in section:
        problems.append((f"{where}.result", "missing: the result.json `avis identify --out` wrote"))
        return None
    path = base_dir / str(section["result"])
    try:
        result = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        problems.append((f"{where}.result", f"{path}: cannot read ({exc.strerror or exc})"))
        return None
    except json.JSONDecodeError as exc:
        problems.append((f"{where}.result", f"{path}: not valid JSON ({exc})"))
        return None
    try:
        values, cov, names = covariance_from_result(result)
    except ValueError as exc:
        problems.append((f"{where}.result", f"{path}: {exc}"))
        return None
    wanted = section.get("parameters", list(names))
    if not isinstance(wanted, list) or not wanted:
        problems.append((f"{where}.parameters", "must be a non-empty list of parameter names"))
        return None
    missing = [p for p in wanted if p not in names]
    if missing:
        problems.append((f"{where}.parameters", f"{', '.join(map(str, missing))} not in {path} "
                         f"(it has {', '.join(names)})"))
        return None
    index = [names.index(p) for p in wanted]
    values, cov = values[index], cov[np.ix_(index, index)]
    bad = [p for p, s in zip(wanted, np.diag(cov)) if not (math.isfinite(s) and s >= 0)]
    if bad:
        problems.append((f"{where}.parameters", f"{path}: no finite standard error for "
                         f"{', '.join(bad)} (not identifiable); leave them out"))
        return None
    if space == "linear":
        # a negative mass or stiffness would be drawn in more than 1 in 10^6 runs
        wide = [p for p, v, s in zip(wanted, values, np.sqrt(np.diag(cov))) if v - 4.75 * s <= 0]
        if wide:
            problems.append((f"{where}.space", f"linear draws of {', '.join(wide)} reach zero "
                             "(standard error above v / 4.75); use space = \"log\""))
    if table is not None:
        known = table.parameters()
        unknown = [p for p in wanted if p not in known]
        if unknown:
            problems.append((f"{where}.parameters", f"{', '.join(unknown)} are not parameters "
                             f"of the table {table.name!r}"))
    return CovarianceSource(path, tuple(wanted), values, cov, space)


def covariance_from_result(result: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(values, covariance, names) from an identification result's ``to_dict()``: the
    covariance is rebuilt from the standard errors and the correlation matrix,
    C_ij = r_ij s_i s_j (what :class:`~avis.identification.fit.IdentificationResult`
    holds as ``covariance``)."""
    try:
        parameters = result["parameters"]
        names = [p["name"] for p in parameters]
        values = np.array([p["value"] for p in parameters], dtype=float)
        se = np.array([np.nan if p["standard_error"] is None else p["standard_error"]
                       for p in parameters], dtype=float)
        corr_names = list(result["correlation"]["parameters"])
        matrix = np.array([[np.nan if v is None else v for v in row]
                           for row in result["correlation"]["matrix"]], dtype=float)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"not an identification result (avis identify's result.json): "
                         f"missing or bad field {exc}") from None
    if corr_names != names or matrix.shape != (len(names), len(names)):
        raise ValueError("the correlation matrix does not follow the parameter list")
    return values, matrix * np.outer(se, se), names


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))
