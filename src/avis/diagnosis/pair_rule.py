"""When the second member of a pair may be claimed: judged against the first's model error.

A pair is only tried when the best single effect leaves the chi-square per residual above
``explained_chi2`` (:meth:`.diagnose._Search.pairs`): by construction the residual it
builds on is *not* measurement noise. Where the first member is the right physics but its
model is approximate (friction's random-drive linearisation, one reaction mass standing
for eight slightly different actuators, a refit stopped a little short), what it leaves
is a smooth, structured misfit along frequency within each FRF. Any further effect with a
few free parameters removes part of it, and on campaigns of tens of thousands of
residuals the usual standard errors, which assume independent residuals, put that part
many standard errors from off: the held-out seed 8 claimed a back-EMF (4.2 standard
errors) beside a reaction mass and a 4 kg base frame (8.3) beside friction, both fitting
what their first member left.

The second member is therefore judged by two corrections on top of the claim rules of
:mod:`.claims` (which it must pass as well, in the pair's refit with every parameter,
the first member's included, free):

1. **Standard errors robust to correlated residuals.** The covariance of the pair's fit
   is the Newey-West sandwich ``A^-1 B A^-1`` (``A = J^T J``, ``B`` the long-run
   variance of the scores ``s_t = J_t r_t`` summed along frequency within each FRF
   segment, one test's real or imaginary part on the fit grid, with Bartlett weights
   ``1 - l/(L+1)``; segments are independent of each other). The bandwidth ``L`` is
   Andrews' (1991) automatic choice for the Bartlett kernel from an AR(1) fit of the
   residuals, ``L = 1.1447 (alpha T)^(1/3)``, ``alpha = 4 rho^2 / ((1 - rho)^2
   (1 + rho)^2)``, T the segment length: independent residuals (rho about 0, a model
   that explains the data) give L about 0 and the usual errors; a smooth misfit (rho
   near 1) a long window, so a parameter is only as sure as the number of independent
   stretches of misfit it rests on. The robust Wald statistic of each claim group is
   never allowed to exceed the usual one (which already inflates by chi2/dof).
2. **Look-elsewhere.** The second member is the best of every candidate screened on top
   of the first (about twenty): if none were present, the chance that the best of M
   passes a test of tail p is about M p. Its claim groups must pass the Sidak-corrected
   tail ``1 - (1 - p)^(1/M)`` of the 3-sigma tail p (for M = 20: 3.9 equivalent
   standard errors instead of 3).

A real second effect (the truth's ``pair`` class: a sensor high-pass beside a plate mode,
a misalignment beside a base frame) explains a misfit far above the first one's model
error: its fit leaves white residuals, the sandwich equals the usual covariance and it
stands tens to hundreds of standard errors from off. A second effect that only absorbs
model error leaves the structured misfit it could not absorb, and its robust distance
from off falls to a few standard errors, below the corrected threshold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.stats import chi2 as chi2_distribution

from .claims import SIGMA_TAIL, equivalent_sigma, group_wald
from .effect_fit import FitOutcome

__all__ = ["RobustCovariance", "robust_covariance", "andrews_bandwidth", "corrected_tail",
           "SecondMemberCheck", "check_second_member"]


def andrews_bandwidth(rho: float, length: int) -> float:
    """Andrews' (1991, eq. 6.4) automatic Bartlett-kernel bandwidth for an AR(1) process
    with coefficient ``rho`` and ``length`` observations (0 for rho = 0; at most
    ``length - 1``)."""
    rho = min(max(rho, 0.0), 0.99)
    alpha = 4.0 * rho * rho / ((1.0 - rho) ** 2 * (1.0 + rho) ** 2)
    return float(min(1.1447 * (alpha * length) ** (1.0 / 3.0), max(length - 1, 0)))


@dataclass(frozen=True)
class RobustCovariance:
    """The sandwich covariance of theta (``covariance``), the pooled lag-one correlation
    of the residuals along frequency (``rho``) and the bandwidth used (``bandwidth``)."""

    covariance: np.ndarray
    rho: float
    bandwidth: float


def robust_covariance(jacobian: np.ndarray, residuals: np.ndarray,
                      segments: Sequence[int]) -> RobustCovariance:
    """Newey-West sandwich covariance of least-squares parameters whose residuals are
    correlated along each segment (consecutive rows of ``jacobian`` and ``residuals`` of
    lengths ``segments``; rows of different segments independent). Columns the data do
    not see get an infinite variance, as in :meth:`FitOutcome.covariance`."""
    J = np.asarray(jacobian, float)
    r = np.asarray(residuals, float)
    if J.shape[0] != r.shape[0] or sum(segments) != r.shape[0]:
        raise ValueError(f"jacobian rows ({J.shape[0]}), residuals ({r.shape[0]}) and the "
                         f"segments' total ({sum(segments)}) must agree")
    bounds = np.cumsum([0, *segments])
    num = den = 0.0
    for a, b in zip(bounds[:-1], bounds[1:]):
        seg = r[a:b]
        num += float(seg[1:] @ seg[:-1])
        den += float(seg @ seg)
    rho = num / den if den > 0 else 0.0
    length = int(np.median(segments)) if len(segments) else 0
    L = andrews_bandwidth(rho, length)
    lags = int(math.floor(L))

    norms = np.linalg.norm(J, axis=0)
    live = norms > 1e-12 * max(norms.max(initial=0.0), 1e-300)
    p = len(norms)
    cov = np.zeros((p, p))
    if live.any():
        Jl = J[:, live] / norms[live]
        S = Jl * r[:, None]
        B = np.zeros((Jl.shape[1], Jl.shape[1]))
        for a, b in zip(bounds[:-1], bounds[1:]):
            s = S[a:b]
            B += s.T @ s
            for lag in range(1, min(lags, b - a - 1) + 1):
                g = s[lag:].T @ s[:-lag]
                B += (1.0 - lag / (L + 1.0)) * (g + g.T)
        Ainv = np.linalg.pinv(Jl.T @ Jl, rcond=1e-12)
        cov[np.ix_(live, live)] = (Ainv @ B @ Ainv) / np.outer(norms[live], norms[live])
    cov[~live, :] = 0.0
    cov[:, ~live] = 0.0
    cov[~live, ~live] = np.inf
    return RobustCovariance(cov, float(rho), float(L))


def corrected_tail(tried: int, tail: float = SIGMA_TAIL) -> float:
    """The Sidak-corrected tail for the best of ``tried`` candidates: the probability
    that none of ``tried`` null candidates passes is then ``1 - tail``."""
    tried = max(int(tried), 1)
    return float(-math.expm1(math.log1p(-tail) / tried))


@dataclass(frozen=True)
class SecondMemberCheck:
    """``objections`` (empty: the second member may be claimed) and ``evidence`` (its
    claim groups' robust distance from off, the residuals' correlation and the
    look-elsewhere threshold, in words)."""

    objections: tuple[str, ...]
    evidence: tuple[str, ...]
    rho: float
    bandwidth: float
    needed_sigma: float


def check_second_member(pair: FitOutcome, residuals: np.ndarray, segments: Sequence[int],
                        n_residuals: int, tried: int, entry: int = 1) -> SecondMemberCheck:
    """Judge entry ``entry`` of the refitted ``pair`` (see the module docstring):
    ``residuals`` are the pair's weighted residuals on the fit grid (the rows of its
    Jacobian), in ``segments``; ``tried`` the second members screened."""
    if pair.jacobian is None:
        raise ValueError("the pair must be refitted (it has no Jacobian)")
    space = pair.space
    robust = robust_covariance(pair.jacobian, residuals, segments)
    usual = pair.covariance(n_residuals)
    tail = corrected_tail(tried)
    eff, opts = space.candidate.entries[entry]
    objections, evidence = [], []
    needed_sigma = equivalent_sigma(float(chi2_distribution.isf(tail, 1)), 1)
    for group in eff.claim_parameter_groups(opts):
        w_usual, k = group_wald(space, pair.theta, usual, entry, group)
        w_robust, _ = group_wald(space, pair.theta, robust.covariance, entry, group)
        label = f"{eff.id}: {', '.join(group)}"
        if k == 0:
            objections.append(f"{label} not determined by the data")
            continue
        w = min(w_usual, w_robust)
        z = equivalent_sigma(w, k)
        needed = float(chi2_distribution.isf(tail, k))
        evidence.append(f"{label}: {z:.3g} standard errors from off with errors robust to "
                        f"the correlated misfit (lag-one correlation {robust.rho:.2f}, "
                        f"window {robust.bandwidth:.3g} points)")
        if not w >= needed:
            objections.append(
                f"as a second effect, {label} is {z:.2g} standard errors from off with errors "
                f"robust to the misfit the first leaves (lag-one correlation {robust.rho:.2f}); "
                f"{needed_sigma:.2g} needed as the best of {tried} second effects tried: it "
                "may only be fitting the first effect's model error")
    return SecondMemberCheck(tuple(objections), tuple(evidence), robust.rho, robust.bandwidth,
                             needed_sigma)
