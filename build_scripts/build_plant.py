"""Build the plant FMU (dist/IsolationTable.fmu) from a table description.

The FMU is self-contained: its resources hold a copy of the physics core under a
name that carries a hash of its source (``avis_physics_<8 hex>``), the slave module
under a hashed name too (``avis_isolation_table_<8 hex>``), pythonfmu itself and the
table description (``table.toml``). Several pythonfmu FMUs in one process share one
interpreter and one ``sys.modules``; hashed names mean two FMUs only ever share a
module when its source is byte-for-byte the same.

Usage: ``python -m avis.build_scripts.build_plant [--table FILE] [--out PATH]``.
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

__all__ = ["build_plant_fmu", "source_hash", "stage_plant_sources", "PLANT_MODEL_NAME",
           "main"]

PLANT_MODEL_NAME = "IsolationTable"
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


def stage_plant_sources(staging: Path, table_text: str) -> tuple[Path, list[Path]]:
    """Write the slave module, the embedded physics package and the table into
    ``staging``; return the slave script and the other project files."""
    from avis import physics
    from avis.fmu_src import isolation_table

    physics_dir = Path(physics.__file__).parent
    package = f"avis_physics_{source_hash(physics_dir)}"
    shutil.copytree(physics_dir, staging / package,
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))

    source = Path(isolation_table.__file__).read_text(encoding="utf-8")
    source, count = _PHYSICS_LINE.subn(
        f'PHYSICS_PACKAGE = "{package}"  # embedded copy of avis.physics', source)
    if count != 1:
        raise RuntimeError("fmu_src/isolation_table.py: expected one line "
                           'PHYSICS_PACKAGE = "avis.physics" to rewrite')
    module = f"avis_isolation_table_{hashlib.sha256(source.encode()).hexdigest()[:8]}"
    script = staging / f"{module}.py"
    script.write_text(source, encoding="utf-8")

    table_file = staging / isolation_table.TABLE_RESOURCE
    table_file.write_text(table_text, encoding="utf-8")
    return script, [staging / package, table_file]


def build_plant_fmu(table_path: str | Path | None = None,
                    dest: str | Path = "dist/IsolationTable.fmu") -> Path:
    """Build the plant FMU for a table description (``None``: the reference table).

    The description is validated first (:class:`avis.physics.TableError` lists every
    problem); its ``[[effect]]`` entries too (:class:`avis.physics.effects.EffectError`),
    and the FMU then models them (see fmu_src/isolation_table.py and docs/effects.md). The modelDescription.xml is completed with units, descriptions and the
    ModelStructure (see :mod:`avis.build_scripts.model_description`) and checked
    with fmpy's validator. Returns the path of the written .fmu.
    """

    from avis import physics
    from avis.physics.plant_interface import plant_variables

    from .model_description import finalize_model_description
    from .pythonfmu_build import build_with_pythonfmu

    if table_path is None:
        table = physics.reference_table()
        table_text = physics.table_to_toml(table)
    else:
        table = physics.load_table(table_path)
        table_text = Path(table_path).read_text(encoding="utf-8")
    from avis.physics.plant_interface import PlantInterface
    PlantInterface(table).model()  # every [[effect]] and model problem, before building
    dest = Path(dest)
    if dest.suffix != ".fmu":
        raise ValueError(f"dest must be a .fmu file path, got {str(dest)!r}")
    dest.parent.mkdir(parents=True, exist_ok=True)

    with tempfile.TemporaryDirectory(prefix="avis_plant_") as tmp:
        staging = Path(tmp)
        script, project_files = stage_plant_sources(staging, table_text)
        fmu = build_with_pythonfmu(script, dest, project_files,
                                   ("avis_isolation_table_", "avis_physics_"))

    variables = plant_variables(table)
    finalize_model_description(
        fmu,
        # "1" marks a dimensionless effect parameter: no unit attribute.
        units={v.name: v.unit for v in variables if v.unit != "1"},
        # Outputs change only in doStep, so none depends directly on an input.
        output_dependencies={v.name: () for v in variables if v.causality == "output"})
    return Path(fmu)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m avis.build_scripts.build_plant",
                                     description="Build the plant FMU of an isolation table.")
    parser.add_argument("--table", type=Path, default=None,
                        help="table description (TOML); default: the reference table")
    parser.add_argument("--out", type=Path, default=Path("dist/IsolationTable.fmu"),
                        help="path of the .fmu to write (default: %(default)s)")
    args = parser.parse_args(argv)
    from avis.physics import TableError
    from avis.physics.effects import EffectError

    try:
        path = build_plant_fmu(args.table, args.out)
    except (TableError, EffectError) as exc:
        print(exc, file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
