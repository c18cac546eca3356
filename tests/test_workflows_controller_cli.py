"""build-controller checks the loop it builds; check-controller uses the table's effects.

Ground truth: a 10 ms voltage delay (the time_delay effect) makes the reference SISO loop
unstable at 1 ms while the rigid table keeps it stable; both verdicts come from the
sampled loop, which tests/test_workflows_state_space.py holds against the plant's own
stepper.
"""

from __future__ import annotations

import numpy as np
import pytest

from avis.cli import main
from avis.physics import reference_table, save_table
from avis.physics.effects import effects_to_table

DELAY = [("time_delay", {"tau": 1e-2})]


@pytest.fixture(scope="module")
def delayed_table(tmp_path_factory):
    return save_table(effects_to_table(reference_table(), DELAY),
                      tmp_path_factory.mktemp("tables") / "delayed.toml")


def test_build_controller_reports_both_loops_and_margins(tmp_path, capsys):
    out = tmp_path / "Siso.fmu"
    assert main(["build-controller", "--kind", "siso", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "design siso: STABLE" in text
    assert "continuous closed-loop poles" in text
    assert "discrete loop at h = 0.001 s (jacobi)" in text
    assert "loop margins at each actuator input, other loops open" in text
    assert "other loops closed" in text and out.is_file()


def test_build_controller_refuses_an_unstable_loop_unless_forced(tmp_path, capsys, delayed_table):
    out = tmp_path / "Siso.fmu"
    assert main(["build-controller", "--kind", "siso", "--table", str(delayed_table),
                 "--out", str(out)]) == 1
    captured = capsys.readouterr()
    assert "UNSTABLE" in captured.out and "refused" in captured.err
    assert "max |z| = 1.02" in captured.err
    assert not out.exists()
    assert main(["build-controller", "--kind", "siso", "--table", str(delayed_table),
                 "--out", str(out), "--force"]) == 0
    captured = capsys.readouterr()
    assert "warning" in captured.err and "--force" in captured.err and out.is_file()


def test_build_controller_lti_matrices_are_checked_too(tmp_path, capsys):
    from avis.controllers.design import siso_design
    from avis.physics import TableModel

    A, B, C, D = siso_design(TableModel(reference_table())).matrices()
    np.savez(tmp_path / "law.npz", A=A, B=B, C=C * 40.0, D=D)   # 40 times the gain
    assert main(["build-controller", "--kind", "lti", "--matrices", str(tmp_path / "law.npz"),
                 "--out", str(tmp_path / "Lti.fmu"), "--step", "1e-3"]) == 1
    assert "UNSTABLE" in capsys.readouterr().out
    assert not (tmp_path / "Lti.fmu").exists()


def test_matrices_with_a_kind_that_does_not_read_them_is_an_error(tmp_path, capsys):
    path = tmp_path / "law.npz"
    np.savez(path, A=np.zeros((1, 1)), B=np.zeros((1, 8)), C=np.zeros((8, 1)), D=np.zeros((8, 8)))
    assert main(["build-controller", "--kind", "siso", "--matrices", str(path)]) == 2
    err = capsys.readouterr().err
    assert "--matrices" in err and "--kind lti" in err


def test_check_controller_table_includes_its_effects(tmp_path, capsys, delayed_table):
    from avis.controllers.build import build_controller_fmu
    from avis.controllers.design import siso_design
    from avis.physics import TableModel, load_table
    from avis.physics.effects import table_effects

    fmu = build_controller_fmu(siso_design(TableModel(reference_table())), tmp_path / "S.fmu")
    assert main(["check-controller", str(fmu), "--no-run", "--table",
                 str(save_table(reference_table(), tmp_path / "plain.toml"))]) == 0
    capsys.readouterr()
    # the same controller against the table with its [[effect]]: the rebuilt plant diverges
    assert table_effects(load_table(delayed_table))  # the file carries the effect entry
    assert main(["check-controller", str(fmu), "--no-run", "--table", str(delayed_table)]) == 1
    out = capsys.readouterr().out
    assert "unstable" in out and "spectral radius 1.02" in out
