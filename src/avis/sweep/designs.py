"""What a run starts from: its table description (sent as TOML text) and the controller
design on the nominal table, both cached per process (every run of a sweep shares them)."""

from __future__ import annotations

import functools
import json
import tomllib
from typing import Mapping

from avis.controllers.design import mimo_design, passive_design, siso_design
from avis.physics import TableModel, table_from_dict

__all__ = ["table_from_text", "nominal_design"]


@functools.lru_cache(maxsize=16)
def table_from_text(table_text: str):
    """The table description of a TOML text (what a task carries instead of a file; cached
    per process: every run of a sweep shares it)."""

    return table_from_dict(tomllib.loads(table_text), source="sweep table")


@functools.lru_cache(maxsize=64)
def _design_cached(table_text: str, controller: str, options_json: str):
    model = TableModel(table_from_text(table_text))
    options = json.loads(options_json)
    if controller == "passive":
        return passive_design(model)
    if controller == "siso":
        return siso_design(model, **options)
    if controller == "mimo":
        return mimo_design(model, **options)
    raise ValueError(f"unknown controller {controller!r}")


def nominal_design(table_text: str, controller: str, options: Mapping[str, float]):
    """The controller design on the nominal table (the table of the spec, not a run's
    drawn plant): what the controller FMU is built from and what its gains come from."""
    return _design_cached(table_text, controller, json.dumps(dict(options), sort_keys=True))
