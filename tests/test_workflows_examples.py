"""Every script under examples/ runs and reaches its own check (each exits 1 when the
result departs from its ground truth: the model's transmissibility, the sampled loop,
the table the plant was built from, the hidden effect)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _run(name: str, tmp_path: Path, timeout: float) -> str:
    done = subprocess.run([sys.executable, str(EXAMPLES / name), "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout


def test_every_example_is_tested():
    tested = {"fmu_in_another_simulator.py", "design_controller_python_control.py",
              "identify_table.py", "diagnose_misfit.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_fmu_in_another_simulator(tmp_path):
    out = _run("fmu_in_another_simulator.py", tmp_path, 300)
    assert "|Z2/Z1| at 4 Hz: FMPy run" in out and (tmp_path / "fmpy_run.csv").is_file()


def test_design_controller_python_control(tmp_path):
    out = _run("design_controller_python_control.py", tmp_path, 600)
    assert "design skyhook: STABLE" in out and "0 contract error(s)" in out
    for name in ("controller.npz", "controller.mat", "plant.mat", "SkyhookController.fmu",
                 "cosim/result.csv", "cosim/transmissibility.png"):
        assert (tmp_path / name).is_file(), name


@pytest.mark.slow
def test_identify_table(tmp_path):
    out = _run("identify_table.py", tmp_path, 900)
    assert "ks: identified" in out and (tmp_path / "IdentifiedTable.fmu").is_file()


@pytest.mark.slow
def test_diagnose_misfit(tmp_path):
    out = _run("diagnose_misfit.py", tmp_path, 900)
    assert "added reaction_mass" in out and (tmp_path / "table_with_effect.toml").is_file()
