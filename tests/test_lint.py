"""ruff (the pyflakes rules, F) over the whole source tree: CI fails on an unused or
undefined name. The rule set is [tool.ruff.lint] in pyproject.toml."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ["src", "harness", "controllers", "build_scripts", "fmu_src", "tests", "benchmarks"]


def _ruff() -> list[str]:
    exe = shutil.which("ruff", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.fail("ruff is not installed: it is a test extra (pip install -e .[test])")
    return [exe]


def test_ruff_passes():
    folders = [f for f in FOLDERS if (ROOT / f).is_dir()] + [f for f in ("examples",)
                                                               if (ROOT / f).is_dir()]
    done = subprocess.run([*_ruff(), "check", "--no-cache", *folders], cwd=ROOT,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
