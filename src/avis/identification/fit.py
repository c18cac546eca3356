"""Identify a table's parameters from a campaign of actuator-drive FRFs (paper, section 3).

Two methods:

* ``"paper"`` -- the paper's procedure: the error of its Eq. 4, ``sum |T_exp - T_theo|^2``
  over 2.5-20 Hz, minimised group by group in the order of Table 1 (vertical tests
  1-4 -> e1..e4, ks, d3; test 5 -> Ixx, d4; 6 -> Iyy, d5; 7 -> L6; 8-11 -> e5..e8,
  kt, d1; 12 -> Izz, kr, d6), each group fitting only its own parameters with the
  others held, the sequence repeated until no parameter moves (the groups couple).
* ``"joint"`` -- every test at once with :func:`scipy.optimize.least_squares`, each
  point weighted by its measurement standard deviation (:mod:`.residuals`), parameters
  fitted as ``ln(p / p_start)`` within positive bounds, from several starts.

Uncertainty: the linearised covariance at the optimum from the Jacobian of the
residuals with respect to ``ln p`` (central differences). ``covariance="absolute"``
uses the measurement standard deviations as they are (``cov = (J^T J)^-1`` for the
joint fit); ``"scaled"`` multiplies by the residual variance ``s^2 = chi^2 / (N - P)``;
``"auto"`` (default) is absolute when every test carries coherence and averages. The
paper's group-wise estimator gets the sandwich covariance of its fixed-point
equations (see :func:`_groupwise_covariance`).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares

from ..physics import TableDescription
from .campaign import Campaign, FrfTest
from .residuals import (MeasurementWeights, ModelFactory, ResidualFunction,
                        residual_function, table_model_factory)
from ..errors import IdentificationError
from .table1 import (IDENTIFIED_PARAMETERS, PAPER_TIES, PAPER_VALUES, TABLE1_GROUPS, TABLE1_TESTS,
                     DriveTest)

__all__ = [
    "IdentificationError", "IdentifiabilityCriteria", "IdentifiabilityWarning", "TestFit",
    "StartRecord", "IdentificationResult", "identify", "table1_test_of", "BOUND_FACTOR",
    "fit_set",
]

#: Default bounds: a parameter may move by this factor either way from its start.
BOUND_FACTOR = 10.0
#: Spread (in ln p) of the perturbed starts of a multi-start fit.
START_SPREAD = 0.3
#: Evaluation limit of one start: this many per fitted parameter (plus one). Fits of
#: the reference campaigns need 23-218 evaluations for 20 parameters (measured); data the
#: model cannot explain runs into the limit, which the result reports as not converged.
MAX_EVALUATIONS_PER_PARAMETER = 40


@dataclass(frozen=True)
class IdentifiabilityCriteria:
    """When a parameter is reported as poorly identifiable.

    ``max_relative_error``: standard error / |value| above this; ``max_correlation``:
    |correlation| with another parameter above this; ``min_singular_ratio``: smallest /
    largest singular value of the column-normalised weighted Jacobian below this (J^T J
    near singular); ``null_share``: parameters whose share of the near-null direction
    exceeds this are named.
    """

    max_relative_error: float = 0.10
    max_correlation: float = 0.95
    min_singular_ratio: float = 1e-4
    null_share: float = 0.3


@dataclass(frozen=True)
class IdentifiabilityWarning:
    """One warning: ``reason`` is ``"relative_error"``, ``"correlation"`` or
    ``"singular"``; ``partner`` the other parameter involved (or None)."""

    parameter: str
    reason: str
    partner: str | None
    value: float
    message: str


@dataclass(frozen=True)
class TestFit:
    """Fit quality of one test in the band: ``chi2_per_point`` is the mean of
    |(H_model - H_meas) / sigma|^2 / 2 (about 1 for a model within the noise),
    ``relative_error`` is ||H_model - H_meas|| / ||H_meas||, ``eq4_error`` the paper's
    Eq. 4 sum (units of H squared)."""

    id: str
    n_points: int
    chi2_per_point: float
    relative_error: float
    eq4_error: float


@dataclass(frozen=True)
class StartRecord:
    """One start of a multi-start fit: its start values, final cost and evaluations."""

    start: Mapping[str, float]
    cost: float
    n_evaluations: int
    success: bool


@dataclass(frozen=True)
class IdentificationResult:
    """Identified parameters with uncertainty, identifiability and fit quality.

    ``values``, ``standard_errors`` and ``start`` are by parameter name (SI);
    ``correlation`` and ``covariance`` follow ``parameter_names``. ``cost`` is the
    method's objective at the optimum (joint: chi^2 = sum of squared weighted
    residuals; paper: Eq. 4, sum |T_exp - T_theo|^2 in (units of H)^2).
    """

    method: str
    campaign_name: str
    band_hz: tuple[float, float]
    parameter_names: tuple[str, ...]
    values: Mapping[str, float]
    start: Mapping[str, float]
    standard_errors: Mapping[str, float]
    covariance: np.ndarray
    correlation: np.ndarray
    covariance_kind: str
    reduced_chi2: float
    cost: float
    chi2: float
    eq4_error: float
    n_points: int
    tests: tuple[TestFit, ...]
    warnings: tuple[IdentifiabilityWarning, ...]
    notes: tuple[str, ...]
    starts: tuple[StartRecord, ...]
    singular_values: np.ndarray
    elapsed_s: float
    table: TableDescription
    model: Any = field(default=None, repr=False, compare=False)
    #: tied parameters ``{tied: source}``: each took its source's fitted value
    ties: Mapping[str, str] = field(default_factory=dict)
    #: parameters held at their start (the table's value): neither fitted nor tied
    fixed: Mapping[str, float] = field(default_factory=dict)
    #: fitted parameters that ended on a bound of their search box
    at_bounds: tuple[str, ...] = ()
    #: whether the best start's optimiser converged (not stopped by its evaluation limit)
    converged: bool = True

    @property
    def trustworthy(self) -> bool:
        """False when the fit ended at a bound or did not converge: its values are not
        an identification of the table (``problems`` says why)."""
        return self.converged and not self.at_bounds

    @property
    def problems(self) -> list[str]:
        out = []
        if not self.converged:
            out.append("the optimiser stopped at its evaluation limit without converging")
        if self.at_bounds:
            out.append(f"parameters ended on their bounds: {', '.join(self.at_bounds)}")
        return out

    # -- views -----------------------------------------------------------------------------
    def relative_standard_error(self, name: str) -> float:
        return self.standard_errors[name] / abs(self.values[name])

    def difference_to_paper(self, name: str) -> float | None:
        """(identified - paper) / paper, or None when the paper gives no value."""
        paper = PAPER_VALUES.get(name)
        return None if paper is None else (self.values[name] - paper) / paper

    def warnings_for(self, name: str) -> list[IdentifiabilityWarning]:
        return [w for w in self.warnings if w.parameter == name]

    def to_dict(self) -> dict[str, Any]:
        """Plain data for ``--json`` (SI units; fractions, not percent)."""

        def num(x: float | None) -> float | None:
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "method": self.method,
            "campaign": self.campaign_name,
            "band_hz": list(self.band_hz),
            "n_points": self.n_points,
            "cost": num(self.cost),
            "chi2": num(self.chi2),
            "reduced_chi2": num(self.reduced_chi2),
            "eq4_error": num(self.eq4_error),
            "covariance_kind": self.covariance_kind,
            "elapsed_s": self.elapsed_s,
            "parameters": [
                {"name": n, "unit": self.table.parameter_unit(n), "value": self.values[n],
                 "start": self.start[n], "standard_error": num(self.standard_errors[n]),
                 "relative_standard_error": num(self.relative_standard_error(n)),
                 "paper_value": PAPER_VALUES.get(n),
                 "difference_to_paper": num(self.difference_to_paper(n)),
                 "warnings": [w.reason for w in self.warnings_for(n)]}
                for n in self.parameter_names],
            "correlation": {"parameters": list(self.parameter_names),
                            "matrix": [[num(v) for v in row] for row in self.correlation]},
            "warnings": [{"parameter": w.parameter, "reason": w.reason, "partner": w.partner,
                          "value": num(w.value), "message": w.message} for w in self.warnings],
            "notes": list(self.notes),
            "tests": [{"id": t.id, "n_points": t.n_points, "chi2_per_point": num(t.chi2_per_point),
                       "relative_error": num(t.relative_error), "eq4_error": num(t.eq4_error)}
                      for t in self.tests],
            "starts": [{"cost": num(s.cost), "n_evaluations": s.n_evaluations, "success": s.success}
                       for s in self.starts],
            "singular_values": [float(v) for v in self.singular_values],
            "trustworthy": self.trustworthy,
            "converged": self.converged,
            "at_bounds": list(self.at_bounds),
            "problems": self.problems,
            "ties": dict(self.ties),
            "fixed": {k: float(v) for k, v in self.fixed.items()},
        }

    def to_json(self, **kwargs: Any) -> str:
        return json.dumps(self.to_dict(), **kwargs)

    def report(self) -> str:
        """A text report: identified values beside the paper's Table 1."""
        lines = [f"WARNING: NOT A VALID IDENTIFICATION: {p}" for p in self.problems]
        lines += [
            f"Identification of campaign {self.campaign_name!r}: method {self.method}, "
            f"{len(self.tests)} tests, {self.n_points} points in {self.band_hz[0]:g}-{self.band_hz[1]:g} Hz, "
            f"{len(self.starts)} start(s), {self.elapsed_s:.2f} s",
            f"cost {self.cost:.6g}; chi^2 {self.chi2:.6g} (reduced {self.reduced_chi2:.4g}); "
            f"Eq. 4 error {self.eq4_error:.6g}; standard errors {self.covariance_kind}",
            "",
            f"{'parameter':<10}{'unit':<11}{'identified':>13}{'std. error':>12}{'rel. (%)':>10}"
            f"{'paper (T1)':>12}{'diff. (%)':>11}{'start':>12}  warnings",
        ]
        for n in self.parameter_names:
            paper = PAPER_VALUES.get(n)
            diff = self.difference_to_paper(n)
            flags = ", ".join(sorted({w.reason for w in self.warnings_for(n)}))
            lines.append(
                f"{n:<10}{self.table.parameter_unit(n):<11}{self.values[n]:>13.6g}"
                f"{self.standard_errors[n]:>12.3g}{100 * self.relative_standard_error(n):>10.3f}"
                f"{(f'{paper:.6g}' if paper is not None else '-'):>12}"
                f"{(f'{100 * diff:+.3f}' if diff is not None else '-'):>11}"
                f"{self.start[n]:>12.6g}  {flags}")
        pairs = _strong_pairs(self.parameter_names, self.correlation, 0.8)
        lines += ["", "strongest correlations (|r| > 0.8): "
                  + (", ".join(f"{a}-{b} {r:+.3f}" for a, b, r in pairs[:10]) if pairs else "none")]
        lines += ["", f"{'test':<8}{'points':>7}{'chi2/point':>12}{'rel. error (%)':>16}"]
        lines += [f"{t.id:<8}{t.n_points:>7}{t.chi2_per_point:>12.4g}{100 * t.relative_error:>16.4f}"
                  for t in self.tests]
        if self.warnings:
            messages = dict.fromkeys(w.message for w in self.warnings)  # one line per null direction
            lines += ["", "identifiability warnings:"] + [f"  - {m}" for m in messages]
        if self.ties:
            lines += ["", "tied: " + ", ".join(f"{k} = {v} ({self.table.parameters()[k]:.6g})"
                                                for k, v in self.ties.items())]
        if self.fixed:
            lines += ["held at the table's values (not fitted): "
                      + ", ".join(f"{k} = {v:.6g}" for k, v in self.fixed.items())]
        if self.notes:
            lines += ["", "notes:"] + [f"  - {n}" for n in self.notes]
        return "\n".join(lines)


def _strong_pairs(names: Sequence[str], corr: np.ndarray, threshold: float):
    out = [(names[i], names[j], float(corr[i, j])) for i in range(len(names))
           for j in range(i + 1, len(names)) if abs(corr[i, j]) > threshold]
    return sorted(out, key=lambda x: -abs(x[2]))


# ------------------------------------------------------------------------------ set-up
def table1_test_of(test: FrfTest) -> DriveTest | None:
    """The Table 1 test a measured test repeats (same drive weights up to a common
    factor, same point and direction), or None."""
    for ref in TABLE1_TESTS:
        if test.point != ref.point or test.direction != ref.direction:
            continue
        names = sorted(set(ref.drive) | {k for k, v in test.drive.items() if v})
        a = np.array([ref.drive.get(n, 0.0) for n in names])
        b = np.array([float(test.drive.get(n, 0.0)) for n in names])
        scale = (a @ b) / (a @ a)
        if scale > 0 and np.allclose(b, scale * a, rtol=1e-9, atol=1e-12):
            return ref
    return None


def _start_values(campaign: Campaign, parameters: Sequence[str],
                  start: Mapping[str, float] | None) -> dict[str, float]:
    known = campaign.table.parameters()
    unknown = [p for p in parameters if p not in known]
    if unknown:
        raise IdentificationError(f"unknown parameter(s) {', '.join(unknown)} "
                                  f"(the table has: {', '.join(known)})")
    extra = [p for p in (start or {}) if p not in parameters]
    if extra:
        raise IdentificationError(f"start values given for parameter(s) not fitted: {', '.join(extra)}")
    values = {p: float((start or {}).get(p, known[p])) for p in parameters}
    bad = [f"{p} = {v!r}" for p, v in values.items() if not (math.isfinite(v) and v > 0)]
    if bad:
        raise IdentificationError("the fit works on ln(p): start values must be positive, got "
                                  + ", ".join(bad))
    return values


def _bounds(start: Mapping[str, float], bounds: Mapping[str, tuple[float, float]] | None
            ) -> dict[str, tuple[float, float]]:
    out = {p: (v / BOUND_FACTOR, v * BOUND_FACTOR) for p, v in start.items()}
    for p, (lo, hi) in (bounds or {}).items():
        if p not in out:
            raise IdentificationError(f"bounds given for parameter {p!r} that is not fitted")
        if not (0 < lo < hi):
            raise IdentificationError(f"bounds of {p} must satisfy 0 < lower < upper, got ({lo}, {hi})")
        out[p] = (float(lo), float(hi))
    outside = [p for p, v in start.items() if not out[p][0] <= v <= out[p][1]]
    if outside:
        raise IdentificationError(f"start outside the bounds for {', '.join(outside)}")
    return out


def _start_list(base: dict[str, float], starts: int | Sequence[Mapping[str, float]],
                bounds: Mapping[str, tuple[float, float]], seed: int) -> list[dict[str, float]]:
    if not isinstance(starts, int):
        return [dict(base, **{k: float(v) for k, v in s.items()}) for s in starts] or [base]
    if starts < 1:
        raise IdentificationError(f"starts must be at least 1, got {starts}")
    rng = np.random.default_rng(seed)
    out = [dict(base)]
    for _ in range(starts - 1):
        out.append({p: float(np.clip(v * math.exp(START_SPREAD * rng.standard_normal()),
                                     *bounds[p])) for p, v in base.items()})
    return out


# ------------------------------------------------------------------------------ fitting
def _least_squares(fun: ResidualFunction, p0: np.ndarray, ref: np.ndarray,
                   lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, float, int, bool]:
    """Minimise |fun(p)|^2 over theta = ln(p / ref) within [lo, hi]."""
    theta_lo, theta_hi = np.log(lo / ref), np.log(hi / ref)
    theta0 = np.clip(np.log(p0 / ref), theta_lo, theta_hi)
    # lsmr: the exact solver's SVD of the tall Jacobian is slow under multithreaded BLAS
    # on a loaded machine (0.1-0.2 s per iteration measured against 1 ms); scipy's lsmr
    # path fails for one parameter, where the SVD is trivial anyway.
    res = least_squares(lambda th: fun(ref * np.exp(th)), theta0, bounds=(theta_lo, theta_hi),
                        method="trf", tr_solver="lsmr" if len(p0) > 1 else "exact", x_scale=1.0, ftol=1e-12, xtol=1e-12, gtol=1e-12,
                        max_nfev=MAX_EVALUATIONS_PER_PARAMETER * (len(p0) + 1))
    p = ref * np.exp(res.x)
    return p, float(2 * res.cost), int(res.nfev), bool(res.success)


def _fit_joint(fun: ResidualFunction, start: dict[str, float], ref: np.ndarray,
               lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, float, int, bool]:
    p0 = np.array([start[n] for n in fun.parameter_names])
    return _least_squares(fun, p0, ref, lo, hi)


def _paper_groups(tests: Sequence[FrfTest], parameters: Sequence[str]
                  ) -> tuple[list[tuple[str, list[int], list[str]]], list[str]]:
    """Groups in Table 1 order: (group, indices of its tests, its fitted parameters)."""
    refs = [table1_test_of(t) for t in tests]
    groups = []
    covered: set[str] = set()
    for g in TABLE1_GROUPS:
        idx = [i for i, r in enumerate(refs) if r is not None and r.group == g]
        informs = {p for r in TABLE1_TESTS if r.group == g for p in r.informs}
        params = [p for p in parameters if p in informs]
        covered |= set(params)
        if params and not idx:
            raise IdentificationError(f"the paper's method fits {', '.join(params)} from the "
                                      f"{g!r} tests of Table 1, which the campaign lacks")
        if params:
            groups.append((g, idx, params))
    orphan = [p for p in parameters if p not in covered]
    if orphan:
        raise IdentificationError(f"no Table 1 group identifies {', '.join(orphan)}; "
                                  "fit it with method='joint'")
    unused = [t.id for t, r in zip(tests, refs) if r is None]
    return groups, unused


def _fit_paper(tests: Sequence[FrfTest], factory: ModelFactory, names: Sequence[str],
               groups, start: dict[str, float], bounds: Mapping[str, tuple[float, float]],
               band: tuple[float, float], weights: MeasurementWeights, sweeps: int,
               tolerance: float, accelerate: bool) -> tuple[np.ndarray, float, int, bool, int]:
    """Sweeps of the group sequence from ``start``; returns p, the scaled Eq. 4 sum of
    squares, evaluations, success of every group fit and the number of sweeps."""
    total = residual_function(tests, factory, names, band=band, weighting="none", weights=weights)
    ref = np.array([start[n] for n in names])
    lo = np.log(np.array([bounds[n][0] for n in names]) / ref)
    hi = np.log(np.array([bounds[n][1] for n in names]) / ref)
    index = {n: k for k, n in enumerate(names)}
    subs = []
    for _, idx, params in groups:
        cols = np.array([index[q] for q in params])
        subs.append((cols, [tests[i] for i in idx], params))
    counter = {"n": 0, "ok": True}

    def sweep(theta: np.ndarray) -> np.ndarray:
        theta = theta.copy()
        for cols, group_tests, params in subs:
            held = {n: float(v) for n, v in zip(names, ref * np.exp(theta))}

            def group_factory(vals, held=held):
                return factory({**held, **vals})

            sub = residual_function(group_tests, group_factory, params, band=band,
                                    weighting="none", weights=weights)
            p, _, nfev, success = _least_squares(sub, ref[cols] * np.exp(theta[cols]), ref[cols],
                                                 ref[cols] * np.exp(lo[cols]), ref[cols] * np.exp(hi[cols]))
            theta[cols] = np.log(p / ref[cols])
            counter["n"] += nfev
            counter["ok"] &= success
        return theta

    theta, n_sweeps = _fixed_point(sweep, np.zeros(len(names)), lo, hi, sweeps, tolerance, accelerate)
    p = ref * np.exp(theta)
    r = total(p)
    return p, float(r @ r), counter["n"], counter["ok"], n_sweeps


def _fixed_point(step, x: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_steps: int,
                 tolerance: float, accelerate: bool) -> tuple[np.ndarray, int]:
    """Iterate x <- step(x) until no component moves by more than ``tolerance``.

    The groups of the paper's sequence couple strongly (tests 1-4 depend on Ixx and
    Iyy, test 5 on e1..e4 and ks), so plain sweeps converge only linearly, by a factor
    of about 0.75 per sweep from starts 30 % off, along one slow direction. With
    ``accelerate``, when two successive steps are parallel (cosine > 0.99) and shrink by
    a steady ratio q < 0.97, the remaining geometric series is summed: x = g + q/(1-q) f
    (vector Aitken extrapolation). The fixed point, and so the estimate, is that of the
    plain sweeps; only the number of sweeps changes.
    """
    previous: np.ndarray | None = None
    for k in range(1, max_steps + 1):
        g = step(x)
        f = g - x
        if float(np.max(np.abs(f))) < tolerance:
            return g, k
        x = g
        if accelerate and previous is not None:
            n0, n1 = np.linalg.norm(previous), np.linalg.norm(f)
            cosine = float(previous @ f) / (n0 * n1) if n0 > 0 and n1 > 0 else 0.0
            q = n1 / n0 if n0 > 0 else 1.0
            if cosine > 0.99 and q < 0.97:
                x = np.clip(g + q / (1 - q) * f, lo, hi)
                f = None
        previous = f
    return x, max_steps


# ------------------------------------------------------------------------------ uncertainty
def _groupwise_covariance(J: np.ndarray, noise_var: np.ndarray,
                          groups: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Covariance of the estimator defined by the stationarity of each group's sum of
    squares in its own parameters, linearised (Gauss-Newton): with G_g = J_gg^T r_g = 0,
    A = dG/dp (rows J_gg^T J_g:) and B = dG/dr, cov = A^-1 B diag(noise_var) B^T A^-T.
    One group holding every row and column gives the joint-fit (J^T J)^-1 sandwich."""
    P = J.shape[1]
    A = np.zeros((P, P))
    B = np.zeros((P, J.shape[0]))
    for rows, cols in groups:
        Jg = J[np.ix_(rows, cols)]
        A[cols] = Jg.T @ J[rows]
        B[np.ix_(cols, rows)] = Jg.T
    # normalise by the column norms so that pinv's cut-off is relative to O(1) entries
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    Ainv = np.linalg.pinv(A / np.outer(norms, norms), rcond=1e-12) / np.outer(norms, norms)
    BS = B * noise_var[None, :]
    return Ainv @ (BS @ B.T) @ Ainv.T


def _null_directions(Jw: np.ndarray, threshold: float) -> tuple[np.ndarray, list[tuple[float, np.ndarray]]]:
    """Singular values of the column-normalised Jacobian and, for each singular value
    below ``threshold`` times the largest, (ratio, share of each ln p in the direction)."""
    norms = np.linalg.norm(Jw, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    _, sv, vt = np.linalg.svd(Jw / safe, full_matrices=False)
    out = []
    for i in np.nonzero(sv < threshold * sv[0])[0]:
        v = vt[i] / safe  # back to ln p coordinates
        out.append((float(sv[i] / sv[0]), v ** 2 / float(v @ v)))
    return sv, out


def _identifiability(names: Sequence[str], values: np.ndarray, se: np.ndarray,
                     corr: np.ndarray, Jw: np.ndarray, criteria: IdentifiabilityCriteria
                     ) -> list[IdentifiabilityWarning]:
    out: list[IdentifiabilityWarning] = []
    rel = se / np.abs(values)
    for k, n in enumerate(names):
        if not rel[k] <= criteria.max_relative_error:
            out.append(IdentifiabilityWarning(
                n, "relative_error", None, float(rel[k]),
                f"{n}: relative standard error {100 * rel[k]:.3g} % exceeds "
                f"{100 * criteria.max_relative_error:g} %: the tests barely inform it"))
        others = [j for j in range(len(names)) if j != k and math.isfinite(rel[j])]
        if others and math.isfinite(rel[k]):
            j = max(others, key=lambda j: abs(corr[k, j]))
            if abs(corr[k, j]) > criteria.max_correlation:
                out.append(IdentifiabilityWarning(
                    n, "correlation", names[j], float(corr[k, j]),
                    f"{n}: correlation {corr[k, j]:+.4f} with {names[j]} (relative standard "
                    f"errors {100 * rel[k]:.2g} % and {100 * rel[j]:.2g} %): the tests determine "
                    "a combination of the two better than either"))
    norms = np.linalg.norm(Jw, axis=0)
    for k, n in enumerate(names):
        if norms[k] == 0:
            out.append(IdentifiabilityWarning(n, "singular", None, 0.0,
                                              f"{n}: no test in the band depends on it (zero Jacobian column)"))
    _, nulls = _null_directions(Jw[:, norms > 0], criteria.min_singular_ratio)
    live = [n for n, v in zip(names, norms) if v > 0]
    for ratio, share in nulls:
        order = [j for j in np.argsort(-share) if share[j] > criteria.null_share * share.max()]
        involved = [live[j] for j in order]
        for a in involved:
            partner = next((b for b in involved if b != a), None)
            out.append(IdentifiabilityWarning(
                a, "singular", partner, ratio,
                f"J^T J is near singular (singular value ratio {ratio:.2e}) along a direction "
                f"that moves {', '.join(involved)} together: the tests cannot separate them"))
    return out


# ------------------------------------------------------------------------------ fit set
def fit_set(table: TableDescription, parameters: Sequence[str] = IDENTIFIED_PARAMETERS,
            *, free: Sequence[str] = (), fix: Sequence[str] = (),
            ties: Mapping[str, str] | None = None) -> tuple[tuple[str, ...], dict[str, str]]:
    """The parameters to fit and the ties ``{tied: source}``, from a base set.

    ``free`` adds parameters to the fit (a tied parameter named here is untied and fitted
    on its own); ``fix`` holds parameters at the table's value (a tie whose source is held
    is dropped: the tied parameter is held too). ``ties`` default to the paper's
    (:data:`~.table1.PAPER_TIES`: d2 = d1). Unknown names raise IdentificationError.
    """
    known = table.parameters()
    ties = dict(PAPER_TIES if ties is None else ties)
    bad = [n for n in (*parameters, *free, *fix, *ties, *ties.values()) if n not in known]
    if bad:
        raise IdentificationError(f"unknown parameter(s) {', '.join(dict.fromkeys(bad))} "
                                  f"(known: {', '.join(known)})")
    clash = sorted(set(free) & set(fix))
    if clash:
        raise IdentificationError(f"{', '.join(clash)} cannot be both free and fixed")
    names = [n for n in parameters if n not in fix]
    names += [n for n in free if n not in names]
    for n in free:
        ties.pop(n, None)
    ties = {k: v for k, v in ties.items() if v in names and k not in names}
    return tuple(names), ties


def _tied(factory: ModelFactory, ties: Mapping[str, str]) -> ModelFactory:
    if not ties:
        return factory

    def tied_factory(values):
        return factory({**values, **{k: values[v] for k, v in ties.items()}})
    return tied_factory


# ------------------------------------------------------------------------------ entry point
def identify(campaign: Campaign, *, method: str = "joint",
             parameters: Sequence[str] = IDENTIFIED_PARAMETERS,
             free: Sequence[str] = (), fix: Sequence[str] = (),
             ties: Mapping[str, str] | None = None,
             band: tuple[float, float] = (2.5, 20.0),
             start: Mapping[str, float] | None = None,
             starts: int | Sequence[Mapping[str, float]] = 4,
             bounds: Mapping[str, tuple[float, float]] | None = None,
             seed: int = 0,
             covariance: str = "auto",
             weights: MeasurementWeights = MeasurementWeights(),
             criteria: IdentifiabilityCriteria = IdentifiabilityCriteria(),
             model_factory: ModelFactory | None = None,
             sweeps: int = 40, sweep_tolerance: float = 1e-6,
             accelerate: bool = True) -> IdentificationResult:
    """Identify ``parameters`` of ``campaign.table`` from the campaign's FRFs.

    Parameters
    ----------
    campaign : the measured tests and the table (known geometry, default starts).
    method : ``"joint"`` (weighted least squares over all tests) or ``"paper"``
        (Eq. 4 group by group in Table 1 order).
    parameters : flat parameter names (``TableDescription.parameters()``) to fit; the
        default is the paper's 20 unknowns.
    free, fix, ties : change the fit set (:func:`fit_set`): ``free`` adds parameters,
        ``fix`` holds them at the table's value, ``ties`` ``{tied: source}`` make a
        parameter take another's value (default: the paper's d2 = d1). The result
        lists what was tied and what was held.
    band : frequency band (Hz) of the fit; the paper's is 2.5-20 Hz.
    start : start values by name; missing ones come from ``campaign.table``.
    starts : number of starts (the start, then ``ln p`` perturbed by N(0, 0.3) with
        ``seed``), or explicit start mappings; the lowest cost wins.
    bounds : ``{name: (lower, upper)}`` (SI, positive); default a factor
        ``BOUND_FACTOR`` either way of the start.
    covariance : ``"auto"``, ``"absolute"`` or ``"scaled"`` (module docstring).
    weights : floors of the measurement standard deviation.
    criteria : thresholds of the identifiability warnings.
    model_factory : ``values -> model with frequency_response``; default the
        rigid-body model of ``campaign.table`` with ``values`` substituted.
    sweeps, sweep_tolerance : the paper's method repeats the group sequence at most
        ``sweeps`` times, until no parameter changes by more than ``sweep_tolerance``
        in ``ln p``; ``accelerate`` extrapolates the sweeps (Anderson mixing, same
        fixed point; :func:`_fixed_point`).

    Examples
    --------
    >>> result = identify(campaign)                      # doctest: +SKIP
    >>> print(result.report())                           # doctest: +SKIP
    """
    t0 = time.perf_counter()
    _check_options(method, covariance, parameters)
    names, tie_map = fit_set(campaign.table, parameters, free=free, fix=fix, ties=ties)
    if not names:
        raise IdentificationError("no parameter left to fit")
    base = _start_values(campaign, names, start)
    box = _bounds(base, bounds)
    factory = _tied(model_factory or table_model_factory(campaign.table), tie_map)
    lo = np.array([box[n][0] for n in names])
    hi = np.array([box[n][1] for n in names])
    notes: list[str] = []

    tests, groups = _tests_of_method(list(campaign.tests), names, method, notes)
    weighted = residual_function(tests, factory, names, band=band, weighting="measurement",
                                 weights=weights)
    unweighted = residual_function(tests, factory, names, band=band, weighting="none", weights=weights)
    records, cost, p, best_ok = _best_start(
        method, weighted, unweighted, tests, factory, names, groups, base, starts, box, seed,
        band, weights, sweeps, sweep_tolerance, accelerate, notes)
    p_on_bound = [n for n, v, a, b in zip(names, p, lo, hi) if v <= a * (1 + 1e-6) or v >= b * (1 - 1e-6)]
    if p_on_bound:
        notes.append(f"at a bound: {', '.join(p_on_bound)} (widen `bounds` or suspect the data)")

    u = _uncertainty(method, covariance, weighted, unweighted, groups, names, p)
    warns = _identifiability(names, p, u.se, u.corr, u.Jw, criteria)
    reduced = u.chi2 / u.dof
    if u.kind == "absolute" and reduced > 1.5:
        notes.append(f"reduced chi^2 = {reduced:.3g} > 1.5: the model does not explain the data "
                     "within their measurement uncertainty, so the absolute standard errors are "
                     "optimistic (covariance='scaled' inflates them by chi^2/dof)")

    fits = _test_fits(weighted, p)
    values = {n: float(v) for n, v in zip(names, p)}
    all_values = {**values, **{k: values[v] for k, v in tie_map.items()}}
    fixed = {k: float(v) for k, v in campaign.table.parameters().items() if k not in all_values}
    table = replace(campaign.table.with_parameters(all_values),
                    name=f"{campaign.table.name}-identified",
                    description=f"{campaign.table.description} -- parameters identified from "
                                f"campaign {campaign.name!r} ({method} method, avis identify)")
    return IdentificationResult(
        method=method, campaign_name=campaign.name, band_hz=(float(band[0]), float(band[1])),
        parameter_names=names, values=values, start=base,
        standard_errors={n: float(v) for n, v in zip(names, u.se)}, covariance=u.cov,
        correlation=u.corr, covariance_kind=u.kind, reduced_chi2=reduced, cost=cost, chi2=u.chi2,
        eq4_error=float(sum(f.eq4_error for f in fits)), n_points=u.n_residuals // 2,
        tests=tuple(fits), warnings=tuple(warns), notes=tuple(dict.fromkeys(notes)),
        starts=tuple(records), singular_values=u.singular_values,
        elapsed_s=time.perf_counter() - t0, table=table, model=factory(values), ties=tie_map,
        fixed=fixed, at_bounds=tuple(p_on_bound), converged=bool(best_ok))


# ------------------------------------------------------------------------------ phases
def _check_options(method: str, covariance: str, parameters: Sequence[str]) -> None:
    if method not in ("joint", "paper"):
        raise IdentificationError(f"unknown method {method!r} (use 'joint' or 'paper')")
    if covariance not in ("auto", "absolute", "scaled"):
        raise IdentificationError(f"unknown covariance {covariance!r} (use auto, absolute or scaled)")
    if len(set(parameters)) != len(tuple(parameters)):
        raise IdentificationError("parameters must be distinct")


def _tests_of_method(tests: list, names: Sequence[str], method: str, notes: list[str]):
    """The tests the method fits and, for the paper's method, its groups ``(group, test
    indices, parameters)``: tests that repeat no Table 1 test are dropped (with a note)."""
    if method != "paper":
        return tests, None
    groups, unused = _paper_groups(tests, names)
    if unused:
        notes.append(f"tests {', '.join(unused)} repeat no Table 1 test: the paper's method ignores them")
        used = sorted({i for _, idx, _ in groups for i in idx})
        remap = {old: new for new, old in enumerate(used)}
        tests = [tests[i] for i in used]
        groups = [(g, [remap[i] for i in idx], params) for g, idx, params in groups]
    return tests, groups


def _best_start(method, weighted, unweighted, tests, factory, names, groups, base, starts, box,
                seed, band, weights, sweeps, sweep_tolerance, accelerate, notes: list[str]):
    """Fit from every start; the records of all and the lowest cost's ``(cost, p, ok)``."""
    ref = np.array([base[n] for n in names])
    lo = np.array([box[n][0] for n in names])
    hi = np.array([box[n][1] for n in names])
    records: list[StartRecord] = []
    best: tuple[float, np.ndarray] | None = None
    best_ok = True
    for s in _start_list(base, starts, box, seed):
        if method == "joint":
            p, cost, nfev, ok = _fit_joint(weighted, s, ref, lo, hi)
        else:
            p, cost, nfev, ok, n_sweeps = _fit_paper(tests, factory, names, groups, s, box, band,
                                                     weights, sweeps, sweep_tolerance, accelerate)
            if n_sweeps == sweeps:
                notes.append(f"paper's method: the group sequence had not settled after {sweeps} sweeps")
            # Eq. 4 in (units of H)^2, not in the residual's order-one scaling
            cost *= float(unweighted.sigma[0][0]) ** 2
        records.append(StartRecord(s, cost, nfev, ok))
        if best is None or cost < best[0]:
            best, best_ok = (cost, p), ok
    assert best is not None
    return records, best[0], best[1], best_ok


@dataclass(frozen=True)
class _Uncertainty:
    kind: str                   # "absolute" or "scaled"
    n_residuals: int
    dof: int
    chi2: float
    Jw: np.ndarray              # weighted Jacobian in ln p
    singular_values: np.ndarray
    cov: np.ndarray
    se: np.ndarray
    corr: np.ndarray


def _uncertainty(method, covariance, weighted, unweighted, groups, names, p) -> _Uncertainty:
    """Covariance, standard errors and correlation of the fitted ``p`` (module docstring):
    group by group for the paper's method; infinite along directions no test informs."""
    rw = weighted(p)
    N, P = len(rw), len(names)
    dof = max(N - P, 1)
    chi2 = float(rw @ rw)
    kind = covariance if covariance != "auto" else ("absolute" if weighted.absolute else "scaled")
    Jw = weighted.jacobian(p)
    if method == "joint":
        groups_rc = [(np.arange(N), np.arange(P))]
        J, var = Jw, np.ones(N)
    else:
        index = {n: k for k, n in enumerate(names)}
        groups_rc = [(unweighted.rows_of(idx), np.array([index[q] for q in params]))
                     for _, idx, params in groups]
        J = unweighted.jacobian(p)
        # noise of the unweighted residuals: the measurement sigma in their scaling
        var = np.concatenate([np.tile((sw / su) ** 2, 2) for sw, su in
                              zip(weighted.sigma, unweighted.sigma)])
    if kind == "scaled":
        var = var * float(rw @ rw) / dof
    cov_ln = _groupwise_covariance(J, var, groups_rc)
    sv, exact_nulls = _null_directions(Jw, 1e-8)
    for _, share in exact_nulls:  # no information along it: the variance is unbounded
        hit = share > 1e-3 * share.max()
        cov_ln[hit, :] = cov_ln[:, hit] = np.nan
        cov_ln[hit, hit] = np.inf
    for k in np.nonzero(np.linalg.norm(Jw, axis=0) == 0)[0]:
        cov_ln[k, :] = cov_ln[:, k] = np.nan
        cov_ln[k, k] = np.inf
    se_ln = np.sqrt(np.clip(np.diag(cov_ln), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_ln / np.outer(se_ln, se_ln)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, 1.0)
    return _Uncertainty(kind, N, dof, chi2, Jw, sv, cov_ln * np.outer(p, p), p * se_ln, corr)


def _test_fits(weighted, p) -> list[TestFit]:
    """How well the fitted model matches each test."""
    fits = []
    for t, s, h in zip(weighted.tests, weighted.sigma, weighted.model_responses(p)):
        d = h - t.H
        fits.append(TestFit(t.id, len(d), float(np.mean(np.abs(d / s) ** 2) / 2),
                            float(np.linalg.norm(d) / np.linalg.norm(t.H)),
                            float(np.sum(np.abs(d) ** 2))))
    return fits
