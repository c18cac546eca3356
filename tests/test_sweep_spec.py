"""The sweep spec, the run keys, the draws, the metrics and the progress display
(no cluster: these run in the test process)."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from avis.sweep import SweepSpecError, load_spec, parse_override, spec_from_dict
from avis.sweep.runner import Progress
from avis.sweep.spec import covariance_from_result
from avis.sweep.tasks import band_rms_velocity, run_key, vc_outputs

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _base(**extra):
    spec = {"name": "t", "kind": "cosim", "cosim": {"controller": "siso", "duration_s": 8.0}}
    spec.update(extra)
    return spec


def test_every_problem_of_a_spec_is_named_by_its_field():
    bad = {
        "kind": "cosim",
        "colour": "red",
        "cosim": {"controller": "pid", "duration_s": -1, "floor": {"curve": "VC-Z"}},
        "outputs": {"metrics": ["peak"], "rms_band_hz": [80, 1]},
        "grid": [{"variable": "table.mass", "values": [1, 2]},
                 {"variable": "design.damping_ratio", "linspace": [0.1, 0.9]}],
        "random": {"draws": 0, "variable": [{"variable": "table.ks", "normal": [11300, -5]}]},
    }
    with pytest.raises(SweepSpecError) as info:
        spec_from_dict(bad, source="bad.toml")
    fields = [where for where, _ in info.value.problems]
    for field in ("colour", "cosim.controller", "cosim.duration_s", "cosim.floor.curve",
                  "outputs.metrics", "outputs.rms_band_hz", "grid[0].variable", "grid[1].linspace",
                  "random.draws", "random.seed", "random.variable[0].normal"):
        assert field in fields, (field, info.value.problems)
    assert str(info.value).startswith("bad.toml: ")
    assert "'mass' is not a table parameter" in str(info.value)


def test_a_variable_may_be_varied_in_one_place_only():
    spec = _base(grid=[{"variable": "table.ks", "values": [1e4, 1.1e4]}],
                 random={"draws": 2, "seed": 1,
                         "variable": [{"variable": "table.ks", "uniform": [1e4, 2e4]}]})
    with pytest.raises(SweepSpecError, match="table.ks is varied by"):
        spec_from_dict(spec)


def test_grid_cases_and_draws_combine_as_a_product_in_a_fixed_order():
    def build():
        return spec_from_dict(_base(
            grid=[{"variable": "design.stiffness_ratio", "values": [0.5, 1.0]},
                  {"variable": "design.damping_ratio", "linspace": [0.2, 0.6, 3]}],
            case=[{"floor.seed": 1}, {"floor.seed": 2}],
            random={"draws": 4, "seed": 7,
                    "variable": [{"variable": "table.m", "normal": [19.3, 0.1]}]}))

    spec = build()
    runs = spec.assignments()
    assert len(runs) == 2 * 3 * 2 * 4
    assert runs[0]["design.stiffness_ratio"] == 0.5 and runs[-1]["design.stiffness_ratio"] == 1.0
    assert [r["design.damping_ratio"] for r in runs[:24:8]] == pytest.approx([0.2, 0.4, 0.6])
    assert spec.variables == ["design.stiffness_ratio", "design.damping_ratio", "floor.seed",
                              "table.m"]
    again = build()
    assert again.assignments() == runs  # the draws are reproducible from the seed


def test_random_draws_follow_their_distribution():
    """Sample moments of 4000 draws against the distributions' own (4 standard errors)."""
    n = 4000
    spec = spec_from_dict(_base(random={"draws": n, "seed": 3, "variable": [
        {"variable": "table.ks", "normal": [11300.0, 300.0]},
        {"variable": "design.damping_ratio", "uniform": [0.3, 0.9]},
        {"variable": "table.d3", "lognormal": [275.0, 0.1]}]}))
    runs = spec.assignments()
    ks = np.array([r["table.ks"] for r in runs])
    zeta = np.array([r["design.damping_ratio"] for r in runs])
    d3 = np.array([r["table.d3"] for r in runs])
    assert abs(ks.mean() - 11300.0) < 4 * 300 / math.sqrt(n)
    assert abs(ks.std() / 300.0 - 1) < 4 / math.sqrt(2 * n)
    assert zeta.min() >= 0.3 and zeta.max() < 0.9
    assert abs(zeta.mean() - 0.6) < 4 * (0.6 / math.sqrt(12)) / math.sqrt(n)
    assert abs(np.median(np.log(d3)) - math.log(275.0)) < 4 * 0.1 * 1.26 / math.sqrt(n)


def test_covariance_draws_reproduce_an_identification_result(tmp_path):
    """An identification of a noisy analytic campaign: the covariance rebuilt from its
    result.json equals the result's own, and 4000 log-space draws have the covariance
    of ln p that it implies."""
    from avis.identification.fit import identify
    from avis.identification.synthetic import SyntheticNoise, analytic_campaign
    from avis.physics import reference_table

    truth = reference_table()
    start = truth.with_parameters({"ks": 1.2 * truth.parameters()["ks"]})
    campaign = analytic_campaign(truth, noise=SyntheticNoise(averages=20), seed=5,
                                 start_table=start)
    result = identify(campaign, starts=1)
    (tmp_path / "result.json").write_text(result.to_json(), encoding="utf-8")
    values, cov, names = covariance_from_result(json.loads(result.to_json()))
    assert names == list(result.parameter_names)
    np.testing.assert_allclose(cov, result.covariance, rtol=1e-9, atol=0)

    n = 4000
    spec = spec_from_dict(_base(random={"draws": n, "seed": 11, "covariance": {
        "result": "result.json", "parameters": ["ks", "d3", "e1", "m"][:3]}}),
        base_dir=tmp_path)
    runs = spec.assignments()
    ln = np.log(np.array([[r[f"table.{p}"] for p in ("ks", "d3", "e1")] for r in runs]))
    idx = [names.index(p) for p in ("ks", "d3", "e1")]
    want = cov[np.ix_(idx, idx)] / np.outer(values[idx], values[idx])
    np.testing.assert_allclose(ln.mean(axis=0), np.log(values[idx]),
                               atol=float(4 * np.sqrt(np.diag(want)).max() / math.sqrt(n)))
    sd = np.sqrt(np.diag(want))
    # sample covariance of n normal draws: relative standard error about sqrt(2/n)
    np.testing.assert_allclose(np.cov(ln.T) / np.outer(sd, sd), want / np.outer(sd, sd),
                               atol=4 * math.sqrt(2 / n))


def test_a_bad_identification_result_is_named(tmp_path):
    (tmp_path / "result.json").write_text('{"parameters": 3}', encoding="utf-8")
    with pytest.raises(SweepSpecError, match="result.json: not an identification result"):
        spec_from_dict(_base(random={"draws": 2, "seed": 1,
                                     "covariance": {"result": "result.json"}}),
                       base_dir=tmp_path)


def test_overrides_apply_before_the_checks():
    spec = load_spec(EXAMPLES / "sweep-siso-gains.toml",
                     dict([parse_override("cosim.duration_s=6"),
                           parse_override('outputs.vc_target="VC-D"')]))
    assert spec.setup.duration_s == 6.0 and spec.outputs.vc_target == "VC-D"
    with pytest.raises(SweepSpecError, match="cosim.duration_s"):
        load_spec(EXAMPLES / "sweep-siso-gains.toml", {"cosim.duration_s": "long"})
    assert parse_override("random.draws=8") == ("random.draws", 8)
    assert parse_override("cosim.table=my.toml") == ("cosim.table", "my.toml")


def test_both_examples_are_valid_specs():
    siso = load_spec(EXAMPLES / "sweep-siso-gains.toml")
    assert len(siso.assignments()) == 16 and siso.setup.duration_s == 20.0
    assert siso.setup.floor.curve == "VC-C" and len(siso.grid) == 2
    mc = load_spec(EXAMPLES / "montecarlo-mimo.toml")
    assert len(mc.assignments()) == 64 and mc.setup.controller == "mimo"
    assert mc.random.covariance is not None and len(mc.random.covariance.parameters) >= 10


def test_run_keys_follow_the_inputs_and_nothing_else():
    setup, outputs = {"duration_s": 20.0, "table_text": "x"}, {"metrics": ["vc"]}
    fmus = {"plant": "a" * 64, "controller": "b" * 64}
    key = run_key("cosim", setup, outputs, {"table.m": 19.3}, fmus)
    assert key == run_key("cosim", dict(setup), {**outputs, "artefacts": True},
                          {"table.m": 19.3}, dict(fmus))
    assert key != run_key("cosim", {**setup, "duration_s": 10.0}, outputs, {"table.m": 19.3}, fmus)
    assert key != run_key("cosim", setup, outputs, {"table.m": 19.4}, fmus)
    assert key != run_key("cosim", setup, outputs, {"table.m": 19.3}, {**fmus, "plant": "c" * 64})
    assert key != run_key("cosim", setup, {"metrics": ["vc", "stability"]}, {"table.m": 19.3}, fmus)


def test_band_rms_velocity_of_a_sine():
    """A displacement A sin(2 pi f t) has rms velocity 2 pi f A / sqrt(2)."""
    fs, f, a = 1000.0, 10.0, 1e-7
    t = np.arange(int(20 * fs)) / fs
    x = a * np.sin(2 * np.pi * f * t)
    assert band_rms_velocity(x, fs, 1.0, 80.0, 4.0) == pytest.approx(2 * np.pi * f * a / np.sqrt(2),
                                                                     rel=1e-3)
    assert band_rms_velocity(x, fs, 20.0, 80.0, 4.0) < 1e-3 * 2 * np.pi * f * a


@pytest.mark.parametrize("rms, want", [(2.0e-6, "VC-E"), (4.0e-6, "VC-D"), (60e-6, "none")])
def test_vc_class_of_a_sine(rms, want):
    """A 10 Hz sine of rms velocity v lies in one third-octave band: it meets every VC
    curve whose limit is above v (VC-E 3.12, VC-D 6.25, VC-A 50 um/s)."""
    fs, f = 1000.0, 10.0
    t = np.arange(int(20 * fs)) / fs
    x = rms * np.sqrt(2) / (2 * np.pi * f) * np.sin(2 * np.pi * f * t)
    out = vc_outputs(x, fs, (1.0, 80.0), "VC-E")
    assert out["vc_class"] == want
    assert out["vc_worst_band_hz"] == pytest.approx(10.0)
    assert out["vc_margin_db"] == pytest.approx(20 * np.log10(3.12e-6 / rms), abs=0.2)
    assert out["vc_target_met"] == (want == "VC-E")


def test_progress_prints_a_line_every_tenth_when_not_a_terminal():
    stream = io.StringIO()
    bar = Progress(64, stream=stream)
    for i in range(64):
        bar.update("error" if i == 3 else "ok")
    bar.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 10 and "\r" not in stream.getvalue()
    assert lines[-1].startswith("sweep: 64/64 runs (100 %), 1 failed")
    tty = io.StringIO()
    bar = Progress(5, stream=tty, interactive=True)
    for _ in range(5):
        bar.update("ok")
    bar.close()
    assert tty.getvalue().count("\r") == 5 and "5/5 runs" in tty.getvalue()


def test_cli_names_the_bad_field_and_exits_2(tmp_path, capsys):
    from avis.cli import main

    spec = tmp_path / "bad.toml"
    spec.write_text('kind = "cosim"\n[cosim]\ncontroller = "siso"\nstep_s = -1e-3\n'
                    '[[grid]]\nvariable = "design.gain"\nvalues = [1, 2]\n', encoding="utf-8")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "cosim.step_s: -0.001 must be positive" in err
    assert "grid[0].variable: design.gain: not an option of the siso design" in err
    assert not (tmp_path / "out").exists()  # nothing written for a bad spec
    assert main(["sweep", "--report", str(tmp_path / "nowhere")]) == 2
    assert "results.parquet: no such file" in capsys.readouterr().err
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--set", "novalue"]) == 2
    assert "'novalue' is not KEY=VALUE" in capsys.readouterr().err


def test_two_runs_with_the_same_inputs_are_an_error():
    from avis.sweep import plan_tasks

    spec = spec_from_dict(_base(case=[{"table.m": 19.0}, {"table.m": 19.5}, {"table.m": 19.0}]),
                          source="twice.toml")
    with pytest.raises(SweepSpecError, match="runs 0 and 2 have the same inputs"):
        plan_tasks(spec, {"plant": "a" * 64, "controller": "b" * 64})
    keys = [t.key for t in plan_tasks(spec_from_dict(_base(case=[{"table.m": 19.0},
                                                                 {"table.m": 19.5}])),
                                      {"plant": "a" * 64, "controller": "b" * 64})]
    assert len(set(keys)) == 2 and all(len(k) == 20 for k in keys)
