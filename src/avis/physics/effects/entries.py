"""Effect entries: ``(Effect, {parameter: value})`` pairs as a table lists them.

The TOML form is ``[[effect]]`` tables (``{"id": ..., param: value}``); these helpers
parse them (every problem in one :class:`~avis.errors.EffectError`), write them back
into a table description and name their FMU parameters.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Iterable, Mapping, Sequence

from ..errors import EffectError
from ..table import TableDescription
from .base import Effect, resolve_effect

__all__ = ["EffectEntry", "parse_effects", "effects_to_table", "effect_parameter_names",
           "table_effects"]

EffectEntry = tuple[Effect, dict[str, Any]]


def parse_effects(effects: Iterable[Any] | None, source: str = "effects") -> list[EffectEntry]:
    """Normalise effect specifications: ``(id_or_Effect, {param: value})``,
    ``{"id": ..., param: value}`` (the TOML form), an id string or an Effect. Every
    problem of every entry is reported in one :class:`EffectError`."""
    out: list[EffectEntry] = []
    problems: list[tuple[str, str]] = []
    for i, entry in enumerate(effects or ()):
        where = f"{source}[{i}]"
        try:
            if isinstance(entry, Mapping):
                values = dict(entry)
                if "id" not in values:
                    raise EffectError([(where, "missing id")])
                eff = resolve_effect(values.pop("id"))
            elif isinstance(entry, (tuple, list)) and len(entry) == 2:
                eff, values = resolve_effect(entry[0]), dict(entry[1] or {})
            else:
                eff, values = resolve_effect(entry), {}
            out.append((eff, eff.resolve(values, source=f"{where} ({eff.id})")))
        except EffectError as exc:
            problems += [(f if f.startswith(source) else f"{where}.{f}", m) for f, m in exc.problems]
    if problems:
        raise EffectError(problems, source=source)
    return out


def effects_to_table(table: TableDescription, effects: Iterable[Any]) -> TableDescription:
    """A copy of ``table`` whose ``[[effect]]`` entries are ``effects`` (values as
    resolved, defaults included), ready for :func:`avis.physics.save_table`."""
    entries = [{"id": e.id, **v} for e, v in parse_effects(effects)]
    extra = {k: v for k, v in table.extra.items() if k != "effect"}
    if entries:
        extra["effect"] = entries
    return replace(table, extra=extra)


def effect_parameter_names(effects: Sequence[EffectEntry]) -> list[tuple[str, int, str]]:
    """FMU parameter names ``<effect>_<param>`` for every numeric parameter, as
    ``(name, entry index, parameter)``; a repeated effect id gets a number
    (``misalignment2_tilt_a``)."""
    seen: dict[str, int] = {}
    out = []
    for i, (eff, _) in enumerate(effects):
        seen[eff.id] = seen.get(eff.id, 0) + 1
        prefix = eff.id if seen[eff.id] == 1 else f"{eff.id}{seen[eff.id]}"
        out += [(f"{prefix}_{p.name}", i, p.name) for p in eff.parameters]
    return out


def table_effects(table: TableDescription) -> list[EffectEntry]:
    """The table's own ``[[effect]]`` entries (``table.extra["effect"]``), resolved."""
    entries = table.extra.get("effect", [])
    if isinstance(entries, Mapping):
        entries = [entries]
    return parse_effects(entries, source=f"{table.name}: effect")
