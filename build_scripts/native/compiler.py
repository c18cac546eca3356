"""Compile a native FMU's C sources for every platform this machine can build for.

* linux x86_64 with the system C compiler (``cc``; ``$CC`` overrides it), warnings as
  errors (``-Wall -Wextra -Werror``) for avis's own code;
* when the ``ziglang`` package is installed, also Windows x86_64 and macOS x86_64 and
  aarch64, cross-compiled with ``python -m ziglang cc -target ...`` (and linux with zig
  when there is no ``cc``). FMI 2 has one macOS folder (``darwin64``): its binary is a
  universal (fat) Mach-O of both architectures, written by :func:`fat_macho`.

Platform folders: FMI 2 ``linux64``, ``win64``, ``darwin64``; FMI 3 ``x86_64-linux``,
``x86_64-windows``, ``x86_64-darwin``, ``aarch64-darwin``.

The targets compile in parallel, and each binary is kept in a content-addressed cache
(``$AVIS_NATIVE_CACHE``, default ``~/.cache/avis/native``; ``off`` disables it) under the
hash of its compiler command and sources: the same FMU built again (the tests, the main
job) links nothing. zig's first build for Windows compiles its MinGW C runtime (minutes;
zig keeps it in its own cache).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from importlib.metadata import PackageNotFoundError, version
import shutil
import struct
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from avis.errors import BuildError

__all__ = ["Target", "TARGETS", "compile_binaries", "fat_macho", "zig_available",
           "platform_folders", "cache_dir"]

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


def cache_dir() -> Path | None:
    """Where compiled binaries are kept (None: no cache)."""
    value = os.environ.get("AVIS_NATIVE_CACHE")
    if value == "off":
        return None
    if value:
        return Path(value)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "avis" / "native"


def _command(target: Target, sources: Sequence[Path], include: Path, out: Path,
             use_zig: bool) -> list[str]:
    common = ["-shared", "-O2", "-std=c99", "-I", str(include), *_WARNINGS,
              "-o", str(out), *map(str, sources)]
    if target.key == "linux" and not use_zig:
        cc = _system_cc()
        if cc is None:
            raise BuildError("no C compiler: install one (cc) or the ziglang package")
        return [cc, "-fPIC", "-fvisibility=hidden", "-Werror", *common, "-lm"]
    flags = ["-fvisibility=hidden"] if target.key != "windows" else []
    if target.key == "linux":
        flags += ["-fPIC", "-lm"]
    return [sys.executable, "-m", "ziglang", "cc", "-target", target.zig_triple, *flags, *common]


def _zig_version() -> str:
    """The ziglang package's version (the compiler a cache entry was built with)."""
    try:
        return version("ziglang")
    except PackageNotFoundError:
        return "unknown"


def _cache_key(cmd: Sequence[str], sources: Sequence[Path], include: Path, out: Path) -> str:
    digest = hashlib.sha256()
    for part in cmd:  # the command without its file paths (temporary folders)
        if part == sys.executable:
            # the interpreter only runs zig: two virtual environments with the same zig
            # share entries (keyed by the interpreter's path, a fresh clone's .venv
            # compiled every binary again: 101 s of the main job's 185 s)
            part = f"ziglang {_zig_version()}"
        if part not in map(str, sources) and part not in (str(include), str(out)):
            digest.update(part.encode() + b"\0")
    for path in sorted(Path(include).iterdir()):
        if path.suffix in (".c", ".h"):
            digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:32]


def _compile_all(jobs: Sequence[tuple[Target, Path, bool]], sources: Sequence[Path],
                 include: Path) -> None:
    """Compile every (target, output, use zig) job, from the cache where possible, the
    others in parallel."""
    cache = cache_dir()
    running = []
    for target, out, use_zig in jobs:
        cmd = _command(target, sources, include, out, use_zig)
        cached = cache / _cache_key(cmd, sources, include, out) / out.name if cache else None
        if cached is not None and cached.is_file():
            shutil.copyfile(cached, out)
            continue
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        running.append((target, out, cmd, proc, cached))
    problems = []
    for target, out, cmd, proc, cached in running:
        stdout, stderr = proc.communicate()
        if proc.returncode != 0:
            problems.append(f"compiling {out.name} for {target.key} failed ({' '.join(cmd[:5])} "
                            f"...):\n{(stderr or stdout).strip()}")
        elif cached is not None:
            try:
                cached.parent.mkdir(parents=True, exist_ok=True)
                tmp = cached.with_suffix(cached.suffix + f".{os.getpid()}")
                shutil.copyfile(out, tmp)
                os.replace(tmp, cached)
            except OSError:  # a read-only cache only costs time
                pass
    if problems:
        raise BuildError("\n".join(problems))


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
    when ziglang is installed, unless the environment sets ``AVIS_NATIVE_CROSS=0``)."""
    zig = zig_available()
    if cross is None:  # automatic: with ziglang, unless AVIS_NATIVE_CROSS=0 says otherwise
        cross = zig and os.environ.get("AVIS_NATIVE_CROSS", "1") != "0"
    if cross and not zig:
        raise BuildError("cross-compiling needs the ziglang package (pip install ziglang)")
    keys = ["linux"] + (["windows", "macos-x86_64", "macos-aarch64"] if cross else [])
    by_key = {t.key: t for t in TARGETS}
    built: dict[str, Path] = {}
    thin_mac: list[Path] = []
    jobs = []
    scratch = out_dir / "_thin"
    scratch.mkdir(parents=True, exist_ok=True)
    for key in keys:
        target = by_key[key]
        folder = target.fmi2_folder if fmi_version == 2 else target.fmi3_folder
        if fmi_version == 2 and key.startswith("macos"):
            out = scratch / f"{key}{target.suffix}"
            jobs.append((target, out, True))
            thin_mac.append(out)
            continue
        dest = out_dir / folder / f"{model_identifier}{target.suffix}"
        dest.parent.mkdir(parents=True, exist_ok=True)
        jobs.append((target, dest, key != "linux" or _system_cc() is None))
        built[folder] = dest
    _compile_all(jobs, sources, include)
    if thin_mac:
        dest = out_dir / "darwin64" / f"{model_identifier}.dylib"
        dest.parent.mkdir(parents=True, exist_ok=True)
        fat_macho(thin_mac, dest)
        built["darwin64"] = dest
    shutil.rmtree(scratch, ignore_errors=True)
    return built
