"""The paper's actuator-drive tests (its section 3, Table 1) run on a plant FMU by co-simulation.

For each test, one band-limited random voltage u(t) times the test's weights drives the
plant's actuators (``v_Ar = w_r u``, held over each step by the master). The paper's
external accelerometer "is converted into displacement X using a signal conditioner";
the plant output ``disp_<point>_<axis>`` is that conditioner's output for an ideal
double integration, and the FRF written is X/V (m/V), H1 by Welch averaging:

* ideal conditioner (default): the displacement output as it is;
* real conditioner (``conditioner_highpass_hz``): a 2nd-order Butterworth high-pass at
  that corner (bilinear transform, applied causally as analog electronics would). The
  conditioner filters the acceleration before integrating it; both are linear, so the
  same filter is applied to the displacement. The FRF carries the roll-off:
  |H_hp| = 0.707 and +90 degrees at the corner, +180 degrees and -40 dB/decade below.
* sensor noise (``sensor_noise``, m/s^2 rms, white over 0 .. fs/2) is accelerometer
  noise: it is synthesised in acceleration and integrated twice like the signal.

The master holds the voltage over each step (a DAC's staircase). An analyser measuring
the analog drive would see the staircase, so the H1 against the voltage samples is
divided by the hold's response sinc(f h) e^{-j pi f h}
(:func:`avis.spectra.zero_order_hold_response`): the campaign then holds the table's
continuous X/V (aliases of the 1 kHz sampling are below 0.1 % under 25 Hz). The
displacement output is a state of the plant (no direct feedthrough), so no
half-step artefact of the acceleration's feedthrough enters.

Random ground (base) motion, uncorrelated with the drive, enters through the plant's
base inputs. Seeds are recorded in the campaign (``Campaign.extra["measurement"]`` and
each test's ``seeds``), so a campaign can be measured again bit for bit.

``avis measure`` (src/avis/cli/measure.py) is a thin command over :func:`measure_campaign`.
"""

from __future__ import annotations

import hashlib
import math
import sys
import time as _time
import tomllib
import zipfile
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from avis.errors import MeasureError
from avis.identification.campaign import Campaign, FrfTest
from avis.identification.campaign_io import TimeSeries
from avis.identification.table1 import TABLE1_TESTS
from avis.physics import COORDINATES, reference_table, table_from_dict
from avis.physics.effects import table_effects
from avis.spectra import h1_estimate, zero_order_hold_response

from .disturbances import band_limited_random
from .fmu_instance import fmu_file_problems
from .master import Master
from .measure_options import GroundNoise, MeasureOptions
from .results import sha256_of_file
from .system import Component, ExternalInput, System

__all__ = ["GroundNoise", "MeasureOptions", "MeasureError", "measure_campaign",
           "coherence_summary"]

_AXES = ("x", "y", "z")


def _test_seeds(seed: int, index: int) -> dict[str, int]:
    """Independent streams for the drive, the ground and the sensor of test ``index``."""
    state = np.random.SeedSequence([seed, index]).generate_state(3, dtype=np.uint32)
    return {"drive": int(state[0]), "ground": int(state[1]), "sensor": int(state[2])}


def _fmu_table(plant_fmu: Path):
    """(table description embedded in the plant FMU (resources/table.toml), SHA-256 of
    that file's text or None when the FMU carries none: then the reference table)."""

    with zipfile.ZipFile(plant_fmu) as z:
        if "resources/table.toml" not in z.namelist():
            return reference_table(), None
        raw = z.read("resources/table.toml")
    table = table_from_dict(tomllib.loads(raw.decode("utf-8")),
                            source=f"{plant_fmu}!resources/table.toml")
    return table, hashlib.sha256(raw).hexdigest()


def _name_problems(plant_table, model_table) -> list[str]:
    """Names the campaign's model table must share with the measured plant's table."""
    problems = []
    for what, attribute in (("actuators", "actuator_names"), ("measurement points", "point_names"),
                            ("accelerometers", "accelerometer_names")):
        got, want = tuple(getattr(model_table, attribute)), tuple(getattr(plant_table, attribute))
        if got != want:
            problems.append(f"model table {model_table.name!r}: {what} {', '.join(got)} differ from "
                            f"the plant FMU's ({', '.join(want)}); give the nominal table of "
                            "this plant (measure --table FILE)")
    return problems


def coherence_summary(frequency_hz: np.ndarray, coherence: np.ndarray,
                      band: tuple[float, float] = (2.5, 20.0), threshold: float = 0.9) -> dict:
    """How clean a test is in ``band`` (Hz, default the paper's fitting band): the fraction
    of its bins with coherence above ``threshold``, the median and the minimum (NaN when
    no bin lies in the band). The minimum alone reads as a failure whenever one bin sits
    on an anti-resonance, which is where a single-input test loses coherence anyway."""
    in_band = (frequency_hz >= band[0]) & (frequency_hz <= band[1])
    if not in_band.any():
        return {"band_hz": list(band), "fraction_above": math.nan, "threshold": threshold,
                "median": math.nan, "min": math.nan}
    c = coherence[in_band]
    return {"band_hz": list(band), "fraction_above": float(np.mean(c > threshold)),
            "threshold": threshold, "median": float(np.median(c)), "min": float(np.min(c))}


def _response_output(test, table, outputs: set[str]) -> tuple[str, float] | str:
    """(plant displacement output, sign) for the test's response, or the reason it
    cannot be measured."""
    point, direction = test.point, test.direction
    if not isinstance(point, str) or point not in table.point_names:
        return (f"test {test.id}: response point {point!r} is not a measurement point of the "
                f"table ({', '.join(table.point_names)}); the plant FMU has accelerations only there")
    if not isinstance(direction, str) or direction.lstrip("+-") not in _AXES:
        return (f"test {test.id}: direction {direction!r} is not an axis; the plant FMU's "
                f"accelerometer outputs are along x, y and z")
    name = f"disp_{point}_{direction.lstrip('+-')}"
    if name not in outputs:
        return f"test {test.id}: the plant FMU has no output {name!r}"
    return name, -1.0 if direction.startswith("-") else 1.0


def measure_campaign(plant_fmu: str | Path, tests: Sequence | None = None,
                     options: MeasureOptions | None = None, *, name: str = "measured",
                     description: str | None = None,
                     progress: Callable[[str], None] | None = None,
                     model_table=None):
    """Run the actuator-drive ``tests`` (default: Table 1) on ``plant_fmu``.

    Returns ``(campaign, timeseries)``: a :class:`~avis.identification.campaign.Campaign`
    of X/V FRFs (m/V) on ``options.band`` with coherence and averages, and the recorded
    time series by test id (empty unless ``options.keep_timeseries``). ``progress`` gets
    one line per test (default: printed to stderr; pass ``lambda s: None`` to silence).
    Raises :class:`MeasureError` naming every test that cannot be measured.

    ``model_table``: the campaign's table, i.e. the known geometry and the start values
    of a later fit (default: the reference table). The table the plant FMU was built
    from is *not* handed on: a fit starting from it would start from the answer. It is
    recorded in ``extra["measurement"]`` (``plant_table``, ``plant_table_sha256``,
    ``plant_table_effects``) so the campaign still says what was measured.
    """
    plant_fmu = Path(plant_fmu)
    tests = TABLE1_TESTS if tests is None else tuple(tests)
    options = MeasureOptions() if options is None else options
    say = progress if progress is not None else (lambda s: print(s, file=sys.stderr, flush=True))
    md = _plant_description(plant_fmu)
    table, table_sha256 = _fmu_table(plant_fmu)
    model_table = reference_table() if model_table is None else model_table
    variables = {v.name: v for v in md.modelVariables}
    plans = _plan_tests(tests, table, model_table, variables)

    campaign_tests = []
    kept = {}
    for index, (test, output, sign) in enumerate(plans):
        started = _time.perf_counter()
        frf_test, series, driven = _measure_test(plant_fmu, variables, test, output, sign,
                                                 index, options)
        campaign_tests.append(frf_test)
        if series is not None:
            kept[test.id] = series
        quality = coherence_summary(frf_test.frequency_hz, frf_test.coherence)
        say(f"test {test.id} ({index + 1}/{len(plans)}): drive "
            f"{' '.join(f'{a}={w:+g}' for a, w in driven)}, response {output}, "
            f"{frf_test.averages} averages, coherence in 2.5-20 Hz above 0.9 in "
            f"{100 * quality['fraction_above']:.0f} % of the band (median "
            f"{quality['median']:.3f}), {_time.perf_counter() - started:.1f} s")
    measurement = {"plant_fmu": plant_fmu.name, "plant_fmu_sha256": sha256_of_file(plant_fmu),
                   "model": md.modelName, "plant_table": table.name,
                   "plant_table_sha256": table_sha256 or "reference table (none embedded)",
                   "plant_table_effects": _table_effect_ids(table),
                   "model_table": model_table.name, **options.record()}
    text = description or (f"Actuator-drive tests measured by co-simulation of {plant_fmu.name}: "
                           "band-limited random voltage, external accelerometer converted to "
                           "displacement, H1 by Welch averaging")
    return Campaign(name, text, model_table, tuple(campaign_tests), None,
                    {"measurement": measurement}), kept


def _plant_description(plant_fmu: Path):
    """The plant FMU's model description (FMPy), once the FMU is known to run here."""
    from fmpy import read_model_description

    if not plant_fmu.is_file():
        raise MeasureError([f"plant FMU {plant_fmu} does not exist"])
    unusable = fmu_file_problems(plant_fmu)
    if unusable:
        raise MeasureError([f"plant FMU {p}" for p in unusable])
    try:
        md = read_model_description(str(plant_fmu), validate=False)
    except Exception as error:  # noqa: BLE001 - fmpy raises several types for a bad XML
        raise MeasureError([f"plant FMU {plant_fmu}: cannot read its modelDescription.xml: "
                            f"{error}"]) from None
    unusable = fmu_file_problems(plant_fmu, md) if md.coSimulation is not None else \
        [f"{plant_fmu}: no CoSimulation interface"]
    if unusable:
        raise MeasureError([f"plant FMU {p}" for p in unusable])
    return md


def _plan_tests(tests: Sequence, table, model_table, variables: Mapping) -> list[tuple]:
    """``(test, plant output, sign)`` of every test; one MeasureError for every test that
    cannot be measured on this plant."""
    outputs = {n for n, v in variables.items() if v.causality == "output"}
    problems: list[str] = []
    plans = []
    for test in tests:
        unknown = [a for a in test.drive if a not in table.actuator_names]
        if unknown:
            problems.append(f"test {test.id}: unknown actuator(s) {', '.join(unknown)} "
                            f"(the FMU's table has {', '.join(table.actuator_names)})")
        if not any(float(w) for w in test.drive.values()):
            problems.append(f"test {test.id}: drive weights are all zero")
        where = _response_output(test, table, outputs)
        if isinstance(where, str):
            problems.append(where)
        else:
            plans.append((test, *where))
    if len({t.id for t in tests}) != len(tests):
        problems.append("test ids are not unique")
    problems += _name_problems(table, model_table)
    if problems:
        raise MeasureError(problems)
    return plans


def _drive_inputs(test, options: MeasureOptions, seeds: Mapping[str, int], total: float):
    """The drive voltage u, the driven ``(actuator, weight)`` and the columns of every
    external input (actuator voltages, and the ground motion when there is any)."""
    h = options.step_s
    f_lo, f_hi = options.band
    ground = options.ground_noise
    unit = band_limited_random(lambda f: np.ones_like(f), total, h, quantity="displacement",
                               axes=("x",), f_lo=f_lo, f_hi=f_hi, seed=seeds["drive"])
    u = unit.position[:, 0] * (options.drive_rms_v / float(np.std(unit.position[:, 0])))
    driven = [(a, float(w)) for a, w in test.drive.items() if float(w) != 0.0]
    columns = {f"plant.v_{a}": w * u for a, w in driven}
    if ground is not None and ground.rms_m > 0:
        s0 = ground.psd_level()
        motion = band_limited_random(lambda f: s0 * (f / ground.f_lo) ** -ground.slope, total, h,
                                     quantity="displacement", axes=ground.axes, f_lo=ground.f_lo,
                                     f_hi=ground.f_hi, seed=seeds["ground"])
        for c in ground.axes:
            i = COORDINATES.index(c)
            columns[f"plant.base_{c}"] = motion.position[:, i]
            columns[f"plant.base_{c}_dot"] = motion.rate[:, i]
    return u, driven, columns


def _sensed(x: np.ndarray, options: MeasureOptions, seed: int, total: float) -> np.ndarray:
    """The plant's displacement as the conditioner outputs it: with the accelerometer's
    noise and the conditioner's high-pass when the options ask for them."""
    from scipy import signal

    h = options.step_s
    fs = 1.0 / h
    f_lo, f_hi = options.band
    if options.sensor_noise > 0:
        # White accelerometer noise (one-sided PSD 2 sigma^2 / fs), integrated twice
        # like the signal; only its part near the band matters to the estimate.
        noise = band_limited_random(lambda f: np.full_like(f, 2.0 * options.sensor_noise ** 2 / fs),
                                    total, h, quantity="acceleration", axes=("x",),
                                    f_lo=0.5 * f_lo, f_hi=min(2.0 * f_hi, 0.45 * fs), seed=seed)
        x = x + noise.position[: x.size, 0]
    if options.conditioner_highpass_hz is not None:
        hp = signal.butter(2, options.conditioner_highpass_hz, btype="highpass", fs=fs, output="sos")
        x = signal.sosfilt(hp, x)
    return x


def _measure_test(plant_fmu: Path, variables: Mapping, test, output: str, sign: float,
                  index: int, options: MeasureOptions):
    """Drive, co-simulate and estimate one test: its FrfTest, its time series (None unless
    ``options.keep_timeseries``) and the driven ``(actuator, weight)``."""
    h = options.step_s
    total = options.settle_s + options.duration_s
    n_steps = int(round(total / h))
    fs = 1.0 / h
    f_lo, f_hi = options.band
    seeds = _test_seeds(options.seed, index)
    u, driven, columns = _drive_inputs(test, options, seeds, total)
    targets = tuple(columns)
    inputs = [n for n, v in variables.items() if v.causality == "input"]
    keep = tuple(f"plant.{n}" for n in inputs if f"plant.{n}" not in columns)
    system = System([Component("plant", plant_fmu, {})], (),
                    (ExternalInput(targets, np.column_stack([columns[t] for t in targets])),),
                    keep, f"identification_test_{test.id}")
    record = f"plant.{output}"
    with Master(system) as master:
        result = master.run(n_steps * h, h, record=[record], progress=False,
                            seeds={"drive": seeds["drive"], "ground": seeds["ground"],
                                   "sensor": seeds["sensor"]})
    x = _sensed(sign * result[record], options, seeds["sensor"], total)
    keep_rows = slice(int(round(options.settle_s / h)), x.size)
    u_kept, x_kept = u[: x.size][keep_rows], x[keep_rows]
    est = h1_estimate(u_kept, x_kept, fs, segment_s=options.segment_s, overlap=options.overlap)
    est = est.band(f_lo, f_hi)
    X = est.H / zero_order_hold_response(est.frequency_hz, h)
    extra = {"seeds": seeds, "plant_output": output, "hold_corrected_s": h, "conditioner": (
        "ideal double integration" if options.conditioner_highpass_hz is None else
        f"2nd-order Butterworth high-pass at {options.conditioner_highpass_hz:g} Hz, "
        "then double integration")}
    frf_test = FrfTest(test.id, dict(test.drive), test.point, test.direction, "displacement",
                       est.frequency_hz, X, est.coherence, est.averages, options.drive_rms_v,
                       extra)
    series = None
    if options.keep_timeseries:
        series = TimeSeries(result.time[keep_rows], {a: w * u_kept for a, w in driven}, x_kept,
                            "displacement", options.segment_s, options.overlap, (f_lo, f_hi), h)
    return frf_test, series, driven


def _table_effect_ids(table) -> list[str]:
    """The ids of a table's ``[[effect]]`` entries, in their order."""

    return [effect.id for effect, _values in table_effects(table)]
