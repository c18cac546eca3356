#!/usr/bin/env python3
"""Bootstrap and run the project's two jobs on a machine that has only Python 3.11+.

    python3 tasks.py main    # install into .venv, then run the main job (writes out/)
    python3 tasks.py test    # install into .venv (with test extras), then run the test suite

Extra arguments after the job name are passed on (to ``avis main`` or to pytest). The
tests run on every core (pytest-xdist, ``-n auto --dist loadgroup``: see tests/conftest.py)
unless the arguments choose
(``-n 0``: one process).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PYTHON = BIN / ("python.exe" if os.name == "nt" else "python")
STAMP = VENV / ".avis-install-stamp"


def _requirements_hash() -> str:
    return hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()


def ensure_venv() -> None:
    """Create .venv and install the project (editable, with test extras) when
    pyproject.toml changed since the last install."""
    if sys.version_info < (3, 11):
        sys.exit(f"avis needs Python 3.11 or newer; this is {sys.version.split()[0]}")
    if not PYTHON.exists():
        print(f"creating virtual environment in {VENV}", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    wanted = _requirements_hash()
    if STAMP.exists() and STAMP.read_text().strip() == wanted:
        return
    print("installing avis and its dependencies into .venv", flush=True)
    subprocess.run([str(PYTHON), "-m", "pip", "install", "--quiet", "--upgrade", "pip"], check=True)
    subprocess.run([str(PYTHON), "-m", "pip", "install", "--quiet", "-e", f"{ROOT}[test]"],
                   check=True, cwd=ROOT)
    STAMP.write_text(wanted)


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("main", "test"):
        print(__doc__)
        return 2
    ensure_venv()
    job, rest = argv[0], argv[1:]
    if job == "main":
        cmd = [str(PYTHON), "-m", "avis.cli", "main", *rest]
    else:
        chosen = any(a.startswith(("-n", "--numprocesses")) for a in rest)
        # conftest.py groups the tests that share a module fixture and puts the slow first
        spread = ["-n", "auto", "--dist", "loadgroup", "--no-loadscope-reorder"]
        cmd = [str(PYTHON), "-m", "pytest", *([] if chosen else spread), *rest]
    return subprocess.run(cmd, cwd=ROOT).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
