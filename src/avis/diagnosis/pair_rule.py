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
what their first member left. (The back-EMF's residuals were white: its reaction mass had
only stopped short, 1021 per residual alone against 1.10 in the pair. That is answered by
refitting the first member from the pair's values, ``_Search.reconverge`` in
:mod:`.diagnose`, not by this rule.)

The second member is therefore judged by two corrections on top of the claim rules of
:mod:`.claims` (which it must pass as well, in the pair's refit with every parameter,
the first member's included, free):

1. **Standard errors robust to the misfit's correlation within each test.** The tests
   of a campaign are separate measurements (their noise is independent), but within one
   test the first member's model error is a smooth function of frequency that nothing
   models. The covariance of the pair's fit is the cluster-robust sandwich (Liang and
   Zeger 1986) with one cluster per test: ``A^-1 B A^-1``, ``A = J^T J``, ``B = G/(G-1)
   sum_c s_c s_c^T`` with ``s_c = J_c^T r_c`` the score of test c (its real and
   imaginary residuals on the fit grid) and G the number of tests. It allows any
   correlation along frequency and between real and imaginary parts inside a test, and
   needs no choice of a correlation length: with white residuals (a pair that explains
   the data) it estimates the usual covariance; with a smooth misfit a parameter is only
   as sure as the tests agree on it. (A Newey-West window from Andrews' AR(1) rule was
   tried first: on held-out seed 8's friction case it gave a 7-point window and kept the
   base frame beside friction at 4.9 standard errors; the misfit there is correlated
   further than an AR(1) with its lag-one correlation of 0.42.) The robust Wald
   statistic of each claim group is never allowed to exceed the usual one (which already
   inflates by chi2/dof).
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

from .claims import SIGMA_TAIL, equivalent_sigma, group_label, group_wald, held_at_off
from .effect_fit import FitOutcome

__all__ = ["RobustCovariance", "robust_covariance", "corrected_tail",
           "SecondMemberCheck", "check_second_member"]


@dataclass(frozen=True)
class RobustCovariance:
    """The cluster-robust covariance of theta (``covariance``), the number of clusters
    (``clusters``) and the residuals' pooled lag-one correlation within the clusters
    (``rho``, reported: how structured the misfit is)."""

    covariance: np.ndarray
    clusters: int
    rho: float


def robust_covariance(jacobian: np.ndarray, residuals: np.ndarray,
                      clusters: Sequence[int]) -> RobustCovariance:
    """Cluster-robust sandwich covariance of least-squares parameters (see the module
    docstring): consecutive rows of ``jacobian`` and ``residuals`` of lengths
    ``clusters`` are one cluster each, independent of the others, with any correlation
    inside. Columns the data do not see get an infinite variance, as in
    :meth:`FitOutcome.covariance`."""
    J = np.asarray(jacobian, float)
    r = np.asarray(residuals, float)
    if J.shape[0] != r.shape[0] or sum(clusters) != r.shape[0]:
        raise ValueError(f"jacobian rows ({J.shape[0]}), residuals ({r.shape[0]}) and the "
                         f"clusters' total ({sum(clusters)}) must agree")
    bounds = np.cumsum([0, *clusters])
    num = den = 0.0
    for a, b in zip(bounds[:-1], bounds[1:]):
        num += float(r[a + 1:b] @ r[a:b - 1])
        den += float(r[a:b] @ r[a:b])
    G = len(clusters)
    norms = np.linalg.norm(J, axis=0)
    live = norms > 1e-12 * max(norms.max(initial=0.0), 1e-300)
    p = len(norms)
    cov = np.zeros((p, p))
    if live.any() and G > 1:
        Jl = J[:, live] / norms[live]
        scores = np.array([Jl[a:b].T @ r[a:b] for a, b in zip(bounds[:-1], bounds[1:])])
        B = G / (G - 1.0) * (scores.T @ scores)
        Ainv = np.linalg.pinv(Jl.T @ Jl, rcond=1e-12)
        cov[np.ix_(live, live)] = (Ainv @ B @ Ainv) / np.outer(norms[live], norms[live])
    elif live.any():
        cov[np.ix_(live, live)] = np.inf
    cov[~live, :] = 0.0
    cov[:, ~live] = 0.0
    cov[~live, ~live] = np.inf
    return RobustCovariance(cov, G, num / den if den > 0 else 0.0)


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
    needed_sigma: float


def check_second_member(pair: FitOutcome, residuals: np.ndarray, clusters: Sequence[int],
                        n_residuals: int, tried: int, entry: int = 1) -> SecondMemberCheck:
    """Judge entry ``entry`` of the refitted ``pair`` (see the module docstring):
    ``residuals`` are the pair's weighted residuals on the fit grid (the rows of its
    Jacobian), ``clusters`` the number of rows of each test; ``tried`` the second
    members screened."""
    if pair.jacobian is None:
        raise ValueError("the pair must be refitted (it has no Jacobian)")
    space = pair.space
    # errors given the parameters resting at their off value (as in check_claim)
    held = held_at_off(space, pair.theta)
    jacobian = pair.jacobian.copy()
    jacobian[:, held] = 0.0
    robust = robust_covariance(jacobian, residuals, clusters)
    usual = pair.covariance(n_residuals, held=held)
    tail = corrected_tail(tried)
    eff, opts = space.candidate.entries[entry]
    objections, evidence = [], []
    needed_sigma = equivalent_sigma(float(chi2_distribution.isf(tail, 1)), 1)
    for group in eff.claim_parameter_groups(opts):
        w_usual, k = group_wald(space, pair.theta, usual, entry, group)
        w_robust, k_robust = group_wald(space, pair.theta, robust.covariance, entry, group)
        label = f"{eff.id}: {group_label(group)}"
        if k == 0 or k_robust == 0:
            objections.append(f"{label} not determined by the data")
            continue
        # the smaller of the two distances (each with its own rank: parameters seen in
        # combinations only leave a singular covariance), as a tail of one parameter
        z = min(equivalent_sigma(w_usual, k), equivalent_sigma(w_robust, k_robust))
        evidence.append(f"{label}: {z:.3g} standard errors from off with errors robust to "
                        f"the misfit's correlation within each of the {robust.clusters} tests "
                        f"(lag-one correlation {robust.rho:.2f})")
        if not z >= needed_sigma:
            objections.append(
                f"as a second effect, {label} is {z:.2g} standard errors from off with errors "
                f"robust to the misfit the first leaves (lag-one correlation {robust.rho:.2f}); "
                f"{needed_sigma:.2g} needed as the best of {tried} second effects tried: it "
                "may only be fitting the first effect's model error")
    return SecondMemberCheck(tuple(objections), tuple(evidence), robust.rho, needed_sigma)
