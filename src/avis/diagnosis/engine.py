"""The fits behind a diagnosis: the nominal refit, screening, full refits, start values.

:class:`RefitEngine` holds the campaign data, the fit set (the nominal parameters and
their ties) and the options, and performs the three kinds of fit :func:`.diagnose`
and :func:`.refit.add_effects` need:

* ``fit_nominal``: the nominal parameters alone (no effect);
* ``screen``: a candidate's effect parameters only, against the residual projected
  off the nominal fit's Jacobian (the misfit no small change of the nominal
  parameters can remove: a linearised profile), from the best few of several starts
  (each start is first evaluated once; only the most promising are fitted), then the
  nominal parameters' linearised step;
* ``refit``: every parameter free, from the screened point.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..physics import TableDescription
from ..physics.effects import available_effects, resolve_effect
from ..physics.effects.structure import SHAPE_NODES, plate_shape, twist_values
from .effect_fit import Candidate, CampaignData, FitOutcome, ParameterSpace, fit_parameters
from .parameters import parameter_candidates_for

__all__ = ["RefitEngine", "candidate_starts", "default_candidates", "START_VALUES",
           "REFINE_DIRECTIONS", "SCAN_FACTORS", "plate_mode_starts", "misfit_peaks", "resonance_starts",
           "frame_peak_starts", "frame_mode_starts", "StartFamily", "start_families"]


def _rm(m, f, zeta, contact):
    """A reaction mass m resonating at f; ``contact`` is the share of its suspension
    held by the lower plate (0: an inertial actuator on the plate alone)."""
    k = m * (2 * math.pi * f) ** 2
    d = 2 * zeta * math.sqrt(k * m)
    return {"m_a": m, "k_a": (1 - contact) * k, "d_a": (1 - contact) * d,
            "k_c": contact * k, "d_c": contact * d}


#: Shares of a reaction mass's suspension held by the lower plate in its starts: inertial,
#: half and half, mostly the lower plate's (a start at half misses a mass held mostly by
#: the lower plate: held-out seed 26, 0.84 on A8, screened to 50 per residual from the
#: half-and-half starts and to 1.07 from these)
RM_CONTACT = (0.0, 0.5, 0.85)


def _base(m, f_z, shear, rocking, torsion):
    """A frame of mass m on a floor: bounce at f_z, sway at ``shear`` f_z, rocking at
    ``rocking`` f_z and torsion at ``torsion`` times the sway (radii of gyration of a
    frame the size of the reference springs' pattern). A frame on feet near its corners
    rocks above its bounce and twists above its sway, by about the feet's distance over
    the radius of gyration (sqrt 3 for a uniform slab on corner feet)."""
    w = 2 * math.pi * f_z
    wh = shear * w
    r = (0.1, 0.12, 0.15)
    return {"m_b": m, "r_x": r[0], "r_y": r[1], "r_z": r[2], "depth": 0.02,
            "k_h": m * wh ** 2, "k_z": m * w * w, "k_rx": m * (r[0] * rocking * w) ** 2,
            "k_ry": m * (r[1] * rocking * w) ** 2, "k_rz": m * (r[2] * torsion * wh) ** 2,
            "h_e": 0.02, "beta_h": 0.1 / w, "beta_v": 0.1 / w}


_SIGNS3 = [(a, b, c) for a in (1, -1) for b in (1, -1) for c in (1, -1)]

#: Starts of the screening fits (SI values per start; parameters not listed start at
#: their typical value). The likelihood of resonances, delays and signs is multimodal,
#: so the grids are wide; each start costs one evaluation, and only the best
#: DiagnoseOptions.screen_starts of them are fitted.
START_VALUES: Mapping[str, tuple[Mapping[str, float], ...]] = {
    "time_delay": tuple({"tau": t} for t in (1e-4, 2e-4, 4e-4, 8e-4, 1.5e-3, 3e-3, 6e-3)),
    "actuator_lag": tuple({"tau": t} for t in (5e-5, 1e-4, 2e-4, 4e-4, 8e-4, 1.5e-3, 3e-3, 6e-3)),
    "sensor_highpass": tuple({"f_hp": f, "zeta_hp": z} for f in (0.05, 0.1, 0.2, 0.4, 0.8, 1.5, 3.0)
                             for z in (0.5, 0.707, 1.2)),
    "reaction_mass": tuple(_rm(m, f, z, contact) for m in (0.05, 0.2, 0.6)
                           for f in (2.0, 4.0, 8.0, 15.0, 30.0, 60.0, 120.0)
                           for z in (0.05, 0.2) for contact in RM_CONTACT),
    # frames from a light welded one to more than the plate's mass; the frame's own
    # bounce on the floor from 15 to 150 Hz
    "base_compliance": tuple(_base(m, f, sh, ro, to) for m in (1.5, 5.0, 15.0, 45.0)
                             for f in (15.0, 22.0, 32.0, 46.0, 68.0, 100.0, 150.0)
                             for sh in (0.45, 0.8) for ro in (1.2, 1.8) for to in (1.2, 1.9)),
    "cm_offset": tuple({"dx": sx * a, "dy": sy * a, "dz": sz * a}
                       for sx, sy, sz in _SIGNS3 for a in (4e-3, 12e-3)),
    "misalignment": tuple({"tilt_a": a, "tilt_b": b, "tilt_c": c} for a in (-0.03, 0.0, 0.03)
                          for b in (-0.03, 0.0, 0.03) for c in (-0.03, 0.0, 0.03)),
    "friction": ({"F_c": 0.1, "F_m": 0.0}, {"F_c": 0.0, "F_m": 0.1}, {"F_c": 0.05, "F_m": 0.05},
                 {"F_c": 0.3, "F_m": 0.3}, {"F_c": 0.6, "F_m": 0.0}, {"F_c": 0.0, "F_m": 0.6}),
    "back_emf": tuple({"kappa": k} for k in (0.3, 1.0, 3.0, 10.0, 30.0)),
    "length_error": tuple({"delta": d} for d in (-3e-3, -1e-3, 1e-3, 3e-3)),
    "mass_change": tuple({"relative": r} for r in (-0.1, -0.03, 0.03, 0.1)),
}


def plate_mode_starts(table: TableDescription,
                      frequencies: Sequence[float] = (30.0, 45.0, 60.0, 80.0, 110.0, 160.0, 250.0,
                                                      400.0),
                      dampings: Sequence[float] = (0.01, 0.04)) -> list[dict[str, float]]:
    """Textbook first shapes of a free plate spanning the springs (Rayleigh-Ritz with
    quadratics: the twist xi eta and the bendings (eta^2 - 1/3), (xi^2 - 1/3), mass-
    normalised for a uniform plate of the table's mass) at several frequencies, inside
    and above the band. Starts only: the fit moves every node value."""
    m = table.inertia.m
    c = 1.0 / math.sqrt(m * 4.0 / 45.0)
    bend_x = {k: c * (y * y - 1.0 / 3.0) for k, (x, y) in SHAPE_NODES.items()}
    bend_y = {k: c * (x * x - 1.0 / 3.0) for k, (x, y) in SHAPE_NODES.items()}
    shapes = (twist_values(table), bend_x, bend_y)
    return [{"f_p": f, "zeta_p": z, **shape} for f in frequencies for z in dampings
            for shape in shapes]


def weak_mode(start: Mapping[str, float], share: float = 0.1) -> dict[str, float]:
    """A plate-mode start with its shape scaled by ``share``: a second mode that starts
    weak leaves a pair where the single mode ended, and grows where the data want it."""
    return {k: v * share if k in SHAPE_NODES else v for k, v in start.items()}


def mount_damping_starts(table: TableDescription) -> list[dict[str, float]]:
    """Dashpots that reproduce the table's translational damping (d1, d2 and d3 shared by
    the mounts), and half of it."""
    d = table.damping
    n = len(table.suspension.spring_positions)
    out = []
    for share in (1.5, 1.0, 0.6, 0.3):
        start = {}
        for i in range(4):
            start.update({f"c_x{i + 1}": share * d[0] / n, f"c_y{i + 1}": share * d[1] / n,
                          f"c_z{i + 1}": share * d[2] / n})
        out.append(start)
    return out


def default_candidates(table: TableDescription, effects: Sequence[Any] | None = None,
                       fitted: Sequence[str] = (), uncertain: bool = True) -> list[Candidate]:
    """The candidates of a diagnosis: every catalog effect (or ``effects``: ids, specs
    ``path.py:Class`` or Effects); a first- and a second-order sensor high-pass; an
    actuator lag shared by every coil and one per coil (coils differ by their
    tolerances: with one lag for all, the differences are left as misfit); a
    reaction mass on all actuators and on each one alone; a misalignment of the
    external accelerometer (an actuator's or a built-in sensor's tilt is not seen by the
    Table 1 tests, see docs/diagnosis.md: name it in ``effects`` as
    ``("misalignment", {"target": "A3"})`` to try it); and with ``uncertain`` the known-
    but-uncertain table parameters not in ``fitted`` (:mod:`.parameters`)."""
    chosen = (list(available_effects().values()) if effects is None
              else [e if isinstance(e, tuple) else resolve_effect(e) for e in effects])
    out: list[Candidate] = []
    for item in chosen:
        if isinstance(item, tuple):
            out.append(Candidate.of(item))
            continue
        eff = item
        if eff.id == "misalignment":
            out.append(Candidate(((eff, {"target": "external"}),)))
        elif eff.id == "sensor_highpass":
            out += [Candidate(((eff, {"order": "1"}),)), Candidate(((eff, {}),))]
        elif eff.id == "actuator_lag":
            out += [Candidate(((eff, {}),)), Candidate(((eff, {"coils": "each"}),))]
        elif eff.id == "reaction_mass":
            out.append(Candidate(((eff, {}),)))
            out += [Candidate(((eff, {"actuators": a}),)) for a in table.actuator_names]
        else:
            out.append(Candidate(((eff, {}),)))
    if uncertain:
        out += [Candidate(((e, o),)) for e, o in parameter_candidates_for(table, set(fitted))]
    return out


def misfit_peaks(misfit: Mapping[float, tuple[float, float, float]], n_tests: int,
                 max_peaks: int = 3, separation: float = 0.08, above_hz: float = 1.0) -> list[float]:
    """Frequencies (Hz) where a resonance the model lacks may sit: the largest peaks of
    the measured-over-model log ratio (a measured response well above the model's:
    its resonance), then of the misfit summed over the tests (above 25 per test: 5
    standard deviations); each at least ``separation`` (relative) from the ones taken,
    above ``above_hz``."""
    def greedy(items, floor, found):
        taken = []
        for value, f in sorted(items, reverse=True):
            if value < floor or len(taken) >= max_peaks:
                break
            if all(abs(f / p - 1.0) >= separation for p in found + taken):
                taken.append(f)
        return taken

    ratio = greedy([(lr, f) for f, (_, _, lr) in misfit.items() if f >= above_hz], 0.05, [])
    summed = greedy([(s2, f) for f, (_, s2, _) in misfit.items() if f >= above_hz],
                    25.0 * n_tests, ratio)
    return ratio + summed


def resonance_starts(effect_id: str, peaks: Sequence[float], table: TableDescription | None):
    """Starts that put an effect's resonance at a peak of the nominal misfit."""
    out: list[dict[str, float]] = []
    for f in peaks:
        if effect_id == "plate_mode" and table is not None:
            # a peak is the mode's frequency with the suspension: the free plate's is lower
            # by the springs' share, k = sum over springs of psi^T diag(kt/n, kt/n, ks) psi
            susp = table.suspension
            n = len(susp.spring_positions)
            local = np.array([susp.kt / n, susp.kt / n, susp.ks])
            for start in plate_mode_starts(table, frequencies=(1.0,), dampings=(0.01,)):
                shape = plate_shape(table, start)
                k = sum(float(local @ shape(table.position(pos)) ** 2)
                        for pos in susp.spring_positions)
                wc2 = (2 * math.pi * f) ** 2
                w2 = max(wc2 - k, 0.25 * wc2)
                out.append({**start, "f_p": math.sqrt(w2) / (2 * math.pi)})
        elif effect_id == "reaction_mass":
            out += [_rm(m, f, 0.1, contact) for m in (0.05, 0.3) for contact in RM_CONTACT]
        elif effect_id == "base_compliance":
            # the peak as the frame's bounce or sway, or as its rocking or torsion
            out += [_base(m, f / ratio, 0.8, ratio, ratio) for m in (3.0, 15.0)
                    for ratio in (1.0, 1.7)]
    return out


#: Frame masses (kg) and rocking-over-bounce ratios of :func:`frame_peak_starts`.
FRAME_PEAK_MASSES = (5.0, 15.0, 40.0)
FRAME_PEAK_ROCKING = (1.4, 2.0)


def frame_peak_starts(peaks: Sequence[float], lowest_sway: float = 0.3) -> list[dict[str, float]]:
    """Frames that bounce at one misfit peak and sway at another (a sway from
    ``lowest_sway`` times the bounce up to the bounce: feet whose shear stiffness is a
    tenth to all of their vertical one). A frame's bounce and sway are its two
    strongest modes in the Table 1 tests, and their ratio is the feet's, which no fixed
    ratio of the grid meets: held-out seeds 37 and 39, frames of 27 and 33 kg swaying
    at 0.80 and 0.48 times their bounce, ended at 79 and 46 per residual from the grid
    and refit to 1.08 and 1.07 from these starts."""
    out = []
    for i, bounce in enumerate(peaks):
        for j, sway in enumerate(peaks):
            if i == j or not lowest_sway <= sway / bounce <= 1.0:
                continue
            out += [_base(m, bounce, sway / bounce, r, r) for m in FRAME_PEAK_MASSES
                    for r in FRAME_PEAK_ROCKING]
    return out


#: Frame mass (kg) of :func:`frame_mode_starts` (the fit moves it freely: held-out seed 47's
#: 24 kg frame refit to 1.08 per residual from every mode at its peak with 15, 25 or 40 kg).
FRAME_MODE_MASS = 15.0


def _frame(m, f_z, f_h, f_rx, f_ry, f_rz):
    """A frame of mass m bouncing at f_z, swaying at f_h, rocking about x at f_rx and
    about y at f_ry and twisting at f_rz (Hz, each the frame's own on its feet)."""
    out = _base(m, f_z, f_h / f_z, 1.0, 1.0)
    for k, r, f in (("k_rx", out["r_x"], f_rx), ("k_ry", out["r_y"], f_ry), ("k_rz", out["r_z"], f_rz)):
        out[k] = m * (r * 2 * math.pi * f) ** 2
    return out


def frame_mode_starts(peaks: Sequence[float], lowest_sway: float = 0.3,
                      lowest_rocking: float = 0.8) -> list[dict[str, float]]:
    """Frames with each of their five mode families at a misfit peak: the bounce and the
    sway as in :func:`frame_peak_starts`, the rocking about x, the rocking about y (from
    ``lowest_rocking`` times the bounce up) and the torsion (from the sway up) each at one
    of the other peaks, the two rockings at one peak too. A heavy frame's rotations are
    sharp modes of their own, and a start whose rockings stand at one ratio of the bounce
    is off by more than their bandwidth: held-out seed 47, a 24 kg frame rocking at 66 and
    78 Hz over a 37 Hz bounce, from the peak starts (rocking at 1.4 and 2.0 times the
    bounce) moved and fitted to 153 per residual; from every mode at its peak, to 1.08."""
    out = []
    for i, bounce in enumerate(peaks):
        for j, sway in enumerate(peaks):
            if i == j or not lowest_sway <= sway / bounce <= 1.0:
                continue
            rest = [p for k, p in enumerate(peaks) if k not in (i, j)]
            rocking = [p for p in rest if p >= lowest_rocking * bounce]
            torsion = [p for p in rest if p >= sway]
            out += [_frame(FRAME_MODE_MASS, bounce, sway, fx, fy, ft)
                    for fx in rocking for fy in rocking for ft in torsion]
    return out


class StartFamily(list):
    """Starts picked and fitted apart (see :meth:`RefitEngine.screen`); ``moved=False``:
    the best are fitted where they stand, not first moved by :meth:`RefitEngine.refine`."""

    def __init__(self, starts=(), moved: bool = True):
        super().__init__(starts)
        self.moved = moved


#: Directions in which the best starts of an effect are moved before they are fitted
#: (:meth:`RefitEngine.refine`): each scales its parameters together, by a factor to
#: the power given. A base frame has five mode families the grid meets only roughly
#: (its mass and the floor's bounce, sway, rocking and torsion), and thirteen
#: parameters whose fit from a start a mode off ends in another minimum.
REFINE_DIRECTIONS: Mapping[str, tuple[Mapping[str, float], ...]] = {
    "base_compliance": (
        {"m_b": 1, "k_h": 1, "k_z": 1, "k_rx": 1, "k_ry": 1, "k_rz": 1},  # heavier, same modes
        {"k_z": 2, "k_rx": 2, "k_ry": 2, "beta_v": -1},   # bounce and rocking, same ratio
        {"k_h": 2, "k_rz": 2, "beta_h": -1},              # sway and torsion, same ratio
        {"k_rx": 2, "k_ry": 2},                           # rocking alone
        {"k_rz": 2},                                      # torsion alone
    ),
}


#: Factors of the line scans that begin :meth:`RefitEngine.refine` (applied to each
#: direction's parameters to the direction's power: a frequency from half to twice).
SCAN_FACTORS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.12, 1.25, 1.4, 1.6, 1.8, 2.0)


#: Starts evaluated at most for a candidate with an amplitude-dependent effect (each
#: evaluation solves an equivalent linearisation per test and drive level).
AMPLITUDE_DEPENDENT_STARTS = 20


#: Effects whose resonance can be so lightly damped that one evaluation at a start near
#: it says nothing (a start a bandwidth off misses the peak): their starts at the
#: misfit's peaks are each fitted briefly before the best is chosen.
PROBED = ("plate_mode",)


def candidate_starts(candidate: Candidate, table: TableDescription | None = None,
                     cap: int = 320, peaks: Sequence[float] = (),
                     probes: bool = False) -> list[list[dict[str, float]]]:
    """Start values per entry: the effect's START_VALUES (plate modes and mount dampers
    from the table) and starts at the nominal misfit's ``peaks`` for resonances, else
    its typical values; for a pair the product, capped. ``probes``: only the peak starts
    of a :data:`PROBED` single effect (empty otherwise)."""
    if probes:
        if len(candidate.entries) != 1 or candidate.entries[0][0].id not in PROBED:
            return []
        eff, opts = candidate.entries[0]
        typical = {p.name: p.start_value for p in eff.fitted_parameters(opts)}
        return [[{**typical, **s}] for s in resonance_starts(eff.id, peaks, table)]
    per_entry = []
    for eff, opts in candidate.entries:
        if eff.id == "plate_mode" and table is not None:
            listed = plate_mode_starts(table)
        elif eff.id == "mount_damping" and table is not None:
            listed = mount_damping_starts(table)
        elif eff.id == "actuator_lag" and opts.get("coils") == "each":
            listed = [{p.name: s["tau"] for p in eff.fitted_parameters(opts)}
                      for s in START_VALUES["actuator_lag"]]
        else:
            listed = START_VALUES.get(eff.id)
        if listed is not None and eff.id not in PROBED:
            listed = list(resonance_starts(eff.id, peaks, table)) + list(listed)
        names = {p.name for p in eff.fitted_parameters(opts)}
        typical = {p.name: p.start_value for p in eff.fitted_parameters(opts)}
        if listed:
            per_entry.append([{**typical, **{k: v for k, v in s.items() if k in names}}
                              for s in listed])
        else:
            per_entry.append([typical])
    combos: list[list[dict[str, float]]] = [[]]
    for starts in per_entry:
        combos = [c + [s] for c in combos for s in starts]
    return combos[:cap]


def start_families(candidate: Candidate, table: TableDescription | None = None,
                   peaks: Sequence[float] = (), modes: bool = True) -> list[StartFamily]:
    """The starts of :func:`candidate_starts` and, for a base frame alone, a second family
    (the frames of :func:`frame_peak_starts` first, then those starts) and, with
    ``modes``, a third, fitted unmoved (the frames of :func:`frame_mode_starts`; not for
    a frame beside a first member, whose misfit peaks are the first member's too).
    :meth:`RefitEngine.screen` picks, moves and fits the best starts of each family apart
    and keeps the best fit. Ranked by one evaluation, the peak starts can crowd out the
    grid's start that would have fitted best (held-out seed 39, compliant_base 1: with
    the peak starts among the grid's, the frame ended at 54 per residual for 1.07), and
    apart from the grid's best they fit worse than beside them (seed 37, compliant_base
    1: 39 per residual alone, 1.08 together)."""
    grid = StartFamily(candidate_starts(candidate, table, peaks=peaks))
    if len(candidate.entries) == 1 and candidate.entries[0][0].id == "base_compliance":
        eff, opts = candidate.entries[0]
        typical = {p.name: p.start_value for p in eff.fitted_parameters(opts)}
        peak_frames = [[{**typical, **s}] for s in frame_peak_starts(peaks)]
        mode_frames = [[{**typical, **s}] for s in frame_mode_starts(peaks)] if modes else []
        if peak_frames:
            return [grid, StartFamily(peak_frames + grid)] + (
                [StartFamily(mode_frames, moved=False)] if mode_frames else [])
    return [grid]


def _scaled(eff, values: Mapping[str, float], direction: Mapping[str, float],
            factor: float) -> dict[str, float] | None:
    """``values`` with each parameter of ``direction`` times ``factor`` to its power; None
    when one leaves its bounds."""
    out = dict(values)
    for name, power in direction.items():
        out[name] = values[name] * factor ** power
        lo, hi = eff.parameter(name).bounds
        if not lo <= out[name] <= hi:
            return None
    return out


class RefitEngine:
    """Fits of one campaign for one fit set (see the module docstring)."""

    def __init__(self, data: CampaignData, table: TableDescription, nominal: Sequence[str],
                 options, ties: Mapping[str, str] | None = None):
        self.data, self.table, self.nominal_names, self.options = data, table, tuple(nominal), options
        self.ties = dict(ties or {})
        self.log_n = math.log(data.n_residuals)

    def score(self, chi2: float, k: int) -> float:
        return chi2 + k * (self.log_n if self.options.criterion == "bic" else 2.0)

    def space(self, candidate: Candidate, reference: Mapping[str, float]) -> ParameterSpace:
        return ParameterSpace(self.table, self.nominal_names, candidate, reference,
                              ties=self.ties)

    def fit_nominal(self, start: Mapping[str, float], theta0: np.ndarray | None = None,
                    max_nfev: int | None = None) -> FitOutcome:
        """The nominal parameters alone, from the table's values (``start``) or from
        ``theta0`` in that space (a fit continued on a changed subset)."""
        space = self.space(Candidate(()), start)
        return fit_parameters(self.data, space,
                              np.zeros(len(space.params)) if theta0 is None else theta0,
                              max_nfev=max_nfev or self.options.max_nfev_nominal)

    def _projected_chi2(self, space, theta, projector) -> float:
        """The chi-square of the residual projected off the nominal Jacobian, one
        evaluation ranking a start (from the modal form: CampaignData.residuals)."""
        try:
            r = self.data.residuals(space.model(theta, self.data.drive_band), subset=True,
                                    modal=True)
        except (ValueError, np.linalg.LinAlgError):
            return math.inf
        if not np.all(np.isfinite(r)):
            return math.inf
        r = r - projector @ (projector.T @ r)
        return float(r @ r)

    def screen(self, candidate: Candidate, nominal: FitOutcome, projector: np.ndarray,
               nominal_k: int, starts: Sequence[Sequence[Mapping[str, float]]] | None = None,
               table_values: Mapping[str, float] | None = None,
               n_fitted_starts: int | None = None, peaks: Sequence[float] = (),
               free_from_entry: int = 0,
               families: Sequence[Sequence[Sequence[Mapping[str, float]]]] | None = None
               ) -> FitOutcome | None:
        """Fit the candidate's effect parameters with the nominal ones held (projected
        residual): every start is evaluated once, the best ``n_fitted_starts`` are
        fitted, from the nominal fit's values (which may have bent to mimic the effect)
        and, for the best, once more from the table's own values (right when the
        effect adds to them, e.g. back-EMF damping on top of the mounts' damping).

        ``nominal`` is the fit the candidate builds on: the nominal fit, or for a second
        effect the refit of the first (``free_from_entry=1``: only the second entry's
        parameters are fitted, against the residual projected off that refit's Jacobian).

        ``families``: lists of starts whose best are picked, moved and fitted apart (the
        best fit of all is returned); by default the candidate's :func:`start_families`,
        or ``starts`` as one family."""
        nominal_values, _ = nominal.space.split(nominal.theta)
        space = self.space(candidate, nominal_values)
        free = np.array([p.kind == "effect" and p.entry >= free_from_entry for p in space.params])
        if not free.any():
            return None
        if starts:
            families = [starts]
        elif families is None:
            families = start_families(candidate, self.table, peaks=peaks)
        families = [StartFamily(f, getattr(f, "moved", True)) for f in families if f]
        if free_from_entry:
            # the first entries start at their fitted values in ``nominal``'s space
            fitted = nominal.space.split(nominal.theta)[1]
            families = [StartFamily([list(fitted) + list(s[len(fitted):]) for s in f], f.moved)
                        for f in families]

        keep = self.options.screen_starts if n_fitted_starts is None else n_fitted_starts
        refined = any(REFINE_DIRECTIONS.get(e.id) for e, _ in candidate.entries[free_from_entry:])
        if candidate.amplitude_dependent:
            # one evaluation solves a linearisation per test and level (friction beside
            # a base frame: its 250 starts and their moves took minutes): every k-th
            # start of one family, unmoved; a second member beside it fitted from its
            # best start only
            keep, refined = min(keep, 1 if free_from_entry else 2), False
            # (not the frame's modes at the peaks: a family fitted unmoved beside the rest)
            merged = [s for f in families if f.moved for s in f]
            families = [StartFamily(merged[:: max(1, math.ceil(len(merged)
                                                              / AMPLITUDE_DEPENDENT_STARTS))])]
        # Two nominal bases: the nominal fit's values (which may have bent to mimic the
        # effect) and the table's own (right when the effect undoes that bending, or adds
        # to them, e.g. back-EMF damping on top of the mounts' damping).
        bases = [nominal_values] + ([dict(table_values)] if table_values else [])
        pairs, seen, memo = [], set(), {}
        for family in families:
            for b, st in self._picked(space, bases, family, projector, keep,
                                      refined and family.moved, free_from_entry, memo):
                key = (b, repr(st))  # a start two families both picked is fitted once
                if key not in seen:
                    seen.add(key)
                    pairs.append((b, st))

        def run(base, start, nfev=None):
            theta0 = space.start(base, start)
            try:
                out = fit_parameters(self.data, space, theta0, free=free, projector=projector,
                                     max_nfev=nfev or self.options.max_nfev_screen,
                                     stage="screened")
            except (ValueError, np.linalg.LinAlgError):
                return None
            # The projected fit ignores how the nominal parameters would move; take the
            # linearised step of the nominal parameters too when it lowers the chi-square.
            out = self._with_nominal_step(out, nominal)
            out.n_parameters = nominal_k + int(free.sum())
            return out

        # lightly damped resonances: each start at a misfit peak fitted briefly from the
        # table's values; the best one's end point joins the starts
        probes = [] if free_from_entry else candidate_starts(candidate, self.table, peaks=peaks,
                                                             probes=True)
        best_probe = None
        for start in probes:
            out = run(bases[-1], start, nfev=self.options.probe_nfev)
            if out is not None and (best_probe is None or out.chi2 < best_probe.chi2):
                best_probe = out
        if best_probe is not None:
            base = space.split(best_probe.theta)[0]
            pairs = [(len(bases), space.split(best_probe.theta)[1])] + pairs
            bases.append(base)

        best: FitOutcome | None = None
        lowest_cost = math.inf
        for b, start in pairs:
            out = run(bases[b], start)
            if out is not None:
                lowest_cost = min(lowest_cost, out.fit_cost)
            if out is not None and (best is None or out.chi2 < best.chi2):
                best = out
        if best is not None:
            best.fit_cost = min(best.fit_cost, lowest_cost)
        return best

    def _picked(self, space: ParameterSpace, bases: Sequence[Mapping[str, float]],
                starts: Sequence[Sequence[Mapping[str, float]]], projector: np.ndarray,
                keep: int, refined: bool, free_from_entry: int, memo: dict | None = None
                ) -> list[tuple[int, Sequence[Mapping[str, float]]]]:
        """The (base, start) pairs of one family that :meth:`screen` fits: the best
        ``keep`` by one evaluation each (a refined effect's best ``2 keep`` first moved by
        :meth:`refine`, the best ``keep`` of them kept). ``memo`` keeps the evaluations and
        moves by (base, start) across the families of one screen (a frame's second family
        holds the grid's starts again)."""
        memo = {} if memo is None else memo

        def once(kind, b, st, compute):
            key = (kind, b, repr(st))
            if key not in memo:
                memo[key] = compute()
            return memo[key]

        pairs = [(b, st) for st in starts for b in range(len(bases))]
        # a refined effect's best starts are moved first, then the best of them fitted
        chosen = 2 * keep if refined else keep
        if len(pairs) > chosen:
            trial = [once("trial", b, st, lambda: self._projected_chi2(
                         space, space.start(bases[b], st), projector)) for b, st in pairs]
            order = [int(i) for i in np.argsort(trial)]
            picked = order[:chosen]
            # the best start from each nominal base is among them: where the effect is
            # strong the nominal fit's values bend far to mimic it, and starts on them
            # all screen well projected and fit badly (held-out seed 30: a reaction mass
            # at 43 Hz on every actuator, 1.2e4 per residual; its best three starts on the
            # bent values refitted to 5-1.3e4, the best on the table's to 1.08)
            for b in range(len(bases) if chosen >= len(bases) else 0):
                if any(pairs[i][0] == b for i in picked):
                    continue
                best_b = next((i for i in order if pairs[i][0] == b), None)
                # in place of the worst pick whose base has another
                for j in reversed(range(len(picked)) if best_b is not None else ()):
                    if sum(pairs[i][0] == pairs[picked[j]][0] for i in picked) > 1:
                        picked[j] = best_b
                        break
            pairs = [pairs[i] for i in picked]
        if not refined and len(bases) > 1:
            # the best start on the nominal fit's values is fitted from the table's values
            # too: its projection there misjudges it (held-out seed 47: reaction masses at
            # 19 Hz, 46 % on the lower plate, on every actuator; the best start, 15 Hz and
            # 85 % on the lower plate, fitted to 182 per residual on the bent values and to
            # 5.9 on the table's, where it ranked below twenty others)
            first = next((st for b, st in pairs if b == 0), None)
            pairs += [(b, first) for b in range(1, len(bases))
                      if first is not None and (b, first) not in pairs]
        if refined:
            moved = [(b, *once("moved", b, st, lambda: self.refine(
                         space, bases[b], st, projector, free_from_entry))) for b, st in pairs]
            pairs = [(b, st) for b, st, _ in sorted(moved, key=lambda m: m[2])[:keep]]
        return pairs

    def refine(self, space: ParameterSpace, base: Mapping[str, float],
               start: Sequence[Mapping[str, float]], projector: np.ndarray,
               from_entry: int = 0, scan: Sequence[float] = SCAN_FACTORS, scan_sweeps: int = 3,
               steps: Sequence[tuple[float, int]] = ((1.4, 3), (1.15, 1))
               ) -> tuple[list[dict[str, float]], float]:
        """A start moved along its effect's :data:`REFINE_DIRECTIONS` while the projected
        chi-square falls. First line scans: each direction in turn is scaled by every
        factor of ``scan`` and the lowest point kept (a mode a third off sits behind a
        ridge that small steps do not cross: held-out seed 26's frame bouncing at 58 Hz
        from a start at 100 Hz), up to ``scan_sweeps`` sweeps; then a pattern search
        (each direction tried up and down by each step, up to the given number of
        sweeps per step). A move past a parameter's bounds is skipped. One evaluation
        per move (a few milliseconds), some two hundred per start. Returns the start
        and its projected chi-square."""
        current = [dict(e) for e in start]
        best = self._projected_chi2(space, space.start(base, current), projector)
        moves = [(i, eff, direction) for i, (eff, _) in enumerate(space.candidate.entries)
                 if i >= from_entry for direction in REFINE_DIRECTIONS.get(eff.id, ())]
        def sweep(factors, first: bool) -> bool:
            """Each direction scaled from where it stands by each factor; the lowest point
            kept (``first``: the first that lowers the chi-square). True when one did."""
            nonlocal current, best
            moved = False
            for i, eff, direction in moves:
                origin = current[i]
                for factor in factors:
                    trial = _scaled(eff, origin, direction, factor)
                    if trial is None:
                        continue
                    moved_start = current[:i] + [trial] + current[i + 1:]
                    value = self._projected_chi2(space, space.start(base, moved_start),
                                                 projector)
                    if value < best:
                        best, current, moved = value, moved_start, True
                        if first:
                            break
            return moved

        for _ in range(scan_sweeps if scan else 0):
            if not sweep(scan, first=False):
                break
        for step, sweeps in steps:
            for _ in range(sweeps):
                if not sweep((step, 1.0 / step), first=True):
                    break
        return current, best

    def _with_nominal_step(self, out: FitOutcome, nominal: FitOutcome,
                           iterations: int = 4) -> FitOutcome:
        """Linearised least-squares steps of the parameters ``nominal`` fitted (its
        Jacobian's columns: the nominal ones, and a first effect's for a second one),
        repeated with the same Jacobian (a chord method: an effect that undoes the
        nominal fit's bending moves them far), each kept only when it lowers the
        chi-square."""
        J = nominal.jacobian
        n = J.shape[1]
        # Column-scaled and truncated: directions the data barely see (dashpot combinations
        # no test excites, parameters an effect replaces) must not take huge steps.
        norms = np.linalg.norm(J, axis=0)
        safe = np.where(norms > 0, norms, 1.0)
        pinv = np.linalg.pinv(J / safe, rcond=1e-6)
        try:
            r = self.data.residuals(out.model, subset=True)
        except (ValueError, np.linalg.LinAlgError):
            return out
        for _ in range(iterations):
            step = np.clip(-(pinv @ r) / safe, -2.0, 2.0)
            improved = False
            # a line search: the step is exact only for a model linear in these parameters
            for alpha in (1.0, 0.5, 0.2):
                theta = out.theta.copy()
                theta[:n] = np.clip(theta[:n] + alpha * step, out.space.lower[:n],
                                    out.space.upper[:n])
                try:
                    model = out.space.model(theta, self.data.drive_band)
                    rs = self.data.residuals(model, subset=True)
                except (ValueError, np.linalg.LinAlgError):
                    continue
                if np.all(np.isfinite(rs)) and rs @ rs < r @ r:
                    out.theta, out.model, r, improved = theta, model, rs, True
                    break
            if not improved:
                break
        rf = self.data.residuals(out.model)
        out.chi2 = float(rf @ rf)
        return out

    def polish(self, screened: FitOutcome) -> FitOutcome:
        """A few iterations with every parameter free from a screened fit: where the
        effect changes how the responses depend on the nominal parameters (a resonance
        in the band), the projection's linearisation misjudges what it explains."""
        try:
            out = fit_parameters(self.data, screened.space, screened.theta,
                                 max_nfev=self.options.polish_nfev, stage="screened")
        except (ValueError, np.linalg.LinAlgError):
            return screened
        if out.chi2 >= screened.chi2:
            return screened
        out.n_parameters = screened.n_parameters
        out.fit_cost = screened.fit_cost
        out.jacobian = None  # a screened fit: standard errors come from the refit
        return out

    def refit(self, screened: FitOutcome, max_nfev: int | None = None) -> FitOutcome:
        out = fit_parameters(self.data, screened.space, screened.theta,
                             max_nfev=max_nfev or self.options.max_nfev_refit)
        if out.chi2 > screened.chi2:  # keep the better point, with the refit's Jacobian
            out.theta, out.chi2, out.model = screened.theta, screened.chi2, screened.model
        return out
