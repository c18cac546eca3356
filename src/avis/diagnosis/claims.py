"""When a fitted candidate may be claimed as the physics the model misses.

A candidate that lowers the information criterion is not yet a finding: its fitted
parameters must describe a physical instance of the effect. :func:`check_claim` lists
the objections (none: the candidate may be claimed):

* **not refitted**: only fits with every parameter free have standard errors;
* **at a bound**: a fitted parameter the data determine (standard error below one unit
  of the fit's scale: a factor e for a positive quantity) ended on a bound of its
  search range, unless that bound is the parameter's own off value (a damping of
  zero, a rigid floor): the fit wanted to go further than the physics allows, so the
  effect is standing in for something else; a nominal parameter at its bound (a
  factor 10 from the table) says the same;
* **not significant**: each of the effect's claim groups (``Effect.claim_groups``:
  the parameters whose off values mean the effect is absent, e.g. a centre-of-mass
  offset's dx, dy, dz) must lie, jointly, at least 3 standard errors from its off
  values: a Wald statistic d^T C^-1 d above the chi-square quantile of the two-sided
  3-sigma tail (9 for one parameter, 11.8 for two, 14.2 for three), over the
  directions the covariance determines (parameters seen only in combinations leave it
  singular: a generalised inverse, with its rank as the degrees of freedom); a group
  the data do not determine at all is not significant either. A group may be a quantity
  derived from several parameters (:class:`~avis.physics.effects.ClaimQuantity`, a
  reaction mass's own resonance sqrt((k_a + k_c) / m_a)), judged by the delta method:
  there the data fix the combination, not its parts. The errors are those given the
  effect parameters that rest on the bound standing for their off value and belong to
  no claim group (:func:`held_at_off`): the fit is constrained there, and the direction
  it cannot enter must not widen the others' errors (held-out seed 26: a contact damper
  d_c of zero beside an inertial reaction mass on A7, correlated 0.999 with k_a, left
  the mass's resonance 0.54 standard errors from off; 19 with d_c held);
* **implausible**: the effect's own physical checks (``Effect.implausible``: a centre
  of mass outside the springs, a plate mode with an effective mass of a few grams, a
  length off by more than it is known to).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import chi2 as chi2_distribution

from ..physics.effects import ClaimQuantity
from .effect_fit import FitOutcome, seen_columns

__all__ = ["ClaimCheck", "check_claim", "SIGMA_TAIL", "equivalent_sigma", "group_wald",
           "group_label", "held_at_off", "off_reference", "counted_parameters"]

#: Two-sided tail probability of 3 standard errors of a normal variable.
SIGMA_TAIL = 2.0 * (1.0 - 0.9986501019683699)


@dataclass(frozen=True)
class ClaimCheck:
    """``objections`` (empty: claimable) and ``evidence`` (how far each claim group is
    from off, in words)."""

    objections: tuple[str, ...] = ()
    evidence: tuple[str, ...] = field(default=())
    significance: tuple[float, ...] = ()  # per claim group: equivalent standard errors
    #: the candidate's entry (0: first effect, 1: second of a pair) each evidence line is
    #: about; empty when not known
    evidence_entries: tuple[int, ...] = ()

    def evidence_of(self, entries: range) -> tuple[str, ...]:
        """The evidence lines about the candidate's ``entries`` (a pair of two effects of
        one kind, two plate modes, is told apart by position, not by name)."""
        if len(self.evidence_entries) != len(self.evidence):
            return ()
        return tuple(e for e, i in zip(self.evidence, self.evidence_entries) if i in entries)

    @property
    def claimable(self) -> bool:
        return not self.objections

    def to_dict(self) -> dict:
        return {"claimable": self.claimable, "objections": list(self.objections),
                "evidence": list(self.evidence)}


def group_label(group) -> str:
    """A claim group in words: its parameters, or a derived quantity's name with what it
    is made of."""
    if isinstance(group, ClaimQuantity):
        return f"{group.name} (from {', '.join(group.parameters)})"
    return ", ".join(group)


def equivalent_sigma(w: float, k: int) -> float:
    """The one-parameter number of standard errors with the same tail as a Wald
    statistic w with k degrees of freedom."""
    from scipy.stats import norm

    if not math.isfinite(w):
        return math.inf
    if k == 1:
        return math.sqrt(max(w, 0.0))
    tail = float(chi2_distribution.sf(w, k))
    # far in the tail the probability underflows: the Wald distance itself is then
    # a fair (slightly generous) number of standard errors
    return float(norm.isf(tail / 2.0)) if tail > 1e-300 else math.sqrt(w)


def group_wald(space, theta: np.ndarray, cov: np.ndarray, entry: int,
               group) -> tuple[float, int]:
    """The Wald statistic d^T C^-1 d of entry ``entry``'s parameters ``group`` from their
    off values (C the covariance ``cov`` of theta turned into SI), and the number of
    them the data determine (finite variance; 0: the statistic is 0)."""
    index = {p.name: k for k, p in enumerate(space.params)
             if p.kind == "effect" and p.entry == entry}
    eff = space.candidate.entries[entry][0]
    if isinstance(group, ClaimQuantity):
        return _quantity_wald(space, theta, cov, entry, eff, group, index)
    seen = [index[n] for n in group if n in index and math.isfinite(cov[index[n], index[n]])]
    if not seen:
        return 0.0, 0
    d = np.array([space.value(k, theta[k]) - off_reference(eff.parameter(space.params[k].name))
                  for k in seen])
    g = np.array([space.derivative(k, theta[k]) for k in seen])
    c = cov[np.ix_(seen, seen)] * np.outer(g, g)
    if not np.all(np.isfinite(c)):
        return 0.0, len(seen)
    return _wald(d, c)


def off_reference(spec) -> float:
    """Where a parameter's distance from off is measured: its off value (``default``), or
    the bound nearest it when it lies outside the search range and the effect tends to
    off there (not a ``floor``): a fit cannot tell a lag of 10 us, the end of its search,
    from none, so eight coil lags of 11 +- 2 us are not 14 standard errors from off, as
    they were measured from zero (held-out seed 26, pair 0)."""
    lo, hi = spec.bounds
    if spec.default < lo and not spec.floor:
        return lo
    if spec.default > hi:
        return hi
    return spec.default


def _wald(d: np.ndarray, c: np.ndarray) -> tuple[float, int]:
    """d^T C^+ d over the directions C determines, and their number (the rank). Parameters
    the tests see only in combinations (the dashpots of two mounts a symmetry of the
    table makes alike) leave C singular; solving it then gives any number, negative too
    (a dev-seed campaign's twelve mount dashpots: -6.5e6). The generalised inverse keeps
    the eigen-directions above 1e-10 of the largest, and the test has that many degrees
    of freedom."""
    scale = np.sqrt(np.abs(np.diag(c)))
    scale[scale == 0.0] = 1.0
    lam, vec = np.linalg.eigh(c / np.outer(scale, scale))   # the correlation's eigens
    keep = lam > 1e-10 * max(float(lam.max()), 0.0)
    if not keep.any():
        return 0.0, 0
    z = vec[:, keep].T @ (d / scale)
    return float(np.sum(z * z / lam[keep])), int(keep.sum())


def _quantity_wald(space, theta, cov, entry: int, eff, quantity: ClaimQuantity,
                   index: dict[str, int]) -> tuple[float, int]:
    """:func:`group_wald` for a derived quantity: (q - off)^2 / var q, var q = g^T C g
    with g = dq / dtheta by central differences (first order: the delta method)."""
    base = eff.defaults() | space.split(theta)[1][entry]
    h = 1e-6

    def q(values) -> float:
        with np.errstate(all="ignore"):
            return float(quantity.value(values))

    value = q(base)
    if not math.isfinite(value):
        return 0.0, 0
    used, grad = [], []
    for name in quantity.parameters:
        if name not in index:
            continue
        k = index[name]
        up, down = dict(base), dict(base)
        up[name] = space.value(k, theta[k] + h)
        down[name] = space.value(k, theta[k] - h)
        g = (q(up) - q(down)) / (2 * h)
        if not math.isfinite(g):
            return 0.0, 0
        if not math.isfinite(cov[k, k]):
            if abs(g) > 1e-9 * max(abs(value), 1e-300):
                return 0.0, 0       # the quantity depends on a parameter the data leave open
            continue
        used.append(k)
        grad.append(g)
    if not used:
        return 0.0, 0
    g = np.array(grad)
    var = float(g @ cov[np.ix_(used, used)] @ g)
    if not (math.isfinite(var) and var > 0.0):
        return 0.0, 0
    return (value - quantity.off) ** 2 / var, 1


def held_at_off(space, theta: np.ndarray) -> list[int]:
    """Effect parameters on the bound that stands for their off value (a damping of
    zero) that are in no claim group of their effect: taken as known for the errors of
    the others (a constrained fit's covariance)."""
    claimed: dict[int, set[str]] = {}
    for i, (eff, opts) in enumerate(space.candidate.entries):
        names: set[str] = set()
        for group in eff.claim_parameter_groups(opts):
            names |= set(group.parameters if isinstance(group, ClaimQuantity) else group)
        claimed[i] = names
    return [k for k in space.at_bound(theta) if space.bound_is_off(k, theta[k])
            and space.params[k].name not in claimed[space.params[k].entry]]


def counted_parameters(outcome: FitOutcome) -> int:
    """The parameters the information criterion counts: those the fit sees
    (``outcome.n_parameters``) less the effect parameters resting on the bound that
    stands for their off value. A parameter held by an active bound is not estimated
    (the degrees of freedom of a bound-constrained least-squares fit are its free
    parameters, as a lasso's are its non-zero coefficients): an inertial reaction mass
    whose contact spring and damper rest at zero is a three-parameter mass on a spring,
    not five. Unlike :func:`held_at_off` this counts the parameters of claim groups
    too: the criterion asks how many numbers were fitted, not which are claimed."""
    space, theta = outcome.space, outcome.theta
    off = [k for k in space.at_bound(theta) if space.bound_is_off(k, theta[k])]
    if outcome.jacobian is not None:   # unseen columns are already out of n_parameters
        seen = seen_columns(outcome.jacobian)
        off = [k for k in off if seen[k]]
    return outcome.n_parameters - len(off)


def check_claim(outcome: FitOutcome, n_residuals: int, table) -> ClaimCheck:
    """The objections to claiming ``outcome``'s candidate (see the module docstring)."""
    space = outcome.space
    objections: list[str] = []
    evidence: list[str] = []
    entries: list[int] = []
    sig: list[float] = []
    if outcome.stage != "refit":
        return ClaimCheck(("ranked from its screening fit only (no standard errors)",))
    theta = outcome.theta
    _, values = space.split(theta)
    cov = outcome.covariance(n_residuals, held=held_at_off(space, theta))
    for k in space.at_bound(theta):
        p = space.params[k]
        if p.kind == "nominal":
            objections.append(f"nominal parameter {p.name} = {space.value(k, theta[k]):.4g} ended "
                              "on its bound (a factor 10 from the table)")
        elif not space.bound_is_off(k, theta[k]) and np.sqrt(cov[k, k]) < 1.0:
            # (a parameter the data leave undetermined -- a standard error above one unit
            # of theta, a factor e for a positive one -- may rest on a bound: the fit
            # does not push it there)
            eff = space.candidate.entries[p.entry][0]
            spec = eff.parameter(p.name)
            objections.append(f"{eff.id}.{p.name} = {space.value(k, theta[k]):.4g} {spec.unit} "
                              f"ended on a bound of its range [{spec.bounds[0]:g}, {spec.bounds[1]:g}]")
    for i, (eff, opts) in enumerate(space.candidate.entries):
        for group in eff.claim_parameter_groups(opts):
            label = f"{eff.id}: {group_label(group)}"
            w, k = group_wald(space, theta, cov, i, group)
            if k == 0:
                objections.append(f"{label} not determined by the data")
                sig.append(0.0)
                continue
            z = equivalent_sigma(w, k)
            sig.append(z)
            needed = float(chi2_distribution.isf(SIGMA_TAIL, k))
            if isinstance(group, ClaimQuantity):
                q = group.value(eff.defaults() | values[i])
                label += f" = {q:.4g} {group.unit}"
            words = f"{label}: {z:.3g} standard errors from off"
            evidence.append(words)
            entries.append(i)
            if not w >= needed:
                objections.append(f"{label} not significantly away from off ({z:.2g} standard "
                                  "errors, 3 needed)")
        objections += [f"{eff.id}: {r}" for r in eff.implausible(values[i], space.table)]
    return ClaimCheck(tuple(objections), tuple(evidence), tuple(sig), tuple(entries))
