"""Build the plant FMU (dist/IsolationTable.fmu) from a table description.

Two backends make the same FMU interface (docs/interfaces.md):

* ``native`` (the default): generated C over one C runtime (:mod:`.native`), FMI 2.0 or
  3.0, binaries for linux (and Windows and macOS when ziglang is installed); it loads in
  any FMI host, without Python. Parameters on which the model does not depend affinely
  (the reference table's L1, L2, L3) are structural: fixed at build time.
* ``pythonfmu``: FMI 2.0 only, the Python slave fmu_src/isolation_table.py; every
  parameter settable; the host process must provide Python with numpy and scipy. Its
  resources hold a copy of the physics core under a name that carries a hash of its
  source (``avis_physics_<8 hex>``), the slave module under a hashed name too
  (``avis_isolation_table_<8 hex>``), pythonfmu itself and the table description
  (``table.toml``). Several pythonfmu FMUs in one process share one interpreter and one
  ``sys.modules``; hashed names mean two FMUs only ever share a module when its source
  is byte-for-byte the same.

Usage: ``python -m avis.build_scripts.build_plant [--table FILE] [--out PATH]
[--backend native|pythonfmu] [--fmi-version 2|3]``.
"""

from __future__ import annotations

import argparse
import hashlib
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Sequence

from avis import physics
from avis.errors import InputError
from avis.fmu_src import isolation_table
from avis.physics import TableError
from avis.physics.effects import EffectError
from avis.physics.files import atomic_write
from avis.physics.plant_interface import PlantInterface, plant_variables

from .model_description import finalize_model_description
from .native import build_native_fmu, plant_spec
from .pythonfmu_build import build_with_pythonfmu

__all__ = ["build_plant_fmu", "source_hash", "stage_slave_module", "stage_plant_sources", "PLANT_MODEL_NAME",
           "BACKENDS", "default_plant_path", "main"]

PLANT_MODEL_NAME = "IsolationTable"
BACKENDS = ("native", "pythonfmu")
_PHYSICS_LINE = re.compile(r'^PHYSICS_PACKAGE = "avis\.physics".*$', re.MULTILINE)


def source_hash(root: Path, extra: bytes = b"") -> str:
    """8 hex digits of the SHA-256 of every file under ``root`` (names and bytes,
    ``__pycache__`` excluded) and ``extra``."""
    digest = hashlib.sha256(extra)
    files = sorted(p for p in Path(root).rglob("*")
                   if p.is_file() and "__pycache__" not in p.parts)
    for p in files:
        digest.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes() + b"\0")
    return digest.hexdigest()[:8]


def stage_slave_module(staging: Path, template: Path, prefix: str,
                       rewrites: Sequence[tuple[re.Pattern, str, str]]) -> Path:
    """Write the pythonfmu slave module ``template`` into ``staging`` as
    ``<prefix>_<8 hex>.py`` (the hash of the written source), after replacing exactly one
    line per ``(pattern, new line, what the line is)`` of ``rewrites``."""
    source = template.read_text(encoding="utf-8")
    for pattern, line, what in rewrites:
        source, count = pattern.subn(line, source)
        if count != 1:
            raise RuntimeError(f"{template}: expected one line {what} to rewrite")
    script = staging / f"{prefix}_{hashlib.sha256(source.encode()).hexdigest()[:8]}.py"
    script.write_text(source, encoding="utf-8")
    return script


def stage_plant_sources(staging: Path, table_text: str) -> tuple[Path, list[Path]]:
    """Write the slave module, the embedded physics package and the table into
    ``staging``; return the slave script and the other project files."""

    physics_dir = Path(physics.__file__).parent
    package = f"avis_physics_{source_hash(physics_dir)}"
    shutil.copytree(physics_dir, staging / package,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))

    script = stage_slave_module(
        staging, Path(isolation_table.__file__), "avis_isolation_table",
        [(_PHYSICS_LINE, f'PHYSICS_PACKAGE = "{package}"  # embedded copy of avis.physics',
          'PHYSICS_PACKAGE = "avis.physics"')])

    table_file = staging / isolation_table.TABLE_RESOURCE
    table_file.write_text(table_text, encoding="utf-8")
    return script, [staging / package, table_file]


def default_plant_path(fmi_version: int = 2) -> Path:
    """dist/IsolationTable.fmu (FMI 2) or dist/IsolationTable_fmi3.fmu (FMI 3)."""
    return Path("dist") / (f"{PLANT_MODEL_NAME}.fmu" if fmi_version == 2
                           else f"{PLANT_MODEL_NAME}_fmi3.fmu")


def build_plant_fmu(table_path: str | Path | None = None,
                    dest: str | Path | None = None, *, backend: str = "native",
                    fmi_version: int = 2, cross: bool | None = None) -> Path:
    """Build the plant FMU for a table description (``None``: the reference table).

    The description is validated first (:class:`avis.physics.TableError` lists every
    problem); its ``[[effect]]`` entries too (:class:`avis.physics.effects.EffectError`),
    and the FMU then models them (docs/effects.md). ``dest`` defaults to
    :func:`default_plant_path`. ``backend`` is ``native`` (generated C, FMI 2 or 3;
    ``cross``: also Windows and macOS binaries, default when ziglang is installed) or
    ``pythonfmu`` (FMI 2 only). Either FMU passes fmpy's validator. Returns the path of
    the written .fmu; :func:`avis.build_scripts.native.fmu_platforms` lists its binaries.
    """

    if backend not in BACKENDS:
        raise InputError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if fmi_version not in (2, 3):
        raise InputError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    if backend == "pythonfmu" and fmi_version != 2:
        raise InputError("the pythonfmu backend builds FMI 2.0 only; use --backend native "
                         "for FMI 3.0")
    dest = default_plant_path(fmi_version) if dest is None else Path(dest)
    if backend == "native":
        return _build_native(table_path, dest, fmi_version, cross)
    return _build_pythonfmu(table_path, dest)


def _load(table_path):
    if table_path is None:
        return physics.reference_table()
    return physics.load_table(table_path)


def _build_native(table_path, dest: Path, fmi_version: int, cross: bool | None) -> Path:
    table = _load(table_path)
    PlantInterface(table).model()  # every [[effect]] and model problem, before building
    if dest.suffix != ".fmu":
        raise ValueError(f"dest must be a .fmu file path, got {str(dest)!r}")
    # the description it was built from travels with the FMU (resources/table.toml, as in
    # the pythonfmu FMU): avis measure and check-controller read it; the binary does not
    text = (physics.table_to_toml(table) if table_path is None
            else Path(table_path).read_text(encoding="utf-8"))
    return build_native_fmu(plant_spec(table, PLANT_MODEL_NAME), dest,
                            fmi_version=fmi_version, cross=cross,
                            resources={"table.toml": text.encode("utf-8")}).path


def _build_pythonfmu(table_path, dest: Path) -> Path:
    if table_path is None:
        table = physics.reference_table()
        table_text = physics.table_to_toml(table)
    else:
        table = physics.load_table(table_path)
        table_text = Path(table_path).read_text(encoding="utf-8")
    PlantInterface(table).model()  # every [[effect]] and model problem, before building
    dest = Path(dest)
    if dest.suffix != ".fmu":
        raise ValueError(f"dest must be a .fmu file path, got {str(dest)!r}")
    dest.parent.mkdir(parents=True, exist_ok=True)

    # built and finished in a temporary folder, then renamed into place: a failed or
    # concurrent build never leaves a broken FMU at dest
    with tempfile.TemporaryDirectory(prefix="avis_plant_") as tmp:
        staging = Path(tmp) / "staging"
        staging.mkdir()
        script, project_files = stage_plant_sources(staging, table_text)
        fmu = build_with_pythonfmu(script, Path(tmp) / dest.name, project_files,
                                   ("avis_isolation_table_", "avis_physics_"))
        variables = plant_variables(table)
        finalize_model_description(
            fmu,
            # "1" marks a dimensionless effect parameter: no unit attribute.
            units={v.name: v.unit for v in variables if v.unit != "1"},
            # Outputs change only in doStep, so none depends directly on an input.
            output_dependencies={v.name: () for v in variables if v.causality == "output"})
        return atomic_write(dest, lambda target: shutil.copyfile(fmu, target))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m avis.build_scripts.build_plant",
                                     description="Build the plant FMU of an isolation table.")
    parser.add_argument("--table", type=Path, default=None,
                        help="table description (TOML); default: the reference table")
    parser.add_argument("--out", type=Path, default=None,
                        help="path of the .fmu to write (default: dist/IsolationTable.fmu, "
                             "with --fmi-version 3 dist/IsolationTable_fmi3.fmu)")
    parser.add_argument("--backend", choices=BACKENDS, default="native")
    parser.add_argument("--fmi-version", type=int, choices=(2, 3), default=2)
    args = parser.parse_args(argv)

    try:
        path = build_plant_fmu(args.table, args.out, backend=args.backend,
                               fmi_version=args.fmi_version)
    except (TableError, EffectError) as exc:
        print(exc, file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
