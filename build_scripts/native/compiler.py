"""Compile a native FMU's C sources for every platform this machine can build for.

* linux x86_64 with the system C compiler (``cc``; ``$CC`` overrides it), warnings as
  errors (``-Wall -Wextra -Werror``) for avis's own code;
* when the ``ziglang`` package is installed, also Windows x86_64 and macOS x86_64 and
  aarch64, cross-compiled with ``python -m ziglang cc -target ...`` (and linux with zig
  when there is no ``cc``). FMI 2 has one macOS folder (``darwin64``): its binary is a
  universal (fat) Mach-O of both architectures, written by :func:`fat_macho`.

Platform folders: FMI 2 ``linux64``, ``win64``, ``darwin64``; FMI 3 ``x86_64-linux``,
``x86_64-windows``, ``x86_64-darwin``, ``aarch64-darwin``.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from avis.errors import BuildError

__all__ = ["Target", "TARGETS", "compile_binaries", "fat_macho", "zig_available",
           "platform_folders"]

_WARNINGS = ["-Wall", "-Wextra"]


@dataclass(frozen=True)
class Target:
    """One compilation target: its zig triple, FMI 3 platform folder and file suffix."""

    key: str            # linux, windows, macos-x86_64, macos-aarch64
    zig_triple: str
    fmi3_folder: str
    fmi2_folder: str
    suffix: str


TARGETS = (
    Target("linux", "x86_64-linux-gnu", "x86_64-linux", "linux64", ".so"),
    Target("windows", "x86_64-windows-gnu", "x86_64-windows", "win64", ".dll"),
    Target("macos-x86_64", "x86_64-macos", "x86_64-darwin", "darwin64", ".dylib"),
    Target("macos-aarch64", "aarch64-macos", "aarch64-darwin", "darwin64", ".dylib"),
)


def zig_available() -> bool:
    return importlib.util.find_spec("ziglang") is not None


def _system_cc() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def _run(cmd: Sequence[str], what: str) -> str:
    run = subprocess.run(list(cmd), capture_output=True, text=True)
    if run.returncode != 0:
        raise BuildError(f"compiling {what} failed ({' '.join(cmd[:4])} ...):\n"
                         f"{(run.stderr or run.stdout).strip()}")
    return run.stderr.strip()


def _compile(target: Target, sources: Sequence[Path], include: Path, out: Path,
             use_zig: bool) -> str:
    common = ["-shared", "-O2", "-std=c99", "-I", str(include), *_WARNINGS,
              "-o", str(out), *map(str, sources)]
    if target.key == "linux" and not use_zig:
        cc = _system_cc()
        if cc is None:
            raise BuildError("no C compiler: install one (cc) or the ziglang package")
        return _run([cc, "-fPIC", "-fvisibility=hidden", "-Werror", *common, "-lm"],
                    f"{out.name} for {target.key}")
    flags = ["-fvisibility=hidden"] if target.key != "windows" else []
    if target.key == "linux":
        flags += ["-fPIC", "-lm"]
    return _run([sys.executable, "-m", "ziglang", "cc", "-target", target.zig_triple, *flags,
                 *common], f"{out.name} for {target.key}")


def fat_macho(thin: Sequence[Path], out: Path) -> None:
    """A universal Mach-O (``lipo -create``) of thin 64-bit Mach-O files."""
    blobs = [Path(p).read_bytes() for p in thin]
    header = struct.pack(">II", 0xCAFEBABE, len(blobs))
    align = 14  # 2^14: the page size of arm64 macOS
    offset = (len(header) + 20 * len(blobs) + (1 << align) - 1) & ~((1 << align) - 1)
    arches, body = b"", b""
    for blob in blobs:
        magic, cputype, cpusubtype = struct.unpack("<III", blob[:12])
        if magic != 0xFEEDFACF:
            raise BuildError(f"{out.name}: not a 64-bit little-endian Mach-O file")
        arches += struct.pack(">IIIII", cputype, cpusubtype, offset + len(body), len(blob), align)
        body += blob
        pad = (-(offset + len(body))) % (1 << align)
        body += b"\0" * pad
    first = header + arches
    out.write_bytes(first + b"\0" * (offset - len(first)) + body)


def platform_folders(fmi_version: int, keys: Sequence[str]) -> list[str]:
    by_key = {t.key: t for t in TARGETS}
    attr = "fmi2_folder" if fmi_version == 2 else "fmi3_folder"
    return list(dict.fromkeys(getattr(by_key[k], attr) for k in keys))


def compile_binaries(sources: Sequence[Path], include: Path, model_identifier: str,
                     fmi_version: int, out_dir: Path,
                     cross: bool | None = None) -> dict[str, Path]:
    """Compile ``sources`` for every available platform into ``out_dir/<folder>/``;
    returns {FMI platform folder: binary}. ``cross``: also Windows and macOS (default:
    when ziglang is installed)."""
    zig = zig_available()
    cross = zig if cross is None else cross
    if cross and not zig:
        raise BuildError("cross-compiling needs the ziglang package (pip install ziglang)")
    keys = ["linux"] + (["windows", "macos-x86_64", "macos-aarch64"] if cross else [])
    by_key = {t.key: t for t in TARGETS}
    built: dict[str, Path] = {}
    thin_mac: list[Path] = []
    scratch = out_dir / "_thin"
    scratch.mkdir(parents=True, exist_ok=True)
    for key in keys:
        target = by_key[key]
        folder = target.fmi2_folder if fmi_version == 2 else target.fmi3_folder
        if fmi_version == 2 and key.startswith("macos"):
            out = scratch / f"{key}{target.suffix}"
            _compile(target, sources, include, out, use_zig=True)
            thin_mac.append(out)
            continue
        dest = out_dir / folder / f"{model_identifier}{target.suffix}"
        dest.parent.mkdir(parents=True, exist_ok=True)
        use_zig = key != "linux" or _system_cc() is None
        _compile(target, sources, include, dest, use_zig=use_zig)
        built[folder] = dest
    if thin_mac:
        dest = out_dir / "darwin64" / f"{model_identifier}.dylib"
        dest.parent.mkdir(parents=True, exist_ok=True)
        fat_macho(thin_mac, dest)
        built["darwin64"] = dest
    shutil.rmtree(scratch, ignore_errors=True)
    return built
