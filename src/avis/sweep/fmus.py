"""The FMUs of a sweep: given in the spec, or built once and kept in DIR/fmus.

Every run of a sweep reuses ONE plant FMU and (unless passive) ONE controller FMU; the
runs differ only in parameter values. A built FMU is not byte-for-byte reproducible (its
zip holds file times), and a run's key includes the FMUs' SHA-256, so DIR/fmus keeps the
FMUs a sweep built with the *recipe* they came from (the table's text, the nominal
design's parameters and data, and a hash of the avis sources that go into an FMU): a
resumed sweep reuses them while the recipe is unchanged and rebuilds them otherwise.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from avis import build_scripts, controllers, fmu_src, physics
from avis.build_scripts.build_plant import build_plant_fmu, source_hash
from avis.controllers.build import build_controller_fmu, controller_spec

from .designs import nominal_design
from .spec import CosimSetup

__all__ = ["FmuSet", "prepare_fmus"]

_STAMP = "fmus.json"


@dataclass(frozen=True)
class FmuSet:
    """The FMUs' bytes (what travels to the workers), files and SHA-256."""

    plant: bytes
    plant_path: Path
    controller: bytes | None
    controller_path: Path | None

    @property
    def sha256(self) -> dict[str, str | None]:
        return {"plant": hashlib.sha256(self.plant).hexdigest(),
                "controller": (None if self.controller is None
                               else hashlib.sha256(self.controller).hexdigest())}


def _sources_hash() -> str:
    """Hash of the avis packages whose files end up in an FMU or shape how it is built."""

    parts = [source_hash(Path(m.__file__).parent) for m in (physics, fmu_src, build_scripts,
                                                             controllers)]
    return "-".join(parts)


def _plant_recipe(setup: CosimSetup) -> str:
    text = json.dumps({"table_text": setup.table_text, "sources": _sources_hash()},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _controller_recipe(setup: CosimSetup, design) -> str:
    spec = controller_spec(design)
    data = {k: [str(np.asarray(v).dtype), list(np.asarray(v).shape),
                hashlib.sha256(np.ascontiguousarray(np.asarray(v)).tobytes()).hexdigest()]
            for k, v in sorted(spec.data.items())}
    text = json.dumps({"kind": spec.kind, "model_name": spec.model_name,
                       "inputs": spec.inputs, "outputs": spec.outputs,
                       "parameters": spec.parameters, "values": spec.parameter_values,
                       "data": data, "sources": _sources_hash()}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _read_stamp(folder: Path) -> dict[str, Any]:
    try:
        return json.loads((folder / _STAMP).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return {}


def _reusable(folder: Path, stamp: dict, role: str, recipe: str) -> Path | None:
    entry = stamp.get(role) or {}
    path = folder / str(entry.get("file", ""))
    if entry.get("recipe") != recipe or not path.is_file():
        return None
    if hashlib.sha256(path.read_bytes()).hexdigest() != entry.get("sha256"):
        return None
    return path


def prepare_fmus(setup: CosimSetup, folder: str | Path,
                 say: Callable[[str], None] = lambda _m: None) -> FmuSet:
    """The plant and controller FMUs of ``setup``: the spec's own files when it names
    them, else those in ``folder`` when their recipe still holds, else built there."""

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    stamp = _read_stamp(folder)
    changed = False

    if setup.plant_fmu is not None:
        plant_path = Path(setup.plant_fmu)
    else:
        recipe = _plant_recipe(setup)
        plant_path = _reusable(folder, stamp, "plant", recipe)
        if plant_path is None:
            say(f"building the plant FMU in {folder}")
            plant_path = build_plant_fmu(_table_file(setup, folder), folder / "IsolationTable.fmu")
            stamp["plant"] = {"recipe": recipe, "file": plant_path.name,
                              "sha256": hashlib.sha256(plant_path.read_bytes()).hexdigest()}
            changed = True
    controller_path = None
    if setup.controller != "passive":
        if setup.controller_fmu is not None:
            controller_path = Path(setup.controller_fmu)
        else:
            design = nominal_design(setup.table_text, setup.controller, dict(setup.design))
            recipe = _controller_recipe(setup, design)
            controller_path = _reusable(folder, stamp, "controller", recipe)
            if controller_path is None:
                say(f"building the {setup.controller} controller FMU in {folder}")
                controller_path = build_controller_fmu(
                    design, folder / f"{setup.controller.capitalize()}Controller.fmu")
                stamp["controller"] = {
                    "recipe": recipe, "file": controller_path.name,
                    "sha256": hashlib.sha256(controller_path.read_bytes()).hexdigest()}
                changed = True
    if changed:
        tmp = folder / (_STAMP + ".part")
        tmp.write_text(json.dumps(stamp, indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, folder / _STAMP)
    return FmuSet(plant_path.read_bytes(), plant_path,
                  None if controller_path is None else controller_path.read_bytes(),
                  controller_path)


def _table_file(setup: CosimSetup, folder: Path) -> Path | None:
    if setup.table_source == "reference":
        return None
    path = folder / "table.toml"
    path.write_text(setup.table_text, encoding="utf-8")
    return path
