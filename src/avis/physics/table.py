"""Table descriptions: the data that defines one isolation table.

A table description holds the inertia of the upper plate, named lengths, the
suspension springs, the diagonal damping matrix, the actuators, the built-in
accelerometers and the measurement points. Positions may be numbers or
expressions of the named lengths (``"L1/2"``, ``"-L6"``), so that a length is a
parameter that moves every point defined with it.

Everything is SI: kg, kg m^2, m, N/m, N m/rad, N s/m, N m s/rad, N/V.

The flat parameter names follow the seed paper's Table 1: ``m, Ixx, Iyy, Izz``,
the lengths (``L1 .. L6`` in the reference table), ``ks, kt, kr``,
``d1 .. d6`` and ``e1 .. eN`` (the constant of the i-th actuator, in file order).
"""

from __future__ import annotations

import ast
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from .errors import TableError
from .files import atomic_write_text
from .rigid_body import stiffness_matrix

__all__ = [
    "TableError",
    "Inertia",
    "Suspension",
    "Actuator",
    "Accelerometer",
    "MeasurementPoint",
    "TableDescription",
    "PARAMETER_UNITS",
    "load_table",
    "reference_table",
    "table_from_dict",
    "table_to_toml",
    "save_table",
]

FORMAT = "avis-table/1"
DAMPING_NAMES = ("d1", "d2", "d3", "d4", "d5", "d6")
DAMPING_UNITS = ("N s/m", "N s/m", "N s/m", "N m s/rad", "N m s/rad", "N m s/rad")
PARAMETER_UNITS: dict[str, str] = {
    "m": "kg",
    "Ixx": "kg m^2",
    "Iyy": "kg m^2",
    "Izz": "kg m^2",
    "ks": "N/m",
    "kt": "N/m",
    "kr": "N m/rad",
    **dict(zip(DAMPING_NAMES, DAMPING_UNITS)),
}
PARAMETER_DESCRIPTIONS: dict[str, str] = {
    "m": "mass of the upper plate",
    "Ixx": "principal moment of inertia about x",
    "Iyy": "principal moment of inertia about y",
    "Izz": "principal moment of inertia about z",
    "ks": "axial (z) stiffness of each suspension spring",
    "kt": "total transverse stiffness of the suspension (x and y each)",
    "kr": "total torsional stiffness of the suspension about z",
    "d1": "damping of x",
    "d2": "damping of y",
    "d3": "damping of z",
    "d4": "damping of phi_x",
    "d5": "damping of phi_y",
    "d6": "damping of phi_z",
}


# --------------------------------------------------------------------------- expressions
_ALLOWED_BINOPS = {ast.Add: float.__add__, ast.Sub: float.__sub__,
                   ast.Mult: float.__mul__, ast.Div: float.__truediv__}


def _evaluate(expr: str | float | int, lengths: Mapping[str, float]) -> float:
    """Evaluate a coordinate: a number or an arithmetic expression of named lengths."""
    if isinstance(expr, bool):
        raise ValueError(f"expected a number or an expression, got {expr!r}")
    if isinstance(expr, (int, float)):
        return float(expr)
    if not isinstance(expr, str):
        raise ValueError(f"expected a number or an expression, got {expr!r}")
    try:
        tree = ast.parse(expr, mode="eval")
    except SyntaxError:
        raise ValueError(f"cannot parse expression {expr!r}") from None

    def walk(node: ast.AST) -> float:
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool):
            return float(node.value)
        if isinstance(node, ast.Name):
            if node.id not in lengths:
                raise ValueError(f"unknown length {node.id!r} in {expr!r} "
                                 f"(known: {', '.join(sorted(lengths)) or 'none'})")
            return float(lengths[node.id])
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            value = walk(node.operand)
            return -value if isinstance(node.op, ast.USub) else value
        if isinstance(node, ast.BinOp) and type(node.op) in _ALLOWED_BINOPS:
            left, right = walk(node.left), walk(node.right)
            if isinstance(node.op, ast.Div) and right == 0.0:
                raise ValueError(f"division by zero in {expr!r}")
            return _ALLOWED_BINOPS[type(node.op)](left, right)
        raise ValueError(f"only numbers, length names and + - * / are allowed in {expr!r}")

    return walk(tree)


Coordinate = str | float


# --------------------------------------------------------------------------- data objects
@dataclass(frozen=True)
class Inertia:
    """Rigid-body inertia of the upper plate about its centre of mass (principal axes)."""

    m: float  # kg
    Ixx: float  # kg m^2
    Iyy: float  # kg m^2
    Izz: float  # kg m^2


@dataclass(frozen=True)
class Suspension:
    """Four (or any number of) springs; the stiffnesses are Table 1's.

    Each spring has the axial stiffness ``ks`` (N/m) in z, ``kt / n`` (N/m) in x and
    in y, and ``kr / n`` (N m/rad) about z, where n is the number of springs.
    """

    ks: float
    kt: float
    kr: float
    spring_names: tuple[str, ...]
    spring_positions: tuple[tuple[Coordinate, Coordinate, Coordinate], ...]


@dataclass(frozen=True)
class Actuator:
    """Electrodynamic actuator: force ``e * v`` (N) along ``direction`` at ``position``."""

    name: str
    position: tuple[Coordinate, Coordinate, Coordinate]
    direction: tuple[float, float, float]
    e: float  # N/V


@dataclass(frozen=True)
class Accelerometer:
    """Built-in accelerometer reading the acceleration along ``direction`` (m/s^2)."""

    name: str
    position: tuple[Coordinate, Coordinate, Coordinate]
    direction: tuple[float, float, float]
    at_actuator: str | None = None


@dataclass(frozen=True)
class MeasurementPoint:
    """A named point of the upper plate where an external sensor may be placed."""

    name: str
    position: tuple[Coordinate, Coordinate, Coordinate]


@dataclass(frozen=True)
class TableDescription:
    """A validated table description. Build with :func:`load_table` or
    :func:`table_from_dict`; change parameters with :meth:`with_parameters`."""

    name: str
    description: str
    inertia: Inertia
    lengths: Mapping[str, float]
    suspension: Suspension
    damping: tuple[float, float, float, float, float, float]
    actuators: tuple[Actuator, ...]
    accelerometers: tuple[Accelerometer, ...]
    points: tuple[MeasurementPoint, ...]
    extra: Mapping[str, Any] = field(default_factory=dict, compare=False)

    # -- geometry ----------------------------------------------------------------------
    def position(self, coords: Sequence[Coordinate]) -> np.ndarray:
        """Evaluate a position (numbers or length expressions) to metres."""
        return np.array([_evaluate(c, self.lengths) for c in coords], dtype=float)

    @property
    def actuator_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.actuators)

    @property
    def accelerometer_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.accelerometers)

    @property
    def point_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.points)

    def point_position(self, name: str) -> np.ndarray:
        """Position (m) of a measurement point, accelerometer or actuator by name."""
        for group in (self.points, self.accelerometers, self.actuators):
            for item in group:
                if item.name == name:
                    return self.position(item.position)
        known = self.point_names + self.accelerometer_names + self.actuator_names
        raise KeyError(f"unknown point {name!r} (known: {', '.join(known)})")

    # -- flat parameters ---------------------------------------------------------------
    def parameters(self) -> dict[str, float]:
        """All scalar parameters by their Table 1 names (SI units)."""
        p = {"m": self.inertia.m, "Ixx": self.inertia.Ixx, "Iyy": self.inertia.Iyy,
             "Izz": self.inertia.Izz}
        p.update({k: float(v) for k, v in self.lengths.items()})
        p.update({"ks": self.suspension.ks, "kt": self.suspension.kt, "kr": self.suspension.kr})
        p.update(dict(zip(DAMPING_NAMES, self.damping)))
        p.update({f"e{i + 1}": a.e for i, a in enumerate(self.actuators)})
        return p

    def parameter_unit(self, name: str) -> str:
        if name in PARAMETER_UNITS:
            return PARAMETER_UNITS[name]
        if name in self.lengths:
            return "m"
        if name.startswith("e") and name[1:].isdigit():
            return "N/V"
        raise KeyError(name)

    def parameter_description(self, name: str) -> str:
        if name in PARAMETER_DESCRIPTIONS:
            return PARAMETER_DESCRIPTIONS[name]
        if name in self.lengths:
            return f"length {name}"
        if name.startswith("e") and name[1:].isdigit():
            i = int(name[1:]) - 1
            return f"force constant of actuator {self.actuators[i].name}"
        raise KeyError(name)

    def with_parameters(self, values: Mapping[str, float] | None = None, /,
                        **kwargs: float) -> "TableDescription":
        """A copy with some flat parameters changed; validated like a loaded file."""
        changes = dict(values or {}, **kwargs)
        known = self.parameters()
        unknown = [k for k in changes if k not in known]
        if unknown:
            raise TableError([(k, f"unknown parameter (known: {', '.join(known)})")
                              for k in unknown], source=self.name)
        inertia = replace(self.inertia, **{k: float(v) for k, v in changes.items()
                                           if k in ("m", "Ixx", "Iyy", "Izz")})
        lengths = {k: float(changes.get(k, v)) for k, v in self.lengths.items()}
        suspension = replace(self.suspension, **{k: float(v) for k, v in changes.items()
                                                 if k in ("ks", "kt", "kr")})
        damping = tuple(float(changes.get(n, d)) for n, d in zip(DAMPING_NAMES, self.damping))
        actuators = tuple(replace(a, e=float(changes.get(f"e{i + 1}", a.e)))
                          for i, a in enumerate(self.actuators))
        new = replace(self, inertia=inertia, lengths=lengths, suspension=suspension,
                      damping=damping, actuators=actuators)
        problems = _check_values(new)
        if problems:
            raise TableError(problems, source=self.name)
        return new

    def to_dict(self) -> dict[str, Any]:
        """The description as plain data (the TOML layout)."""
        return {
            "format": FORMAT,
            "name": self.name,
            "description": self.description,
            "inertia": {"m": self.inertia.m, "Ixx": self.inertia.Ixx,
                        "Iyy": self.inertia.Iyy, "Izz": self.inertia.Izz},
            "lengths": dict(self.lengths),
            "suspension": {
                "ks": self.suspension.ks, "kt": self.suspension.kt, "kr": self.suspension.kr,
                "springs": [{"name": n, "position": list(p)} for n, p in
                            zip(self.suspension.spring_names, self.suspension.spring_positions)],
            },
            "damping": dict(zip(DAMPING_NAMES, self.damping)),
            "actuator": [{"name": a.name, "position": list(a.position),
                          "direction": list(a.direction), "e": a.e} for a in self.actuators],
            "accelerometer": [
                ({"name": s.name, "at_actuator": s.at_actuator} if s.at_actuator else
                 {"name": s.name, "position": list(s.position), "direction": list(s.direction)})
                for s in self.accelerometers],
            "point": [{"name": p.name, "position": list(p.position)} for p in self.points],
            **dict(self.extra),
        }


# --------------------------------------------------------------------------- parsing
class _MissingSection(dict):
    """An absent section: already reported once, so its fields are not reported again."""


_MISSING = _MissingSection()


class _Collector:
    def __init__(self) -> None:
        self.problems: list[tuple[str, str]] = []

    def add(self, fld: str, msg: str) -> None:
        self.problems.append((fld, msg))

    def number(self, data: Mapping[str, Any], key: str, fld: str, positive: bool = True,
               nonnegative: bool = False) -> float:
        if data is _MISSING:
            return math.nan
        if key not in data:
            self.add(fld, "missing field")
            return math.nan
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.add(fld, f"must be a number, got {value!r}")
            return math.nan
        value = float(value)
        if not math.isfinite(value):
            self.add(fld, f"must be finite, got {value!r}")
        elif positive and value <= 0.0:
            self.add(fld, f"must be positive, got {value!r}")
        elif nonnegative and value < 0.0:
            self.add(fld, f"must not be negative, got {value!r}")
        return value

    def table(self, data: Mapping[str, Any], key: str, fld: str) -> Mapping[str, Any]:
        value = data.get(key)
        if value is None:
            self.add(fld, "missing section")
            return _MISSING
        if not isinstance(value, Mapping):
            self.add(fld, f"must be a table, got {type(value).__name__}")
            return _MISSING
        return value

    def name(self, data: Mapping[str, Any], fld: str) -> str:
        value = data.get("name")
        if not isinstance(value, str) or not value.strip():
            self.add(f"{fld}.name", "missing or empty name")
            return f"<{fld}>"
        return value

    def named_entries(self, entries, kind: str) -> Iterator[tuple[str, str, Mapping[str, Any]]]:
        """``(name, field, entry)`` of each ``[[kind]]`` table, ``field`` being
        ``kind[i] (name)``; an entry that is not a table is reported and skipped."""
        for i, entry in enumerate(entries):
            if not isinstance(entry, Mapping):
                self.add(f"{kind}[{i}]", "must be a table")
                continue
            nm = self.name(entry, f"{kind}[{i}]")
            yield nm, f"{kind}[{i}] ({nm})", entry

    def vector(self, data: Mapping[str, Any], key: str, fld: str, lengths: Mapping[str, float],
               unit: bool = False) -> tuple:
        """A 3-vector: coordinates (numbers or length expressions) or a unit direction."""
        if key not in data:
            self.add(f"{fld}.{key}", "missing field")
            return (0.0, 0.0, 1.0) if unit else (0.0, 0.0, 0.0)
        value = data[key]
        if not isinstance(value, (list, tuple)) or len(value) != 3:
            self.add(f"{fld}.{key}", f"must be a list of 3 {'numbers' if unit else 'coordinates'}, "
                     f"got {value!r}")
            return (0.0, 0.0, 1.0) if unit else (0.0, 0.0, 0.0)
        if unit:
            if not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in value):
                self.add(f"{fld}.{key}", f"a direction must be 3 numbers, got {value!r}")
                return (0.0, 0.0, 1.0)
            norm = math.sqrt(sum(float(c) ** 2 for c in value))
            if norm == 0.0:
                self.add(f"{fld}.{key}", "zero direction vector")
            elif not math.isfinite(norm) or abs(norm - 1.0) > 1e-6:
                self.add(f"{fld}.{key}", f"direction must be a unit vector (|n| = {norm:.6g})")
            return tuple(float(c) for c in value)
        out: list[Coordinate] = []
        for i, c in enumerate(value):
            try:
                if not math.isfinite(_evaluate(c, lengths)):
                    raise ValueError(f"not finite: {c!r}")
                out.append(float(c) if isinstance(c, (int, float)) else c)
            except ValueError as exc:
                self.add(f"{fld}.{key}[{i}]", str(exc))
                out.append(0.0)
        return tuple(out)


def table_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> TableDescription:
    """Build and validate a :class:`TableDescription` from plain data.

    Raises :class:`TableError` listing every problem found, each with its field.
    """
    col = _Collector()
    if not isinstance(data, Mapping):
        raise TableError([("<root>", "a table description must be a TOML table")], source)
    fmt = data.get("format", FORMAT)
    if fmt != FORMAT:
        col.add("format", f"unsupported format {fmt!r} (expected {FORMAT!r})")
    name = data.get("name", "table")
    if not isinstance(name, str):
        col.add("name", "must be a string")
        name = "table"
    description = str(data.get("description", ""))

    sec = col.table(data, "inertia", "inertia")
    inertia = Inertia(*(col.number(sec, k, f"inertia.{k}") for k in ("m", "Ixx", "Iyy", "Izz")))

    sec = col.table(data, "lengths", "lengths")
    lengths: dict[str, float] = {}
    for k, v in sec.items():
        if not k.isidentifier():
            col.add(f"lengths.{k}", "a length name must be an identifier")
            continue
        lengths[k] = col.number(sec, k, f"lengths.{k}", positive=False)

    suspension = _suspension(col, data, lengths)

    sec = col.table(data, "damping", "damping")
    damping = tuple(col.number(sec, k, f"damping.{k}", positive=False, nonnegative=True)
                    for k in DAMPING_NAMES)

    actuators, sensors, points = _placed_parts(col, data, lengths)

    seen: dict[str, str] = {}
    springs = [MeasurementPoint(n, (0, 0, 0)) for n in suspension.spring_names]
    for kind, items in (("actuator", actuators), ("accelerometer", sensors), ("point", points),
                        ("suspension.springs", springs)):
        for item in items:
            if item.name in seen:
                col.add(f"{kind} ({item.name})", f"duplicate name (also a {seen[item.name]})")
            seen[item.name] = kind

    known = {"format", "name", "description", "inertia", "lengths", "suspension", "damping",
             "actuator", "accelerometer", "point"}
    extra = {k: v for k, v in data.items() if k not in known}
    if col.problems:
        raise TableError(col.problems, source)
    table = TableDescription(name, description, inertia, lengths, suspension, damping,  # type: ignore[arg-type]
                             tuple(actuators), tuple(sensors), tuple(points), extra)
    problems = _check_values(table)
    if problems:
        raise TableError(problems, source)
    return table


def _suspension(col: _Collector, data: Mapping[str, Any], lengths: Mapping[str, float]) -> Suspension:
    sec = col.table(data, "suspension", "suspension")
    ks = col.number(sec, "ks", "suspension.ks")
    kt = col.number(sec, "kt", "suspension.kt", positive=False, nonnegative=True)
    kr = col.number(sec, "kr", "suspension.kr", positive=False, nonnegative=True)
    springs = sec.get("springs")
    spring_names: list[str] = []
    spring_positions: list[tuple] = []
    if not isinstance(springs, list) or not springs:
        if sec:
            col.add("suspension.springs", "missing or empty list of springs")
    else:
        for i, s in enumerate(springs):
            fld = f"suspension.springs[{i}]"
            if not isinstance(s, Mapping):
                col.add(fld, "must be a table with name and position")
                continue
            spring_names.append(col.name(s, fld))
            spring_positions.append(col.vector(s, "position", fld, lengths))
    return Suspension(ks, kt, kr, tuple(spring_names), tuple(spring_positions))


def _placed_parts(col: _Collector, data: Mapping[str, Any], lengths: Mapping[str, float]):
    """The ``[[actuator]]``, ``[[accelerometer]]`` and ``[[point]]`` entries (an
    accelerometer ``at_actuator`` takes that actuator's position and direction)."""
    actuators: list[Actuator] = []
    raw = data.get("actuator")
    if not isinstance(raw, list) or not raw:
        col.add("actuator", "missing: at least one [[actuator]] is needed")
        raw = []
    for nm, fld, a in col.named_entries(raw, "actuator"):
        pos = col.vector(a, "position", fld, lengths)
        direction = col.vector(a, "direction", fld, lengths, unit=True)
        e = col.number(a, "e", f"{fld}.e")
        actuators.append(Actuator(nm, pos, direction, e))
    by_name = {a.name: a for a in actuators}

    sensors: list[Accelerometer] = []
    for nm, fld, s in col.named_entries(data.get("accelerometer", []) or [], "accelerometer"):
        at = s.get("at_actuator")
        if at is not None:
            if at not in by_name:
                col.add(f"{fld}.at_actuator",
                        f"unknown actuator {at!r} (known: {', '.join(by_name) or 'none'})")
                sensors.append(Accelerometer(nm, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), None))
            else:
                sensors.append(Accelerometer(nm, by_name[at].position, by_name[at].direction, at))
        else:
            pos = col.vector(s, "position", fld, lengths)
            direction = col.vector(s, "direction", fld, lengths, unit=True)
            sensors.append(Accelerometer(nm, pos, direction))

    points: list[MeasurementPoint] = []
    for nm, fld, p in col.named_entries(data.get("point", []) or [], "point"):
        points.append(MeasurementPoint(nm, col.vector(p, "position", fld, lengths)))
    return actuators, sensors, points


def _check_values(table: TableDescription) -> list[tuple[str, str]]:
    """Physical checks on a structurally complete table (also after parameter changes)."""
    problems: list[tuple[str, str]] = []
    params = table.parameters()
    for k in ("m", "Ixx", "Iyy", "Izz", "ks"):
        v = params[k]
        if not (math.isfinite(v) and v > 0.0):
            section = "inertia" if k in ("m", "Ixx", "Iyy", "Izz") else "suspension"
            problems.append((f"{section}.{k}", f"must be positive and finite, got {v!r}"))
    for k in ("kt", "kr", *DAMPING_NAMES):
        v = params[k]
        if not (math.isfinite(v) and v >= 0.0):
            section = "suspension" if k in ("kt", "kr") else "damping"
            problems.append((f"{section}.{k}", f"must be non-negative and finite, got {v!r}"))
    for i, a in enumerate(table.actuators):
        if not (math.isfinite(a.e) and a.e > 0.0):
            problems.append((f"actuator[{i}] ({a.name}).e", f"must be positive and finite, got {a.e!r}"))
    for k, v in table.lengths.items():
        if not math.isfinite(v):
            problems.append((f"lengths.{k}", f"must be finite, got {v!r}"))
    if problems:
        return problems
    # Singular stiffness: a rigid-body motion that no spring resists.
    K = stiffness_matrix(table)
    eig = np.linalg.eigvalsh(0.5 * (K + K.T))
    if eig.min() <= 1e-9 * max(eig.max(), 1.0):
        coords = ("x", "y", "z", "phi_x", "phi_y", "phi_z")
        _, vecs = np.linalg.eigh(K)
        free = vecs[:, 0]
        dominant = coords[int(np.argmax(np.abs(free)))]
        problems.append(("suspension", "singular stiffness matrix: the springs do not restrain "
                         f"every rigid-body motion (free motion mostly along {dominant}); "
                         "check ks, kt, kr and the spring positions"))
    return problems


# --------------------------------------------------------------------------- files
def load_table(path: str | Path | None = None) -> TableDescription:
    """Load a table description from a TOML file; ``None`` gives the reference table."""
    if path is None:
        return reference_table()
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise TableError([("<file>", f"cannot read: {exc.strerror}")], str(path)) from None
    except UnicodeDecodeError as exc:
        raise TableError([("<file>", f"not a text (UTF-8) file: byte 0x{exc.object[exc.start]:02x} "
                                     f"at offset {exc.start} (a binary file given as a table?)")],
                         str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TableError([("<file>", f"not valid TOML: {exc}")], str(path)) from None
    return table_from_dict(data, source=str(path))


def reference_table() -> TableDescription:
    """The project's reference table (the seed paper's, with the reference geometry)."""
    text = resources.files(__package__).joinpath("data", "reference_table.toml").read_text("utf-8")
    return table_from_dict(tomllib.loads(text), source="reference_table.toml")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def table_to_toml(table: TableDescription) -> str:
    """The description as TOML text that :func:`load_table` reads back unchanged."""
    d = table.to_dict()
    out = [f"format = {_toml_value(d['format'])}", f"name = {_toml_value(d['name'])}",
           f"description = {_toml_value(d['description'])}"]
    for k, v in d.items():
        if k in ("format", "name", "description", "inertia", "lengths", "suspension",
                 "damping", "actuator", "accelerometer", "point") or isinstance(v, Mapping):
            continue
        out.append(f"{k} = {_toml_value(v)}")
    for section in ("inertia", "lengths", "damping"):
        out += ["", f"[{section}]"] + [f"{k} = {_toml_value(v)}" for k, v in d[section].items()]
    s = d["suspension"]
    out += ["", "[suspension]", f"ks = {_toml_value(s['ks'])}", f"kt = {_toml_value(s['kt'])}",
            f"kr = {_toml_value(s['kr'])}", "springs = ["]
    out += [f"    {_toml_value(sp)}," for sp in s["springs"]] + ["]"]
    for group in ("actuator", "accelerometer", "point"):
        for item in d[group]:
            out += ["", f"[[{group}]]"] + [f"{k} = {_toml_value(v)}" for k, v in item.items()]
    for k, v in d.items():
        if isinstance(v, Mapping) and k not in ("inertia", "lengths", "suspension", "damping"):
            out += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(out) + "\n"


def save_table(table: TableDescription, path: str | Path) -> Path:
    """Write the description to a TOML file (atomically) and return its path."""
    return atomic_write_text(path, table_to_toml(table))
