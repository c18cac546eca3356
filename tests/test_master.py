"""Co-simulation master: orderings against hand-derived sequences, grid, batching, checks,
divergence, FMU errors, result files, SSP round trip and agreement with libcosim.

The toy FMUs (tests/fmu_toys.py) are discrete-exact, so the expected sequences below are
derived by hand. With a = exp(-h/tau), c = (1 - a)*gain, controller gain k, r = 0, u_0 = 0:

* Jacobi: y_{n+1} = a y_n + c u_n,  u_{n+1} = -k y_n, so y_1 = a y_0 and
  y_{n+2} = a y_{n+1} - c k y_n.
* Gauss-Seidel, plant first: y_1 = a y_0, then y_{n+1} = (a - c k) y_n for n >= 1 and
  u_n = -k y_n (n >= 1): y_n = a y_0 (a - c k)^(n-1).
* Gauss-Seidel, controller first: u_{n+1} = -k y_n, y_{n+1} = (a - c k) y_n: y_n = y_0 (a - c k)^n.

Floating-point tolerances: each sequence value is a product of at most a few hundred
roundings of order 1e-16, so rtol 1e-12 is generous while any wrong ordering or an extra
step delay changes values at the 1e-2 level.
"""

from __future__ import annotations

import io
import os
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

from avis.harness.master import DivergenceError, DivergenceRule, FmuStatusError, run
from avis.harness.results import RunResult
from avis.harness.ssp import read_ssp, write_ssp
from avis.harness.system import Component, Connection, ExternalInput, System, SystemCheckError

from fmu_toys import build_all_toys, probe_loop

H = 1e-3
TAU, GAIN, Y0, K = 0.004, 2.0, 1.0, 0.8
A = math.exp(-H / TAU)
C = (1.0 - A) * GAIN


@pytest.fixture(scope="session")
def toys(tmp_path_factory):
    return build_all_toys(tmp_path_factory.mktemp("toy_fmus"))


def closed_loop(toys, k=K, **plant) -> System:
    parameters = {"tau": TAU, "gain": GAIN, "y0": Y0} | plant
    return System(
        [Component("plant", toys["avis_toy_lowpass"], parameters),
         Component("controller", toys["avis_toy_gain"], {"k": k})],
        [Connection("plant.y", "controller.y"), Connection("controller.u", "plant.u")],
        keep_start=["controller.r"], name="closed_loop")


RECORD = ["plant.y", "controller.u", "plant.u"]


def test_jacobi_matches_hand_derived_sequence(toys):
    n = 200
    result = run(closed_loop(toys), n * H, H, record=RECORD)
    y = np.empty(n + 1)
    y[0], y[1] = Y0, A * Y0
    for i in range(n - 1):
        y[i + 2] = A * y[i + 1] - C * K * y[i]
    u = np.concatenate([[0.0], -K * y[:-1]])
    np.testing.assert_allclose(result["plant.y"], y, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(result["controller.u"], u, rtol=1e-12, atol=1e-15)
    # The input recorded at t_n is the value held over [t_n, t_n+1]: the output at t_n.
    np.testing.assert_array_equal(result["plant.u"], result["controller.u"])
    assert result.completed and result.metadata["ordering"] == "jacobi"


@pytest.mark.parametrize("order", [["plant", "controller"], ["controller", "plant"]])
def test_gauss_seidel_matches_hand_derived_sequence(toys, order):
    n = 200
    result = run(closed_loop(toys), n * H, H, record=RECORD, ordering="gauss-seidel", order=order)
    steps = np.arange(n + 1)
    if order[0] == "plant":
        y = np.where(steps == 0, Y0, A * Y0 * (A - C * K) ** np.maximum(steps - 1, 0))
        u = np.where(steps == 0, 0.0, -K * y)
    else:
        y = Y0 * (A - C * K) ** steps
        u = np.concatenate([[0.0], -K * y[:-1]])
    np.testing.assert_allclose(result["plant.y"], y, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(result["controller.u"], u, rtol=1e-12, atol=1e-15)


def test_orderings_differ_as_predicted(toys):
    jacobi = run(closed_loop(toys), 2 * H, H, record=["plant.y"])
    seidel = run(closed_loop(toys), 2 * H, H, record=["plant.y"], ordering="gauss-seidel")
    # y_2 (Jacobi) - y_2 (Gauss-Seidel, plant first) = -c k y_0 (1 - a), derived above.
    difference = jacobi["plant.y"][2] - seidel["plant.y"][2]
    assert difference == pytest.approx(-C * K * Y0 * (1 - A), rel=1e-12)
    assert jacobi["plant.y"][1] == seidel["plant.y"][1]


def test_communication_points_exact_after_1e5_steps(toys):
    t0, h, n = 0.3, 1e-3, 100_000
    system = System([Component("probe", toys["avis_toy_probe"])], keep_start=["probe.x"])
    result = run(system, t0 + n * h, h, start_time=t0, record=["probe.t_seen"], progress=False)
    grid = t0 + np.arange(n + 1) * h  # exactly the master's t0 + k*h
    np.testing.assert_array_equal(result.time, grid)
    # The probe saw doStep(t_k) at step k and reports it at t_k+1.
    np.testing.assert_array_equal(result["probe.t_seen"][1:], grid[:-1])
    accumulated = t0 + np.cumsum(np.full(n, h))  # what a drifting master would have passed
    assert np.any(accumulated != grid[1:]), "the test must be able to tell drift apart"


def test_last_step_is_clipped_at_stop_time(toys):
    system = System([Component("probe", toys["avis_toy_probe"])], keep_start=["probe.x"])
    result = run(system, 1.0, 0.3, record=["probe.t_seen"])
    grid = [k * 0.3 for k in range(4)]  # t0 + k*h, so 3*0.3 = 0.8999999999999999, not 0.9
    np.testing.assert_array_equal(result.time, grid + [1.0])
    np.testing.assert_array_equal(result["probe.t_seen"][1:], grid)


@pytest.mark.parametrize("ordering", ["jacobi", "gauss-seidel"])
def test_one_get_and_one_set_call_per_fmu_per_step(toys, ordering):
    """The probe counts the fmi2GetReal/fmi2SetReal calls it receives between two doSteps."""
    system = probe_loop(toys)
    result = run(system, 50 * H, H, ordering=ordering,
                 record=["probe.get_calls", "probe.set_calls", "probe.x_seen", "plant.y"])
    np.testing.assert_array_equal(result["probe.get_calls"][1:], 1.0)
    np.testing.assert_array_equal(result["probe.set_calls"][1:], 1.0)


def test_external_array_is_held_over_each_step(toys):
    n = 20
    signal = np.sin(np.arange(n + 1) * 0.7)
    system = System([Component("probe", toys["avis_toy_probe"])],
                    external_inputs=[ExternalInput("probe.x", signal)])
    result = run(system, n * H, H, record=["probe.x", "probe.x_seen"])
    np.testing.assert_array_equal(result["probe.x"], signal)
    np.testing.assert_array_equal(result["probe.x_seen"][1:], signal[:-1])


def test_output_interval_subsamples_the_grid(toys):
    full = run(closed_loop(toys), 0.1, H, record=["plant.y"])
    coarse = run(closed_loop(toys), 0.1, H, record=["plant.y"], output_interval=5 * H)
    np.testing.assert_array_equal(coarse.time, full.time[::5])
    np.testing.assert_array_equal(coarse["plant.y"], full["plant.y"][::5])
    with pytest.raises(ValueError, match="multiple"):
        run(closed_loop(toys), 0.1, H, output_interval=2.5 * H)


def test_connection_check_lists_every_problem(toys):
    system = System(
        [Component("plant", toys["avis_toy_lowpass"], {"tau": 0.01, "mass": 2.0}),
         Component("controller", toys["avis_toy_gain"]),
         Component("probe", toys["avis_toy_probe"])],
        [Connection("plant.y", "controller.u"),      # output -> output: wrong causality
         Connection("probe.steps", "plant.u"),       # Integer -> Real: type mismatch
         Connection("controller.u", "probe.x"),      # N -> m: unit mismatch
         Connection("plant.y", "probe.x"),           # probe.x driven twice
         Connection("sensor.a", "controller.y"),     # unknown component
         Connection("plant.velocity", "controller.y")],  # unknown variable, controller.y twice
    )
    with pytest.raises(SystemCheckError) as caught:
        system.check()
    messages = [str(p) for p in caught.value.problems]
    text = str(caught.value)
    expected = {
        "must be 'input'": "controller.u",
        "type mismatch": "probe.steps",
        "unit mismatch": "'N'",
        "probe.x is driven twice": "plant.y",
        "unknown component 'sensor'": "sensor.a",
        "has no variable 'velocity'": "plant",
        "has no variable 'mass'": "plant",
        "controller.r is not connected": "keep_start",
    }
    for fragment, name in expected.items():
        assert any(fragment in m and name in m for m in messages), (fragment, messages)
        assert fragment in text
    assert all(p.component for p in caught.value.problems if "unknown component" not in str(p))
    # Variable problems point at the FMU file and the modelDescription.xml line.
    causality = next(p for p in caught.value.problems if "must be 'input'" in str(p))
    assert causality.fmu == toys["avis_toy_gain"] and causality.sourceline


def test_divergence_stops_with_time_and_variable_and_keeps_partial_result(toys):
    # Jacobi poles: lambda^2 - a lambda + c k = 0; with c k = 7.3 |lambda| ~ 2.7: unstable.
    system = closed_loop(toys, k=10.0, tau=H)
    with pytest.raises(DivergenceError) as caught:
        run(system, 1.0, H, record=RECORD)
    error = caught.value
    assert error.variable in ("plant.y", "controller.u")
    assert error.component == error.variable.split(".")[0]
    assert f"t = {error.time!r} s" in str(error) and error.variable in str(error)
    assert abs(error.value) > 1e10
    partial = error.result
    assert partial.metadata["status"] == "diverged" and not partial.completed
    assert partial.time[-1] == error.time
    steps = round(error.time / H)
    assert 10 < steps < 100 and len(partial) == steps + 1
    # Nothing computed is lost: the partial run equals a run stopped just before divergence.
    short = run(system, (steps - 1) * H, H, record=RECORD)
    for name in RECORD:
        np.testing.assert_array_equal(partial[name][:steps], short[name])


def test_divergence_limit_per_variable_and_non_finite_external(toys):
    system = closed_loop(toys, k=10.0, tau=H)
    with pytest.raises(DivergenceError) as caught:
        run(system, 1.0, H, record=RECORD, divergence=DivergenceRule(limits={"plant.y": 5.0}))
    assert caught.value.variable == "plant.y" and abs(caught.value.value) > 5.0

    def floor(k, t):
        return math.nan if k == 7 else 0.0

    probe = System([Component("probe", toys["avis_toy_probe"])],
                   external_inputs=[ExternalInput("probe.x", floor)])
    with pytest.raises(DivergenceError, match="non-finite") as caught:
        run(probe, 1.0, H, record=["probe.x_seen"])
    assert caught.value.variable == "probe.x" and caught.value.time == 7 * H
    assert len(caught.value.result) == 8


def test_fmu_error_names_component_and_time_and_keeps_partial_result(toys):
    system = System([Component("bad", toys["avis_toy_failing"], {"fail_time": 0.05}),
                     Component("probe", toys["avis_toy_probe"])],
                    [Connection("bad.y", "probe.x")])
    with pytest.raises(FmuStatusError) as caught:
        run(system, 1.0, 0.01, record=["bad.y", "probe.x_seen"])
    error = caught.value
    assert error.component == "bad" and error.function == "fmi2DoStep"
    assert "bad: fmi2DoStep returned" in str(error) and "t = 0.05 s" in str(error)
    assert error.status >= 3 and error.result.metadata["status"] == "fmu-error"
    np.testing.assert_allclose(error.result.time, 0.01 * np.arange(6), rtol=0, atol=1e-15)
    np.testing.assert_allclose(error.result["bad.y"], 0.01 * np.arange(6), atol=1e-15)


def test_result_save_load_round_trip_is_exact(toys, tmp_path):
    result = run(closed_loop(toys), 0.05, H, record=RECORD, seeds={"floor": 12345})
    path = result.save(tmp_path / "run.npz")
    again = RunResult.load(path)
    np.testing.assert_array_equal(again.time, result.time)
    assert again.names == result.names
    for name in result.names:
        assert again[name].tobytes() == result[name].tobytes()
    assert again.metadata == result.metadata
    meta = again.metadata
    assert meta["seeds"] == {"floor": 12345} and meta["step"] == H
    assert len(meta["components"]["plant"]["fmu_sha256"]) == 64
    assert meta["components"]["plant"]["guid"] and meta["units"]["plant.y"] == "m"
    assert meta["components"]["plant"]["parameters"]["tau"] == TAU
    table = np.loadtxt(io.StringIO(result.to_csv()), delimiter=",", skiprows=1)
    np.testing.assert_array_equal(table[:, 0], result.time)
    np.testing.assert_array_equal(table[:, 1], result["plant.y"])


def test_ssp_write_read_round_trip(toys, tmp_path):
    system = System(
        [Component("plant", toys["avis_toy_lowpass"], {"tau": 0.1 + 0.2, "gain": 1e-7, "y0": -1.5}),
         Component("controller", toys["avis_toy_gain"], {"k": 1 / 3})],
        [Connection("plant.y", "controller.y"), Connection("controller.u", "plant.u")],
        external_inputs=[ExternalInput("controller.r", np.zeros(101))], name="loop")
    path = write_ssp(system, tmp_path / "loop.ssp", start_time=0.0, stop_time=0.1, step=H)
    with zipfile.ZipFile(path) as archive:
        assert {"SystemStructure.ssd", "resources/plant.fmu", "resources/controller.fmu"} <= set(
            archive.namelist())
    back, experiment = read_ssp(path, extract_to=tmp_path / "x",
                                signals={"controller.r": np.zeros(101)})
    assert (experiment.start_time, experiment.stop_time, experiment.step) == (0.0, 0.1, H)
    assert back.name == "loop" and back.connections == system.connections
    assert [c.name for c in back.components] == ["plant", "controller"]
    for original, read in zip(system.components, back.components):
        assert read.parameters == original.parameters  # exact floats, e.g. 0.1 + 0.2
        assert read.fmu.read_bytes() == original.fmu.read_bytes()
    assert [e.targets for e in back.external_inputs] == [("controller.r",)]
    a = run(system, 0.1, H, record=RECORD)
    b = run(back, 0.1, H, record=RECORD)
    for name in RECORD:
        np.testing.assert_array_equal(a[name], b[name])
    # Without the signal the external input is reported, not silently left at its start.
    unsignalled, _ = read_ssp(path, extract_to=tmp_path / "y")
    with pytest.raises(SystemCheckError, match="no signal"):
        unsignalled.check()


def run_in_libcosim(ssp_path, names, n_steps):
    """Run an .ssp in libcosim with its own DefaultExperiment step; samples at steps 0..n."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)  # its default debug log floods the test output
    execution = CosimExecution.from_ssp_file(str(ssp_path))
    observer = CosimObserver.create_time_series()
    assert execution.add_observer(observer)
    # libcosim numbers slaves in its own (hash-map) order: look them up by name.
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs = {}
    for name in names:
        component, variable = name.split(".", 1)
        variables = {v.name.decode(): v.reference for v in execution.slave_variables(index[component])}
        refs[name] = (index[component], variables[variable])
        observer.start_time_series(index[component], variables[variable], CosimVariableType.REAL)
    assert execution.step(n_steps)
    series = {}
    for name, (slave, ref) in refs.items():
        # libcosimpy 0.0.6 trims samples by counting zero step numbers, which drops one sample
        # when step 0 is included: read step 0 and steps 1..n separately.
        _, _, first = observer.time_series_real_samples(slave, ref, 0, 2)
        times, steps, rest = observer.time_series_real_samples(slave, ref, 1, n_steps)
        assert list(steps) == list(range(1, n_steps + 1))
        series[name] = np.array(list(first) + list(rest))
    return series


def test_ssp_runs_in_libcosim_and_agrees_with_jacobi(toys, tmp_path):
    pytest.importorskip("libcosimpy")
    n = 500
    system = closed_loop(toys)
    path = tmp_path / "closed_loop.ssp"
    ours = run(system, n * H, H, record=["plant.y", "controller.u"], ssp_path=path)
    theirs = run_in_libcosim(path, ["plant.y", "controller.u"], n)
    for name in ("plant.y", "controller.u"):
        # Same Jacobi semantics and the same floating-point operations in the FMUs: libcosim's
        # nanosecond time points only change what the toys ignore (the communication point).
        np.testing.assert_allclose(theirs[name], ours[name], rtol=0, atol=1e-12)


def test_progress_bar_on_request_and_silent_by_default(toys, capsys):
    run(closed_loop(toys), 3000 * H, H, record=["plant.y"], progress=True)
    assert "steps/s" in capsys.readouterr().err
    run(closed_loop(toys), 3000 * H, H, record=["plant.y"])  # short run: no bar before 2 s
    assert capsys.readouterr().err == ""


def _ssd_of(path):
    with zipfile.ZipFile(path) as archive:
        return archive.read("SystemStructure.ssd")


def test_written_ssp_validates_against_the_ssp_1_0_schemas(toys, tmp_path):
    """Issue 10: checked with the standard's XML schemas (the copy FMPy ships), not by eye;
    a system with no connections gets no empty ssd:Connections (the schema rejects it)."""
    from lxml import etree

    from avis.harness.ssp import _schema_folder, ssd_schema_problems

    schema = etree.XMLSchema(etree.parse(str(_schema_folder() / "SystemStructureDescription.xsd")))
    loop = System(
        [Component("plant", toys["avis_toy_lowpass"], {"tau": 0.3}),
         Component("controller", toys["avis_toy_gain"], {"k": 0.5})],
        [Connection("plant.y", "controller.y"), Connection("controller.u", "plant.u")],
        external_inputs=[ExternalInput("controller.r", np.zeros(11))], name="loop")
    alone = System([Component("plant", toys["avis_toy_lowpass"])], [],
                   keep_start=["plant.u"], name="alone")
    for system in (loop, alone):
        ssd = _ssd_of(write_ssp(system, tmp_path / f"{system.name}.ssp", stop_time=0.01, step=H))
        assert schema.validate(etree.fromstring(ssd)), schema.error_log
        assert ssd_schema_problems(ssd) == []
    assert b"Connections" not in _ssd_of(tmp_path / "alone.ssp")
    # the check can fail: the empty element the writer used to emit is rejected
    broken = _ssd_of(tmp_path / "alone.ssp").replace(
        b"</ssd:Elements>", b"</ssd:Elements>\n    <ssd:Connections/>")
    assert ssd_schema_problems(broken) and not schema.validate(etree.fromstring(broken))


def test_reused_extractions_unzip_each_fmu_once_and_again_when_it_changes(toys, tmp_path,
                                                                           monkeypatch):
    """reuse_extracted_fmus(): later masters reuse the folders (extract_fmu called once per
    FMU, not per master), the results are the same bit for bit, a rewritten FMU file is
    unzipped again, and turning it off removes the folders and unzips per master again."""
    import shutil

    import avis.harness.master as master_module
    from avis.harness.master import Master, reuse_extracted_fmus

    calls = []
    original = master_module.extract_fmu

    def counting(fmu, directory, index):
        calls.append(Path(fmu).name)
        return original(fmu, directory, index)

    monkeypatch.setattr(master_module, "extract_fmu", counting)
    system = closed_loop(toys)
    with Master(system) as m:
        fresh = m.run(50 * H, H, record=RECORD)
    assert len(calls) == 2
    reuse_extracted_fmus()
    try:
        results = []
        for _ in range(3):
            with Master(system) as m:
                results.append(m.run(50 * H, H, record=RECORD))
        assert len(calls) == 4, calls  # once more per FMU, then reused
        folders = list(master_module._REUSED[0].folders.values())
        assert all(f.is_dir() for f in folders) and len(folders) == 2
        for r in results:
            for name in RECORD:
                np.testing.assert_array_equal(r[name], fresh[name])
        # the plant FMU rewritten (another file at the same path): unzipped again
        copy = tmp_path / "plant.fmu"
        shutil.copy(toys["avis_toy_lowpass"], copy)
        moved = System([Component("plant", copy, {"tau": TAU, "gain": GAIN, "y0": Y0}),
                        system.components[1]], system.connections,
                       keep_start=["controller.r"], name="copy")
        with Master(moved) as m:
            m.run(5 * H, H, record=RECORD)
        assert len(calls) == 5
        os.utime(copy, ns=(1, 1))  # same path and size, another modification time
        with Master(moved) as m:
            m.run(5 * H, H, record=RECORD)
        assert len(calls) == 6, calls
    finally:
        reuse_extracted_fmus(False)
    assert not master_module._REUSED and not any(f.exists() for f in folders)
    with Master(system) as m:
        m.run(5 * H, H, record=RECORD)
    assert len(calls) == 8


def test_an_fmu_instantiable_once_per_process_is_not_reused(toys, monkeypatch):
    """With reuse on, an FMU whose model description says
    canBeInstantiatedOnlyOncePerProcess still gets a folder of its own per master."""
    from types import SimpleNamespace

    import avis.harness.master as master_module
    from avis.harness.master import Master, reuse_extracted_fmus

    once = SimpleNamespace(coSimulation=SimpleNamespace(canBeInstantiatedOnlyOncePerProcess=True))
    fmu = Path(toys["avis_toy_gain"])
    reuse_extracted_fmus()
    try:
        with Master(closed_loop(toys)) as a, Master(closed_loop(toys)) as b:
            assert a._unzip(fmu, once) != b._unzip(fmu, once)
        with Master(closed_loop(toys)) as c, Master(closed_loop(toys)) as d:
            assert c._unzip(fmu, None) == d._unzip(fmu, None)  # reused when not flagged
        assert len(master_module._REUSED[0].folders) == 1
    finally:
        reuse_extracted_fmus(False)
