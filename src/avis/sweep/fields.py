"""Checks of the fields of a sweep file's TOML tables, shared by :mod:`.spec` and
:mod:`.studies`.

Each check appends ``(field, message)`` to ``problems`` instead of raising and returns a
usable default, so that one :class:`~avis.sweep.spec.SweepSpecError` lists every problem.
"""

from __future__ import annotations

from typing import Any, Iterator, Mapping, Sequence

__all__ = ["unknown", "band", "array_of_tables", "table_entries"]


def unknown(section: Mapping, known: Sequence[str], where: str, problems: list) -> None:
    """A problem for every key of ``section`` that is not in ``known``."""
    for key in section:
        if key not in known:
            problems.append((f"{where}.{key}", f"unknown field (known: {', '.join(known)})"))


def band(section: Mapping, key: str, where: str, default: tuple[float, float] | None,
         problems: list) -> tuple[float, float] | None:
    """``section[key]`` as a frequency band ``(f_lo, f_hi)`` in Hz, 0 < f_lo < f_hi;
    ``default`` when it is absent (None stays None) or bad."""
    value = section.get(key, None if default is None else list(default))
    if value is None:
        return None
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
            or not 0 < value[0] < value[1]):
        problems.append((f"{where}.{key}", f"{value!r} must be [f_lo, f_hi] in Hz, 0 < f_lo < f_hi"))
        return default
    return float(value[0]), float(value[1])


def array_of_tables(entries: Any, what: str, problems: list) -> list:
    """``[[what]]`` entries as a list (one table alone counts as one entry); [] and a
    problem when they are not tables."""
    if isinstance(entries, dict):
        return [entries]
    if not isinstance(entries, list):
        problems.append((what, f"must be an array of tables ([[{what}]])"))
        return []
    return entries


def table_entries(entries: Any, what: str, problems: list, expected: str, *,
                  empty_ok: bool = True) -> Iterator[tuple[str, dict]]:
    """``(where, entry)`` of each ``[[what]]`` table, ``where`` being ``what[i]``; an entry
    that is not a table (or is empty, unless ``empty_ok``) is skipped with the problem
    ``must be <expected>``."""
    for i, entry in enumerate(array_of_tables(entries, what, problems)):
        where = f"{what}[{i}]"
        if not isinstance(entry, dict) or not (empty_ok or entry):
            problems.append((where, f"must be {expected}"))
            continue
        yield where, entry
