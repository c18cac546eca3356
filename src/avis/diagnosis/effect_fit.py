"""Weighted least-squares fits of the nominal parameters together with effect parameters.

The engine behind :func:`.diagnose.diagnose` and :func:`.refit.add_effects`:

* :class:`CampaignData` -- the tests in the band, their measurement standard deviations
  (:func:`avis.identification.residuals.measurement_sigma`) and a thinned frequency
  subset for fitting (every point up to a few Hz, then points 2 % apart: the FRFs of
  this table are smooth on that scale, and the fit costs a quarter of the full grid);
* :class:`Candidate` -- one effect or a combination, each with options (a
  misalignment's target) and the effect parameters to fit;
* :class:`ParameterSpace` -- the fitted parameters as an unbounded-below vector
  ``theta``: ``ln(p / p_ref)`` for positive quantities, ``(p - p_ref) / scale`` for
  signed ones (a centre-of-mass offset, a tilt), within the effect's bounds;
* :class:`FrfModel` -- the model a fit evaluates: an
  :class:`~avis.physics.effects.TableModel` whose friction, if any, is linearised for
  the campaign's random drive (``excitation="random"`` over the drive band).

With the measurement weighting the cost is a chi-square: ``chi2 = sum r^2`` over the
real and imaginary parts of ``(H_model - H_measured) / sigma``; ``chi2 / N`` (N real
residuals) is the mean squared misfit in standard deviations, about 1 (below 1 where
the sigma floor dominates) for a model that explains the data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares

from ..identification.campaign import Campaign, FrfTest
from ..identification.residuals import MeasurementWeights, measurement_sigma
from ..physics import TableDescription, TableModel
from ..physics.effects import Effect, resolve_effect

__all__ = ["CampaignData", "Candidate", "ParameterSpace", "FrfModel", "FitOutcome",
           "fit_parameters", "candidate_label"]


# ----------------------------------------------------------------------------- the table
class PositionCachedTable(TableDescription):
    """A table description whose positions (expressions of its lengths) are evaluated once
    per set of length values: a fit builds thousands of models of one table whose lengths
    rarely change, and the expression parser was a third of each evaluation. Behaves as
    the table it wraps (``with_parameters`` and ``dataclasses.replace`` keep the class)."""

    _cache: dict = {}

    def position(self, coords):
        key = (tuple(coords), tuple(sorted(self.lengths.items())))
        hit = self._cache.get(key)
        if hit is None:
            if len(self._cache) > 50_000:
                self._cache.clear()
            hit = super().position(coords)
            hit.setflags(write=False)
            self._cache[key] = hit
        return hit


def position_cached(table: TableDescription) -> TableDescription:
    """``table`` as a :class:`PositionCachedTable` (the same data)."""
    if isinstance(table, PositionCachedTable):
        return table
    return PositionCachedTable(**{f.name: getattr(table, f.name) for f in fields(table)})


# ----------------------------------------------------------------------------- the data
class CampaignData:
    """Tests of a campaign restricted to ``band`` with their weights.

    ``fit_index`` are the frequency indices (per test) used while fitting; final
    chi-squares use every point.
    """

    def __init__(self, campaign: Campaign, band: tuple[float, float],
                 weights: MeasurementWeights = MeasurementWeights(),
                 min_log_spacing: float = 0.02, dense_below_hz: float = 6.0):
        tests = [t.band(*band) for t in campaign.tests]
        empty = [t.id for t in tests if len(t.frequency_hz) == 0]
        if empty:
            raise ValueError(f"no frequencies in {band[0]:g}-{band[1]:g} Hz for test(s) {', '.join(empty)}")
        self.campaign = campaign
        self.band = (float(band[0]), float(band[1]))
        self.tests: tuple[FrfTest, ...] = tuple(tests)
        self.sigma = tuple(measurement_sigma(t, weights)[0] for t in tests)
        self.absolute = all(measurement_sigma(t, weights)[1] for t in tests)
        self.fit_index = tuple(_thin(t.frequency_hz, min_log_spacing, dense_below_hz) for t in tests)
        # what every evaluation passes per test, made once (the same values)
        self._drives = tuple(dict(t.drive) for t in tests)
        self._responses = tuple(t.response for t in tests)
        self.n_points = int(sum(len(t.frequency_hz) for t in tests))
        self.n_residuals = 2 * self.n_points
        self.n_fit_residuals = int(2 * sum(len(i) for i in self.fit_index))
        self.levels = tuple(t.level for t in tests)
        measured = campaign.extra.get("measurement", {}) if isinstance(campaign.extra, Mapping) else {}
        band_rec = measured.get("band") if isinstance(measured, Mapping) else None
        #: the random drive's band (Hz), for friction's equivalent linearisation
        self.drive_band = (tuple(float(v) for v in band_rec) if band_rec is not None
                           else self.band)

    @property
    def fit_index(self) -> tuple[np.ndarray, ...]:
        return self._fit_index

    @fit_index.setter
    def fit_index(self, index) -> None:
        self._fit_index = tuple(index)
        self._views: dict[bool, tuple] = {}

    def _view(self, subset: bool) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
        """Per test (frequencies, measured H, sigma) on the fit subset or every point,
        kept until :attr:`fit_index` changes (an evaluation would index them again)."""
        view = self._views.get(subset)
        if view is None:
            view = self._views[subset] = tuple(
                (np.ascontiguousarray(t.frequency_hz[idx]), t.H[idx], s[idx])
                for t, s, idx in zip(self.tests, self.sigma,
                                     self.fit_index if subset else [slice(None)] * len(self.tests)))
        return view

    def augment(self, frequencies_hz) -> int:
        """Add the points at ``frequencies_hz`` (every test that has them) to the fit
        subset: where a lightly damped resonance lies between the thinned points, the
        fit must see it. Returns the number of points added."""
        wanted = np.round(np.asarray(sorted(frequencies_hz), dtype=float), 9)
        before = sum(len(i) for i in self.fit_index)
        new = []
        for t, idx in zip(self.tests, self.fit_index):
            extra = np.nonzero(np.isin(np.round(t.frequency_hz, 9), wanted))[0]
            new.append(np.union1d(idx, extra).astype(int))
        self.fit_index = tuple(new)
        self.n_fit_residuals = int(2 * sum(len(i) for i in self.fit_index))
        return sum(len(i) for i in self.fit_index) - before

    def misfit_by_frequency(self, model) -> dict[float, tuple[float, float, float]]:
        """(largest |z|, sum of |z|^2, largest ln |H_measured / H_model| of a point off by
        more than 5 standard deviations) over the tests at each frequency (every point),
        z = |H_model - H_measured| / sigma. A resonance the model lacks shows as a peak
        of the log ratio (the measured response much larger), its antiresonance and
        skirts as peaks of z."""
        out: dict[float, tuple[float, float, float]] = {}
        for k, t in enumerate(self.tests):
            h = model.frequency_response(t.frequency_hz, dict(t.drive), t.response, level=t.level)
            z = np.abs(h - t.H) / self.sigma[k]
            with np.errstate(divide="ignore", invalid="ignore"):
                lr = np.where((z > 5.0) & (np.abs(h) > 0), np.log(np.abs(t.H) / np.abs(h)), 0.0)
            for f, zi, li in zip(np.round(t.frequency_hz, 9), z, lr):
                m, s2, lm = out.get(float(f), (0.0, 0.0, 0.0))
                out[float(f)] = (max(m, float(zi)), s2 + float(zi) ** 2, max(lm, float(li)))
        return out

    def residuals(self, model, subset: bool = False, modal: bool = False) -> np.ndarray:
        """Weighted residuals (real parts then imaginary parts, test by test).

        ``modal``: the tests on one grid evaluated at once from the model's modal form
        (:meth:`responses`), 1.9-3.5 times faster (benchmarks/frequency_responses.py) and
        within about 1e-10 of the response, for ranking starts. Fits keep the default (the stacked solve, one test
        at a time): the modal form's rounding, some 1e-12, becomes 1e-5 in the
        finite-difference Jacobians, and with it three of the 21 held-out misses of
        tests/test_pair_rule.py, named right with the stacked solve, ended at another
        verdict (the searches' fits stop after a fixed number of evaluations, so their
        end points follow their paths)."""
        out = []
        for (_, H, sigma), h in zip(self._view(subset), self.responses(model, subset, modal)):
            d = (h - H) / sigma
            out += [d.real, d.imag]
        return np.concatenate(out)

    def responses(self, model, subset: bool = False, modal: bool = False) -> list[np.ndarray]:
        """The model's response for each test (on the fit subset or every point). A
        linear model with :meth:`frequency_responses` evaluates the tests that share a
        frequency grid together (:meth:`TableModel.frequency_responses`): from its
        modal form with ``modal``, else by the stacked solve (the numbers of
        ``frequency_response``, bit for bit)."""
        grids = [f for f, _, _ in self._view(subset)]
        batch = getattr(model, "frequency_responses", None)
        if batch is None or getattr(model, "amplitude_dependent", False):
            return [model.frequency_response(f, dict(d), r, level=lv)
                    for f, d, r, lv in zip(grids, self._drives, self._responses, self.levels)]
        groups: dict[bytes, list[int]] = {}
        for k, f in enumerate(grids):
            groups.setdefault(f.tobytes(), []).append(k)
        out: list[np.ndarray] = [np.empty(0)] * len(self.tests)
        for ks in groups.values():
            ys = batch(grids[ks[0]], [(self._drives[k], self._responses[k]) for k in ks],
                       modal=modal)
            for k, y in zip(ks, ys):
                out[k] = y
        return out

    def chi2_per_test(self, model) -> list[float]:
        """Mean squared misfit per real residual of each test (every point)."""
        r = self.residuals(model)
        out, start = [], 0
        for t in self.tests:
            n = 2 * len(t.frequency_hz)
            seg = r[start:start + n]
            out.append(float(seg @ seg / n))
            start += n
        return out

    @property
    def fit_rows_per_test(self) -> list[int]:
        """The number of rows of :meth:`residuals` ``(subset=True)`` of each test (its
        real then its imaginary parts), in order."""
        return [2 * len(i) for i in self.fit_index]

    @property
    def has_levels(self) -> bool:
        return all(lv is not None for lv in self.levels)

    @property
    def n_levels(self) -> int:
        return len({lv for lv in self.levels if lv is not None})


def _thin(f: np.ndarray, spacing: float, dense_below: float) -> np.ndarray:
    keep, last = [], -math.inf
    for i, fi in enumerate(f):
        if fi <= dense_below or fi >= last * (1 + spacing):
            keep.append(i)
            last = fi
    if keep[-1] != len(f) - 1:
        keep.append(len(f) - 1)
    return np.array(keep, dtype=int)


# ----------------------------------------------------------------------------- models
class FrfModel:
    """An TableModel evaluated as a campaign's analyser sees it: friction (if any) is
    linearised for the random drive of rms ``level`` over ``drive_band`` (see
    :meth:`TableModel.frequency_response`, ``excitation="random"``)."""

    def __init__(self, model: TableModel, drive_band: tuple[float, float],
                 warm_start: dict | None = None):
        self.model = model
        self.drive_band = drive_band
        # contact damping per (drive, level) of the last evaluation: a fit's successive
        # models differ little, so the fixed point starts next to its solution
        self._warm = {} if warm_start is None else warm_start

    def frequency_response(self, freqs_hz, drive, response, level=None):
        if self.model.amplitude_dependent:
            key = (tuple(sorted((k, float(v)) for k, v in dict(drive).items())), level)
            h = self.model.frequency_response(freqs_hz, drive, response, level=level,
                                              excitation="random", drive_band_hz=self.drive_band,
                                              contact_damping_start=self._warm.get(key))
            self._warm[key] = self.model.last_contact_state
            return h
        return self.model.frequency_response(freqs_hz, drive, response)

    def frequency_responses(self, freqs_hz, tests, modal: bool = True):
        """Several ``(drive, response)`` pairs of a linear model on one grid (see
        :meth:`TableModel.frequency_responses`)."""
        return self.model.frequency_responses(freqs_hz, tests, modal=modal)

    @property
    def amplitude_dependent(self) -> bool:
        return self.model.amplitude_dependent

    def __repr__(self) -> str:
        return f"FrfModel({self.model!r})"


# ----------------------------------------------------------------------------- candidates
@dataclass(frozen=True)
class Candidate:
    """One effect or a combination: ``entries`` are ``(effect, options)``; the fitted
    parameters are every ``fitted`` numeric parameter of each effect."""

    entries: tuple[tuple[Effect, Mapping[str, str]], ...]

    @classmethod
    def of(cls, *specs: Any) -> "Candidate":
        """``Candidate.of("time_delay")``, ``Candidate.of(("misalignment", {"target": "A3"}))``."""
        entries = []
        for s in specs:
            if isinstance(s, (tuple, list)):
                eff, opts = resolve_effect(s[0]), dict(s[1] or {})
            else:
                eff, opts = resolve_effect(s), {}
            entries.append((eff, opts))
        return cls(tuple(entries))

    @property
    def label(self) -> str:
        return candidate_label(self.entries)

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(e.id for e, _ in self.entries)

    @property
    def amplitude_dependent(self) -> bool:
        return any(e.amplitude_dependent for e, _ in self.entries)

    def combined(self, other: "Candidate") -> "Candidate":
        return Candidate(self.entries + other.entries)


def candidate_label(entries) -> str:
    parts = []
    for eff, opts in entries:
        non_default = {k: v for k, v in opts.items()
                       if any(o.name == k and o.default != v for o in eff.options)}
        parts.append(eff.id + (f"[{', '.join(f'{k}={v}' for k, v in non_default.items())}]"
                               if non_default else ""))
    return " + ".join(parts) if parts else "nominal"


@dataclass(frozen=True)
class _Param:
    kind: str          # "nominal" or "effect"
    entry: int         # index in the candidate (effects), -1 for nominal
    name: str          # table parameter name or effect parameter name
    unit: str
    log: bool
    ref: float
    scale: float
    lo: float          # bounds in theta
    hi: float


class ParameterSpace:
    """The fitted parameters of a candidate: nominal (``ln(p / p_ref)`` within a factor
    ``nominal_bound_factor``) and effect parameters (log or linear within their bounds).
    ``ties`` ``{tied: source}`` give a table parameter its source's fitted value (the
    paper's d2 = d1); tied parameters are not in theta."""

    def __init__(self, table: TableDescription, nominal: Sequence[str], candidate: Candidate,
                 nominal_reference: Mapping[str, float], nominal_bound_factor: float = 10.0,
                 ties: Mapping[str, str] | None = None):
        self.table = position_cached(table)
        self.candidate = candidate
        self.ties = dict(ties or {})
        params: list[_Param] = []
        values = table.parameters()
        for n in nominal:
            ref = float(nominal_reference[n])
            # the bounds are a factor either way of the TABLE's value, whatever the
            # reference (a fit continued from another fit's values)
            b = math.log(nominal_bound_factor)
            c = math.log(float(values[n]) / ref) if values[n] > 0 and ref > 0 else 0.0
            params.append(_Param("nominal", -1, n, table.parameter_unit(n), True, ref, 1.0,
                                 c - b, c + b))
        for i, (eff, opts) in enumerate(candidate.entries):
            for spec in eff.fitted_parameters(opts):
                params.append(_effect_param(i, spec))
        self.params = tuple(params)
        self.n_nominal = len(nominal)
        self._warm: dict = {}
        self._tables: dict = {}

    @property
    def names(self) -> list[str]:
        return [p.name if p.kind == "nominal" else f"{self.candidate.entries[p.entry][0].id}.{p.name}"
                for p in self.params]

    @property
    def lower(self) -> np.ndarray:
        return np.array([p.lo for p in self.params])

    @property
    def upper(self) -> np.ndarray:
        return np.array([p.hi for p in self.params])

    def value(self, k: int, theta_k: float) -> float:
        p = self.params[k]
        return p.ref * math.exp(theta_k) if p.log else p.ref + p.scale * theta_k

    def theta_of(self, k: int, value: float) -> float:
        p = self.params[k]
        if p.log:
            return math.log(max(value, 1e-300) / p.ref)
        return (value - p.ref) / p.scale

    def derivative(self, k: int, theta_k: float) -> float:
        """d value / d theta (to turn theta standard errors into SI)."""
        p = self.params[k]
        return self.value(k, theta_k) if p.log else p.scale

    def split(self, theta: np.ndarray) -> tuple[dict[str, float], list[dict[str, Any]]]:
        """Nominal values by name, and the effect values (with options) per entry."""
        nominal: dict[str, float] = {}
        effects: list[dict[str, Any]] = [dict(opts) for _, opts in self.candidate.entries]
        for k, p in enumerate(self.params):
            v = self.value(k, float(theta[k]))
            if p.kind == "nominal":
                nominal[p.name] = v
            else:
                effects[p.entry][p.name] = v
        for tied, source in self.ties.items():
            if source in nominal:
                nominal[tied] = nominal[source]
        return nominal, effects

    def start(self, nominal: Mapping[str, float], effect_values: Sequence[Mapping[str, float]]) -> np.ndarray:
        theta = np.empty(len(self.params))
        for k, p in enumerate(self.params):
            if p.kind == "nominal":
                v = nominal[p.name]
            else:
                given = effect_values[p.entry] if p.entry < len(effect_values) else {}
                eff = self.candidate.entries[p.entry][0]
                v = given.get(p.name, eff.parameter(p.name).start_value)
            theta[k] = self.theta_of(k, v)
        return np.clip(theta, self.lower, self.upper)

    def at_bound(self, theta: np.ndarray, tol: float = 1e-3) -> list[int]:
        """Indices of the parameters within ``tol`` (in theta) of a bound."""
        return [k for k in range(len(self.params))
                if theta[k] <= self.params[k].lo + tol or theta[k] >= self.params[k].hi - tol]

    def bound_is_off(self, k: int, theta_k: float, tol: float = 1e-3) -> bool:
        """True when parameter k sits at the bound that stands for its off value (zero
        of a quantity that may vanish, such as a damping, or a stiffness's rigid limit
        where the effect's default is rigid)."""
        p = self.params[k]
        if p.kind != "effect":
            return False
        spec = self.candidate.entries[p.entry][0].parameter(p.name)
        lo, hi = spec.bounds
        if theta_k <= p.lo + tol:
            return not spec.floor and (spec.default <= lo or (p.log and lo <= 0.0))
        return spec.default >= hi

    def _table_with(self, nominal: Mapping[str, float]) -> TableDescription:
        """The table with these nominal values, kept for the next calls: a screening fit
        holds them while its effect parameters move (and the rigid system of the same
        table object is reused, see :func:`avis.physics.effects.system.nominal_system`)."""
        if not nominal:
            return self.table
        key = tuple(sorted(nominal.items()))
        table = self._tables.get(key)
        if table is None:
            if len(self._tables) >= 32:
                self._tables.pop(next(iter(self._tables)))
            table = self._tables[key] = self.table.with_parameters(nominal)
        return table

    def model(self, theta: np.ndarray, drive_band: tuple[float, float]) -> FrfModel:
        nominal, effects = self.split(theta)
        table = self._table_with(nominal)
        entries = [(eff, values) for (eff, _), values in zip(self.candidate.entries, effects)]
        return FrfModel(TableModel(table, entries), drive_band, self._warm)


def _effect_param(entry: int, spec) -> _Param:
    lo, hi = spec.bounds
    typical = spec.typical if spec.typical not in (None, 0.0) else None
    if lo < 0:  # signed: linear, scaled by the typical magnitude
        scale = abs(typical) if typical else (hi - lo) / 10.0
        return _Param("effect", entry, spec.name, spec.unit, False, 0.0, scale, lo / scale, hi / scale)
    ref = typical if typical else (math.sqrt(lo * hi) if lo > 0 else hi * 1e-3)
    lo_eff = lo if lo > 0 else ref * 1e-5
    return _Param("effect", entry, spec.name, spec.unit, True, ref, 1.0,
                  math.log(lo_eff / ref), math.log(hi / ref))


# ----------------------------------------------------------------------------- fitting
@dataclass
class FitOutcome:
    """A fitted candidate: theta, chi2 on every point, effective parameter count and the
    Jacobian (over theta, on the fit subset) for standard errors."""

    space: ParameterSpace
    theta: np.ndarray
    chi2: float
    n_parameters: int
    jacobian: np.ndarray | None
    n_evaluations: int
    model: FrfModel
    stage: str  # "screened" or "refit"
    notes: list[str] = field(default_factory=list)
    fit_residuals: int = 0  # residuals of the subset the Jacobian was computed on
    fit_cost: float = float("nan")  # the minimised sum of squares (projected, on the subset)

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without the model (its effects' closures do not pickle; a worker
        process sends its fits back: :mod:`.workers`); unpickling rebuilds it from the
        space and theta, as every fit builds it."""
        state = dict(self.__dict__)
        model = state.pop("model")
        state["_drive_band"] = model.drive_band if model is not None else None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        band = state.pop("_drive_band")
        self.__dict__.update(state)
        self.model = self.space.model(self.theta, band) if band is not None else None

    def covariance(self, n_residuals: int, held: Sequence[int] = ()) -> np.ndarray | None:
        """Covariance of theta from (J^T J)^-1 (J on the fit subset), inflated by chi2 / dof when the model does not explain the data (chi2 /
        dof > 1); rows and columns of parameters the data do not see are infinite on the
        diagonal. ``held``: parameters taken as known where they are (the covariance of
        the others given them: their rows and columns are zero). None without a
        Jacobian (a screened fit)."""
        if self.jacobian is None:
            return None
        J = self.jacobian
        norms = np.linalg.norm(J, axis=0)
        live = norms > 1e-12 * max(norms.max(initial=0.0), 1e-300)
        held_mask = np.zeros(len(norms), bool)
        held_mask[list(held)] = True
        live &= ~held_mask
        cov = np.zeros((len(norms), len(norms)))
        if live.any():
            Jl = J[:, live] / norms[live]
            sub = np.linalg.pinv(Jl.T @ Jl, rcond=1e-12) / np.outer(norms[live], norms[live])
            cov[np.ix_(live, live)] = sub
        # The Jacobian lives on the thinned grid (a quarter to a half of the points): the
        # information of every point would be larger, so these errors are conservative.
        dof = max(n_residuals - self.n_parameters, 1)
        cov *= max(1.0, self.chi2 / dof)
        cov[~live, :] = 0.0
        cov[:, ~live] = 0.0
        cov[~live & ~held_mask, ~live & ~held_mask] = np.inf
        return cov

    def standard_errors(self, n_residuals: int) -> np.ndarray:
        """Standard errors of theta (see :meth:`covariance`); NaN for a screened fit."""
        cov = self.covariance(n_residuals)
        if cov is None:
            return np.full(len(self.theta), np.nan)
        return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def seen_columns(J: np.ndarray) -> np.ndarray:
    """Which columns of J the data see: those whose norm is not negligible (an effect
    that replaces a nominal parameter, e.g. mount_damping replacing d1..d6, zeroes them)."""
    norms = np.linalg.norm(J, axis=0)
    return norms > 1e-9 * max(norms.max(initial=0.0), 1e-300)


def effective_parameters(J: np.ndarray) -> int:
    """Parameters the data see (:func:`seen_columns`)."""
    return int(np.sum(seen_columns(J)))


def fit_parameters(data: CampaignData, space: ParameterSpace, theta0: np.ndarray, *,
                   free: np.ndarray | None = None, projector: np.ndarray | None = None,
                   max_nfev: int = 200, stage: str = "refit") -> FitOutcome:
    """Least squares over the ``free`` components of theta (default all) on the fit
    subset, from ``theta0``.

    ``projector``: an orthonormal basis Q (columns) of the nominal fit's weighted
    Jacobian; the residual is then ``(I - Q Q^T) r``, the misfit no small change of the
    nominal parameters can remove (a linearised profile over them; used to screen
    effects fast without refitting the 20 nominal parameters each time).
    """
    free = np.ones(len(theta0), bool) if free is None else np.asarray(free, bool)
    theta = np.array(theta0, dtype=float)
    counter = {"n": 0}

    def resid(x):
        th = theta.copy()
        th[free] = x
        counter["n"] += 1
        try:
            r = data.residuals(space.model(th, data.drive_band), subset=True)
        except (ValueError, np.linalg.LinAlgError):  # outside the physics' validity
            return np.full(data.n_fit_residuals, 1e6)
        if not np.all(np.isfinite(r)):
            return np.full(data.n_fit_residuals, 1e6)
        if projector is not None:
            r = r - projector @ (projector.T @ r)
        return r

    lo, hi = space.lower[free], space.upper[free]
    x0 = np.clip(theta[free], lo + 1e-12, hi - 1e-12)
    nfree = int(free.sum())
    res = least_squares(resid, x0, bounds=(lo, hi), method="trf",
                        tr_solver="exact" if nfree <= 4 else "lsmr",
                        x_scale=1.0, ftol=1e-8, xtol=1e-8, gtol=1e-8, max_nfev=max_nfev)
    theta[free] = res.x
    model = space.model(theta, data.drive_band)
    r_full = data.residuals(model)
    J = np.zeros((res.jac.shape[0], len(theta)))
    J[:, free] = res.jac if not hasattr(res.jac, "toarray") else res.jac.toarray()
    k = effective_parameters(J) if projector is None else None
    notes = []
    if res.status == 0:
        notes.append(f"stopped at {max_nfev} evaluations")
    return FitOutcome(space, theta, float(r_full @ r_full), k if k is not None else nfree,
                      J if projector is None else None, counter["n"], model, stage, notes,
                      data.n_fit_residuals, float(2.0 * res.cost))
