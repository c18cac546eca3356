"""Writing files so that a failure or an interrupt never leaves a half-written one.

Every file avis writes goes through here: the content is written to a temporary file
in the destination's folder and renamed over the destination (atomic on POSIX and
Windows filesystems), so a reader sees the old file or the new one, never a mixture. A
folder (a campaign) is written whole in a temporary folder and swapped in.

Files get the usual mode for the user's umask (0644 under umask 022), not the 0600
of a bare temporary file. JSON is strict: NaN and infinities become ``null``
(:func:`json_safe`), so every file avis writes is valid JSON for any reader.

The module is in the physics core because the core writes table descriptions; it uses
only the standard library.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write", "write_json",
           "json_safe", "atomic_folder", "default_file_mode"]


def default_file_mode() -> int:
    """0666 masked by the process umask (0644 under the usual umask 022)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """Call ``write(temporary_path)`` and rename the result over ``path``.

    ``write`` may create the file any way it likes (numpy, matplotlib, zipfile). On an
    exception (or Ctrl-C) the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as exc:
        # name the file the caller asked for, not the temporary one beside it
        raise OSError(exc.errno, f"cannot write {path}: {exc.strerror}") from exc
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        write(tmp_path)
        os.chmod(tmp_path, default_file_mode())
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    return atomic_write(path, lambda p: p.write_bytes(data))


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    return atomic_write(path, lambda p: p.write_text(text, encoding=encoding))


def json_safe(obj: Any, *, keep_nan: bool = False, strict: bool = False) -> Any:
    """``obj`` with mappings, tuples, numpy scalars and arrays and paths turned into plain
    JSON types, so that ``json.dumps(..., allow_nan=False)`` accepts it: non-finite floats
    become None (kept with ``keep_nan``, for ``allow_nan=True``). Any other value is
    returned as it is, or with ``strict`` refused (TypeError)."""
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v, keep_nan=keep_nan, strict=strict) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v, keep_nan=keep_nan, strict=strict) for v in obj]
    if hasattr(obj, "tolist") and not isinstance(obj, (str, bytes)):  # numpy arrays, scalars
        return json_safe(obj.tolist(), keep_nan=keep_nan, strict=strict)
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if keep_nan or math.isfinite(obj) else None
    if isinstance(obj, Path):
        return str(obj)
    if strict:
        raise TypeError(f"metadata value {obj!r} of type {type(obj).__name__} is not "
                        "JSON-serialisable")
    return obj


def write_json(path: str | Path, obj: Any, indent: int | None = 2) -> Path:
    """Strict JSON (no NaN/Infinity tokens), written atomically."""
    text = json.dumps(json_safe(obj), indent=indent, allow_nan=False)
    return atomic_write_text(path, text + "\n")


@contextlib.contextmanager
def atomic_folder(path: str | Path) -> Iterator[Path]:
    """Write a folder whole or not at all::

        with atomic_folder("out/campaign") as tmp:
            ... write files into tmp ...

    On success the temporary folder replaces ``path`` (an existing folder is moved
    aside first and removed after the swap); on an exception or Ctrl-C the temporary
    folder is removed and ``path`` is as it was.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(20, "exists and is not a folder", str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())
        old = None
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            old.rmdir()
            os.replace(path, old)
        os.replace(tmp, path)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
