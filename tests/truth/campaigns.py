"""Campaign generator: draw a truth (a perturbed table plus effects), measure the twelve
Table 1 tests on it, write an avis campaign folder and its truth beside it.

    python -m tests.truth.campaigns OUT_DIR --classes clean,back_emf --per-class 2 [--seed 1]

The truth of a campaign (`truth.json`): its class, the effects with every value, the
perturbed table parameters and the noise. The campaign's own table (`table.toml`) is
the NOMINAL table, Table 1, what the engineer believes.

Perturbation: every unknown of Table 1 (e1..e8, ks, kt, kr, d1, d3..d6, Ixx, Iyy,
Izz, L6) is multiplied by 1 +- 0.03 with a random sign; d2 = d1 as the paper assumes;
the mass m and L1..L5 are exact (the paper treats them as known).

Measurement: the twelve tests (drive per volt, external accelerometer at M1..M3 along
x or z through a conditioner giving displacement), uniform grid 0.5-100 Hz at 0.25 Hz
(a Welch segment of 4 s). Linear truths are "measured" in the frequency domain by
drawing each Welch segment's spectra (measurement.h1_from_spectra, 30 averages);
friction and hardening truths are simulated in the time domain (timedomain.simulate,
60 s records after 2 s of settling, Welch with 4 s Hann segments and 50 % overlap:
29 averages) at 1 V rms, with tests 1, 8 and 12 repeated at 0.3 V.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import effects as fx
from .measurement import MEASURED_BAND_HZ, NoiseSpec, h1_from_spectra
from .model import TruthModel
from .table import ACTUATORS, NOMINAL, TABLE1_TESTS, UNKNOWNS
from .timedomain import TimeDomainSpec, TimeTest, simulate, welch_h1

__all__ = ["CLASSES", "CATALOG_FREE_CLASSES", "Truth", "draw_truth", "measure", "write_campaign",
           "generate", "frequency_grid", "nominal_table_toml", "REPEATED_TESTS", "LOW_LEVEL_V"]

REPEATED_TESTS = ("1", "8", "12")
LOW_LEVEL_V = 0.3
GRID_STEP_HZ = 0.25


def frequency_grid() -> np.ndarray:
    lo, hi = MEASURED_BAND_HZ
    return np.round(np.arange(lo, hi + GRID_STEP_HZ / 2, GRID_STEP_HZ), 10)


def _logu(rng, lo, hi):
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def _unit(rng):
    v = rng.standard_normal(3)
    return v / np.linalg.norm(v)


# ---- effect draws: magnitudes over wide physical ranges --------------------------------
def draw_sensor_highpass(rng, p):
    return fx.SensorHighPass(f_c_hz=_logu(rng, 0.1, 3.0), order=int(rng.choice([1, 2])))


def draw_reaction_mass(rng, p):
    acts = tuple(range(8)) if rng.random() < 0.5 else (int(rng.integers(8)),)
    if rng.random() < 0.5:       # inertial: the coil mass hangs on the plate only
        return fx.ReactionMass(acts, _logu(rng, 0.05, 0.5), _logu(rng, 1.5, 8.0),
                               float(rng.uniform(0.05, 0.3)), 0.0)
    return fx.ReactionMass(acts, _logu(rng, 0.05, 0.5), _logu(rng, 15.0, 80.0),
                           float(rng.uniform(0.05, 0.3)), float(rng.uniform(0.3, 0.9)))


def draw_actuator_lag(rng, p):
    fc = _logu(rng, 30.0, 300.0)
    return fx.ActuatorLag(tuple(float(fc * rng.uniform(0.9, 1.1)) for _ in ACTUATORS))


def draw_time_delay(rng, p):
    return fx.TimeDelay(_logu(rng, 0.2e-3, 3e-3))


def draw_cm_offset(rng, p):
    return fx.CentreOfMassOffset(tuple(float(v) for v in _unit(rng) * _logu(rng, 3e-3, 25e-3)))


def draw_misalignment(rng, p):
    while True:
        a = _unit(rng)
        if abs(a[0]) < 0.9 and abs(a[2]) < 0.9:   # a tilt that shows on x and z readings
            break
    return fx.Misalignment(float(rng.uniform(1.0, 5.0)), tuple(float(v) for v in a))


def draw_compliant_base(rng, p):
    mb = _logu(rng, 2.0, 40.0)
    L1, L2, L3, hb = p["L1"], p["L2"], p["L3"], 0.04
    inertia = tuple(float(v * rng.uniform(0.7, 1.3)) for v in (
        mb * (L2**2 + hb**2) / 12, mb * (L1**2 + hb**2) / 12, mb * (L1**2 + L2**2) / 12))
    feet = tuple((sx * 0.55 * L1, sy * 0.55 * L2, -L3 - hb)
                 for sx, sy in [(1, 1), (-1, 1), (-1, -1), (1, -1)])
    f_z = _logu(rng, 20.0, 150.0)                  # the frame alone bouncing on the floor
    f_h = f_z * rng.uniform(0.4, 1.0)
    kz, kh = mb * (2 * np.pi * f_z) ** 2 / 4, mb * (2 * np.pi * f_h) ** 2 / 4
    zeta = rng.uniform(0.02, 0.15)
    cz, ch = 2 * zeta * np.sqrt(kz * mb / 4), 2 * zeta * np.sqrt(kh * mb / 4)
    return fx.CompliantBase(mb, inertia, (0.0, 0.0, -L3 - hb / 2), feet,
                            (float(kh), float(kh), float(kz)), (float(ch), float(ch), float(cz)))


SHAPES = ("twist", "bending_about_x", "bending_about_y")


def draw_plate_mode_in_band(rng, p):
    shapes = rng.permutation(SHAPES)
    modes = [(str(shapes[0]), _logu(rng, 45.0, 90.0), _logu(rng, 0.005, 0.05))]
    if rng.random() < 0.5:
        modes.append((str(shapes[1]), _logu(rng, 120.0, 300.0), _logu(rng, 0.005, 0.05)))
    return fx.PlateModes(tuple(modes))


def draw_plate_mode_above_band(rng, p):
    shapes = rng.permutation(SHAPES)
    count = int(rng.integers(1, 3))
    return fx.PlateModes(tuple((str(shapes[i]), _logu(rng, 120.0, 300.0), _logu(rng, 0.005, 0.05))
                               for i in range(count)))


def draw_mount_damping(rng, p):
    return fx.MountDamping(tuple(tuple(_logu(rng, 20.0, 250.0) for _ in range(3)) for _ in range(4)))


def draw_back_emf(rng, p):
    kb = _logu(rng, 2.0, 10.0)
    return fx.BackEmf(tuple(float(kb * rng.uniform(0.9, 1.1)) for _ in ACTUATORS))


def draw_friction(rng, p):
    where = rng.choice(["mounts", "actuators", "both"])
    fm = _logu(rng, 0.05, 0.4) if where in ("mounts", "both") else 0.0
    fa = _logu(rng, 0.03, 0.3) if where in ("actuators", "both") else 0.0
    return fx.Friction(fm, fa)


def draw_hysteretic_mounts(rng, p):
    return fx.HystereticMounts(float(rng.uniform(0.05, 0.25)), float(rng.uniform(0.3, 0.8)))


def draw_hardening_mounts(rng, p):
    # 3 k3 z^2 / ks = ratio at z = 0.2 mm, near the rms axial mount stroke at 1 V.
    ratio = _logu(rng, 0.1, 0.6)
    return fx.HardeningMounts(float(ratio * p["ks"] / (3 * (2e-4) ** 2)))


SINGLE_DRAWS = {
    "sensor_highpass": draw_sensor_highpass,
    "reaction_mass": draw_reaction_mass,
    "actuator_lag": draw_actuator_lag,
    "time_delay": draw_time_delay,
    "cm_offset": draw_cm_offset,
    "misalignment": draw_misalignment,
    "compliant_base": draw_compliant_base,
    "plate_mode_in_band": draw_plate_mode_in_band,
    "plate_mode_above_band": draw_plate_mode_above_band,
    "mount_damping": draw_mount_damping,
    "back_emf": draw_back_emf,
    "friction": draw_friction,
    "hysteretic_mounts": draw_hysteretic_mounts,
    "hardening_mounts": draw_hardening_mounts,
}
# Effects no avis catalog holds: the right verdict is "unexplained".
CATALOG_FREE_CLASSES = ("hysteretic_mounts", "hardening_mounts")
# Pairs are drawn among the linear, catalog-held effects.
PAIR_MEMBERS = ("sensor_highpass", "reaction_mass", "actuator_lag", "time_delay", "cm_offset",
                "misalignment", "compliant_base", "plate_mode_in_band", "mount_damping",
                "back_emf")
CLASSES = ("clean", *SINGLE_DRAWS, "pair")


@dataclass
class Truth:
    """What a campaign really is."""

    cls: str
    seed: int
    case: int
    params: dict
    perturbation: dict
    effects: list
    noise: NoiseSpec
    repeats: bool

    @property
    def time_domain(self) -> bool:
        return any(e.time_domain for e in self.effects)

    def model(self, with_effects: bool = True) -> TruthModel:
        return TruthModel(self.params, self.effects if with_effects else ())


def _campaign_rng(seed: int, cls: str, case: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(cls.encode()), case]))


def draw_truth(cls: str, seed: int, case: int) -> Truth:
    """The truth of campaign `case` of class `cls` for a seed (deterministic)."""
    if cls not in CLASSES:
        raise ValueError(f"class {cls!r}: not one of {', '.join(CLASSES)}")
    rng = _campaign_rng(seed, cls, case)
    signs = rng.choice([-1.0, 1.0], size=len(UNKNOWNS))
    params = dict(NOMINAL)
    perturbation = {}
    for name, s in zip(UNKNOWNS, signs):
        params[name] = NOMINAL[name] * (1 + 0.03 * s)
        perturbation[name] = 0.03 * s
    params["d2"] = params["d1"]
    if cls == "clean":
        effects = []
    elif cls == "pair":
        a, b = rng.choice(PAIR_MEMBERS, size=2, replace=False)
        effects = [SINGLE_DRAWS[str(a)](rng, params), SINGLE_DRAWS[str(b)](rng, params)]
    else:
        effects = [SINGLE_DRAWS[cls](rng, params)]
    noise = NoiseSpec(ground_rms_m=_logu(rng, 3e-6, 30e-6),
                      sensor_noise_ms2=_logu(rng, 2e-4, 2e-3),
                      amplifier_noise_ratio=_logu(rng, 1e-3, 1e-2),
                      averages=30)
    time_domain = any(e.time_domain for e in effects)
    repeats = time_domain or (cls in ("clean", "mount_damping", "back_emf") and case % 2 == 1)
    return Truth(cls, seed, case, params, perturbation, effects, noise, repeats)


@dataclass
class MeasuredTest:
    id: str
    drive: dict
    point: str
    direction: str
    level_v: float
    f_hz: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    averages: int


def campaign_tests(repeats: bool) -> list[tuple[str, dict, str, str, float]]:
    tests = [(tid, d, pt, ax, 1.0) for tid, d, pt, ax in TABLE1_TESTS]
    if repeats:
        tests += [(f"{tid}_{LOW_LEVEL_V:g}V", d, pt, ax, LOW_LEVEL_V)
                  for tid, d, pt, ax in TABLE1_TESTS if tid in REPEATED_TESTS]
    return tests


def measure(truth: Truth, td_spec: TimeDomainSpec | None = None, progress=None):
    """Measure the campaign's tests on the truth; returns (tests, info)."""
    rng = _campaign_rng(truth.seed, truth.cls + "/measure", truth.case)
    model = truth.model()
    tests = campaign_tests(truth.repeats)
    f = frequency_grid()
    out, info = [], {}
    if truth.time_domain:
        spec = td_spec or TimeDomainSpec()
        tt = [TimeTest(d, pt, ax, lv) for _, d, pt, ax, lv in tests]
        u, y, info = simulate(model, tt, spec, truth.noise, rng, progress)
        fw, H, coh, nseg = welch_h1(u, y, spec)
        if not np.allclose(fw, f):
            raise RuntimeError("Welch bins are not the campaign grid")
        info = {**info, "method": "time domain + Welch", **spec.to_dict()}
        for i, (tid, d, pt, ax, lv) in enumerate(tests):
            out.append(MeasuredTest(tid, d, pt, ax, lv, f, H[i], coh[i], int(nseg)))
    else:
        s = 2j * np.pi * f
        S = model.sensor_filter(s)
        for tid, d, pt, ax, lv in tests:
            H = model.frequency_response(f, d, pt, ax)
            T = [model.ground_response(f, pt, ax, j) for j in range(3)]
            H1, coh = h1_from_spectra(rng, f, H, T, S, lv, truth.noise)
            out.append(MeasuredTest(tid, d, pt, ax, lv, f, H1, coh, truth.noise.averages))
        info = {"method": "frequency domain, H1 drawn from segment spectra",
                "averages": truth.noise.averages}
    return out, info


def effect_size(truth: Truth, tests: list[MeasuredTest]) -> float:
    """Chi-square per real residual of the measured data against the same perturbed
    table WITHOUT the effects, in units of the H1 standard deviation from coherence
    and averages: about 1 when the effect is invisible under the noise."""
    bare = truth.model(with_effects=False)
    chi2, count = 0.0, 0
    for t in tests:
        H0 = bare.frequency_response(t.f_hz, t.drive, t.point, t.direction)
        coh = np.clip(t.coherence, 1e-6, 1 - 1e-12)
        sigma = np.abs(t.H) * np.sqrt((1 - coh) / (2 * t.averages * coh))
        r = (t.H - H0) / sigma
        chi2 += float(np.sum(r.real**2 + r.imag**2))
        count += 2 * len(r)
    return chi2 / count


# ---- writing ---------------------------------------------------------------------------
def nominal_table_toml() -> str:
    """The nominal table (Table 1) as an avis-table/1 description."""
    n = NOMINAL
    acts = [("A1", '["L1/2", "L2/2", "-L3"]', "[0.0, 0.0, 1.0]"),
            ("A2", '["-L1/2", "L2/2", "-L3"]', "[0.0, 0.0, 1.0]"),
            ("A3", '["-L1/2", "-L2/2", "-L3"]', "[0.0, 0.0, 1.0]"),
            ("A4", '["L1/2", "-L2/2", "-L3"]', "[0.0, 0.0, 1.0]"),
            ("A5", '[0.0, "L4", "-L6"]', "[1.0, 0.0, 0.0]"),
            ("A6", '["-L4", 0.0, "-L6"]', "[0.0, 1.0, 0.0]"),
            ("A7", '[0.0, "-L5", "-L6"]', "[-1.0, 0.0, 0.0]"),
            ("A8", '["L5", 0.0, "-L6"]', "[0.0, -1.0, 0.0]")]
    lines = [
        'format = "avis-table/1"',
        'name = "nominal (Table 1)"',
        'description = "The seed paper\'s Table 1 with the reference geometry: what the engineer believes"',
        "",
        "[inertia]",
        *(f"{k} = {n[k]!r}" for k in ("m", "Ixx", "Iyy", "Izz")),
        "",
        "[lengths]",
        *(f"L{i} = {n[f'L{i}']!r}" for i in range(1, 7)),
        "",
        "[suspension]",
        *(f"{k} = {n[k]!r}" for k in ("ks", "kt", "kr")),
        "springs = [",
        '    { name = "S1", position = ["L1/2", "L2/2", "-L3"] },',
        '    { name = "S2", position = ["-L1/2", "L2/2", "-L3"] },',
        '    { name = "S3", position = ["-L1/2", "-L2/2", "-L3"] },',
        '    { name = "S4", position = ["L1/2", "-L2/2", "-L3"] },',
        "]",
        "",
        "[damping]",
        *(f"d{i} = {n[f'd{i}']!r}" for i in range(1, 7)),
    ]
    for i, (name, pos, d) in enumerate(acts):
        lines += ["", "[[actuator]]", f'name = "{name}"', f"position = {pos}",
                  f"direction = {d}", f"e = {n[f'e{i + 1}']!r}"]
    for i in range(8):
        lines += ["", "[[accelerometer]]", f'name = "acc{i + 1}"', f'at_actuator = "A{i + 1}"']
    for name, pos in [("M1", '["L1/2", "L2/2", "-L6"]'), ("M2", '["L1/2", 0.0, "-L6"]'),
                      ("M3", '[0.0, "L2/2", "-L6"]')]:
        lines += ["", "[[point]]", f'name = "{name}"', f"position = {pos}"]
    return "\n".join(lines) + "\n"


def _toml_drive(d: dict) -> str:
    return "{ " + ", ".join(f"{k} = {v!r}" for k, v in d.items()) + " }"


def write_campaign(folder: Path, truth: Truth, tests: list[MeasuredTest], info: dict) -> Path:
    """Write campaign.toml, table.toml, one CSV per test and truth.json."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "table.toml").write_text(nominal_table_toml())
    names = "+".join(e.id for e in truth.effects) or "none"
    toml = [
        'format = "avis-campaign/1"',
        f'name = "truth {truth.cls} {truth.case} (seed {truth.seed})"',
        f'description = "Independent truth model: class {truth.cls}, effects {names}; '
        f'see truth.json"',
        'table = "table.toml"',
        "",
        "[generator]",
        'by = "tests/truth (independent of avis)"',
        f'method = "{info.get("method", "")}"',
    ]
    for t in tests:
        csv = f"test_{t.id}.csv"
        toml += ["", "[[test]]", f'id = "{t.id}"', f"drive = {_toml_drive(t.drive)}",
                 f'response = {{ point = "{t.point}", direction = "{t.direction}" }}',
                 'quantity = "displacement"', f"level = {t.level_v!r}", f'data = "{csv}"']
        rows = [f"# truth model FRF, test {t.id}: displacement per volt (m/V), frequency in Hz",
                "frequency_hz,real,imag,coherence,averages"]
        rows += [f"{f:.17g},{h.real:.17g},{h.imag:.17g},{c:.17g},{t.averages}"
                 for f, h, c in zip(t.f_hz, t.H, t.coherence)]
        (folder / csv).write_text("\n".join(rows) + "\n")
    (folder / "campaign.toml").write_text("\n".join(toml) + "\n")
    record = {
        "class": truth.cls,
        "seed": truth.seed,
        "case": truth.case,
        "catalog_free": truth.cls in CATALOG_FREE_CLASSES,
        "effects": [e.to_dict() for e in truth.effects],
        "parameters": truth.params,
        "perturbation_relative": truth.perturbation,
        "mass_perturbed": False,
        "d2_equals_d1": True,
        "noise": truth.noise.to_dict(),
        "repeats_at_low_level": truth.repeats,
        "measurement": info,
        "effect_chi2_per_residual": effect_size(truth, tests),
        "modes_hz": truth.model().undamped_modes_hz().tolist(),
    }
    (folder / "truth.json").write_text(json.dumps(record, indent=2) + "\n")
    return folder


def generate(out: Path, classes, per_class: int, seed: int = 1, log=print) -> list[Path]:
    """Generate per_class campaigns of each class under out/<class>_<case>."""
    folders = []
    for cls in classes:
        for case in range(per_class):
            t0 = time.perf_counter()
            truth = draw_truth(cls, seed, case)
            tests, info = measure(truth)
            folder = write_campaign(Path(out) / f"{cls}_{case}", truth, tests, info)
            folders.append(folder)
            log(f"generated {folder.name}: {'+'.join(e.id for e in truth.effects) or 'clean'}, "
                f"{len(tests)} tests, {time.perf_counter() - t0:.1f} s")
    return folders


def parse_selection(ap: argparse.ArgumentParser, argv, per_class: int) -> argparse.Namespace:
    """Add ``--classes``, ``--per-class`` and ``--seed`` to ``ap`` and parse ``argv``; the
    chosen classes are ``classes`` (a list). Unknown classes are a usage error (exit 2)
    naming them."""
    ap.add_argument("--classes", default=",".join(CLASSES))
    ap.add_argument("--per-class", type=int, default=per_class)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    args.classes = [c for c in args.classes.split(",") if c]
    bad = [c for c in args.classes if c not in CLASSES]
    if bad:
        ap.error(f"unknown class(es): {', '.join(bad)} (known: {', '.join(CLASSES)})")
    return args


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.truth.campaigns", description=__doc__.split("\n")[0])
    ap.add_argument("out", type=Path)
    args = parse_selection(ap, argv, per_class=1)
    generate(args.out, args.classes, args.per_class, args.seed, log=lambda s: print(s, flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
