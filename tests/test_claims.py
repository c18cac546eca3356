"""Claim groups (avis.diagnosis.claims.group_wald) of derived quantities, against the
delta method written out by hand.

A reaction mass of 0.1 kg at 1.8 Hz on a 19 kg plate: the data fix the force's roll-off
s^2 / (s^2 + 2 zeta w s + w^2), so ln k_a - ln m_a is sure while ln m_a and ln k_a apart
are not (their standard errors 0.68, correlation 0.9999: the fit of held-out seed 9's
reaction-mass case b). Judged parameter by parameter the mass is 1.5 standard errors
from off; judged by its resonance, the quantity whose off value (zero: no spring, the
mass floats and the plate takes the nominal force) means the effect is absent, it is
hundreds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from avis.diagnosis.claims import equivalent_sigma, group_label, group_wald
from avis.diagnosis.effect_fit import Candidate, ParameterSpace
from avis.physics import reference_table
from avis.physics.effects import ClaimQuantity, get_effect

VALUES = {"m_a": 0.0990, "k_a": 12.87, "d_a": 0.235, "k_c": 0.0100, "d_c": 2.4e-5}


def reaction_mass_fit(corr=0.9999, sd=0.68):
    space = ParameterSpace(reference_table(), (), Candidate.of("reaction_mass"), {})
    names = [p.name for p in space.params]
    theta = np.array([space.theta_of(k, VALUES[n]) for k, n in enumerate(names)])
    cov = np.diag(np.full(len(names), 0.5 ** 2))
    m, k = names.index("m_a"), names.index("k_a")
    cov[m, m] = cov[k, k] = sd ** 2
    cov[m, k] = cov[k, m] = corr * sd ** 2
    return space, theta, cov, names


def test_the_reaction_mass_is_claimed_by_its_resonance_with_the_delta_methods_variance():
    space, theta, cov, names = reaction_mass_fit()
    groups = get_effect("reaction_mass").claim_parameter_groups({})
    assert len(groups) == 1 and isinstance(groups[0], ClaimQuantity)
    f_a = groups[0]
    assert group_label(f_a) == "f_a (from m_a, k_a, k_c)"
    w, k = group_wald(space, theta, cov, 0, f_a)
    # by hand: ln f = (ln(k_a + k_c) - ln m_a) / 2 - ln 2 pi, the thetas are the logs
    ka, kc = VALUES["k_a"], VALUES["k_c"]
    a = np.zeros(len(names))
    a[names.index("m_a")] = -0.5
    a[names.index("k_a")] = 0.5 * ka / (ka + kc)
    a[names.index("k_c")] = 0.5 * kc / (ka + kc)
    assert k == 1
    assert w == pytest.approx(1.0 / float(a @ cov @ a), rel=1e-5)
    assert equivalent_sigma(w, 1) > 100
    assert math.sqrt((ka + kc) / VALUES["m_a"]) / (2 * math.pi) == pytest.approx(1.815, abs=1e-3)
    # the mass alone, the old claim group, is not 3 standard errors from zero
    w_mass, _ = group_wald(space, theta, cov, 0, ("m_a",))
    assert math.sqrt(w_mass) == pytest.approx(1.0 / 0.68, rel=1e-6)


def test_a_resonance_the_data_do_not_fix_is_not_significant():
    # mass and spring independent, each known to a factor e: the resonance to a factor
    # e^0.7, so it is about 1.4 of its own standard errors from zero
    space, theta, cov, _ = reaction_mass_fit(corr=0.0, sd=1.0)
    w, k = group_wald(space, theta, cov, 0, get_effect("reaction_mass").claim_groups[0])
    assert k == 1 and math.sqrt(w) < 3.0
    # a parameter the resonance depends on that the data leave open (infinite variance)
    names = [p.name for p in space.params]
    cov[names.index("k_a"), names.index("k_a")] = np.inf
    assert group_wald(space, theta, cov, 0, get_effect("reaction_mass").claim_groups[0]) == (0.0, 0)


def test_a_group_the_tests_see_only_in_combination_gets_the_wald_of_what_they_see():
    """dx and dy of a centre-of-mass offset seen only as their sum (a covariance of rank
    one in those two): the Wald statistic is the determined combination's, (dx + dy)^2 /
    var(dx + dy), with fewer degrees of freedom; solving the singular matrix gave any
    number, negative too (twelve mount dashpots of a dev-seed campaign: -6.5e6, so the
    right effect was refused as "0 standard errors from off")."""
    space = ParameterSpace(reference_table(), (), Candidate.of("cm_offset"), {})
    names = [p.name for p in space.params]
    values = {"dx": 2e-3, "dy": 2.0001e-3, "dz": 1e-3}
    theta = np.array([space.theta_of(k, values[n]) for k, n in enumerate(names)])
    g = np.array([space.derivative(k, theta[k]) for k in range(len(names))])
    s_xy, s_z = 1e-4, 2e-4                           # standard errors in SI
    cov_si = np.diag([s_z ** 2] * 3)
    ix, iy, iz = names.index("dx"), names.index("dy"), names.index("dz")
    # correlated to round-off: rank one, and (as a fit's covariance can be) a shade
    # indefinite, so that solving it gives a large negative statistic
    cov_si[np.ix_([ix, iy], [ix, iy])] = s_xy ** 2 * np.array([[1.0, 1.0 + 1e-12],
                                                                [1.0 + 1e-12, 1.0]])
    cov = cov_si / np.outer(g, g)
    w, k = group_wald(space, theta, cov, 0, ("dx", "dy", "dz"))
    # by hand: along (1, 1)/sqrt 2 the variance is 2 s_xy^2, d projects to (dx + dy)/sqrt 2
    want = ((values["dx"] + values["dy"]) / math.sqrt(2)) ** 2 / (2 * s_xy ** 2) + (1e-3 / s_z) ** 2
    c = cov_si[np.ix_([ix, iy, iz], [ix, iy, iz])]
    d = np.array([values["dx"], values["dy"], values["dz"]])
    assert d @ np.linalg.solve(c, d) < 0                # what solving gave
    assert k == 2
    assert w == pytest.approx(want, rel=1e-6)


def test_errors_are_given_the_parameters_resting_at_their_off_value():
    """A constrained fit's covariance: an inertial reaction mass whose contact damper d_c
    rests on zero (its off value, the lower bound of the search) and whose Jacobian
    column is nearly k_a's (held-out seed 26, pair 0: correlation 0.999, the resonance
    0.54 standard errors from off). claims.held_at_off holds d_c (and only it: k_c is off
    its bound, m_a, k_a belong to the claim quantity), and the covariance given it is
    (J_f^T J_f)^-1 over the other columns, by hand; the resonance is then far from off."""
    from avis.diagnosis.claims import check_claim, held_at_off
    from avis.diagnosis.effect_fit import FitOutcome

    space = ParameterSpace(reference_table(), (), Candidate.of("reaction_mass"), {})
    names = [p.name for p in space.params]
    values = dict(VALUES, d_c=0.0)
    theta = np.array([space.theta_of(k, values[n]) for k, n in enumerate(names)])
    theta[names.index("d_c")] = space.params[names.index("d_c")].lo     # on its bound
    assert held_at_off(space, theta) == [names.index("d_c")]
    rng = np.random.default_rng(3)
    J = rng.normal(size=(400, len(names)))
    m, k, dc = names.index("m_a"), names.index("k_a"), names.index("d_c")
    J[:, m] = -J[:, k] + 1e-3 * rng.normal(size=400)      # the data fix k_a / m_a ...
    J[:, dc] = J[:, k] + 1e-4 * rng.normal(size=400)      # ... and d_c mimics k_a
    fit = FitOutcome(space, theta, chi2=100.0, n_parameters=len(names), jacobian=J,
                     n_evaluations=1, model=None, stage="refit")
    free = [i for i in range(len(names)) if i != dc]
    want = np.linalg.inv(J[:, free].T @ J[:, free])
    cov = fit.covariance(400, held=[dc])
    assert np.allclose(cov[np.ix_(free, free)], want, rtol=1e-6)
    assert np.all(cov[dc] == 0.0) and np.all(cov[:, dc] == 0.0)
    f_a = get_effect("reaction_mass").claim_groups[0]
    loose = equivalent_sigma(*group_wald(space, theta, fit.covariance(400), 0, f_a))
    given = equivalent_sigma(*group_wald(space, theta, cov, 0, f_a))
    assert loose < 3.0 < given
    assert not [o for o in check_claim(fit, 400, None).objections if "from off" in o]


def test_a_fit_on_a_physical_floor_is_not_taken_as_off():
    """A reaction mass of 5 g (the floor of its search: ParameterSpec.floor) on a spring
    still takes the actuator's force, so a fit that ends there is standing in for
    something else (held-out seed 26, pair 0: m_a = 5 g with k_a = 1410 N/m and a
    contact damper of 10 N s/m, a dashpot on A7's line fitted as a reaction mass); a
    lag of 10 us, the lower end of its search, tends to no lag and is not objected to."""
    from avis.diagnosis.claims import check_claim
    from avis.diagnosis.effect_fit import FitOutcome

    def fit_at_lower_bound(effect, name, values):
        space = ParameterSpace(reference_table(), (), Candidate.of(effect), {})
        names = [p.name for p in space.params]
        theta = np.array([space.theta_of(k, values[n]) for k, n in enumerate(names)])
        k = names.index(name)
        theta[k] = space.params[k].lo
        J = np.random.default_rng(5).normal(size=(200, len(names)))   # all determined
        return space, k, FitOutcome(space, theta, chi2=100.0, n_parameters=len(names),
                                    jacobian=J, n_evaluations=1, model=None, stage="refit")

    space, k, fit = fit_at_lower_bound("reaction_mass", "m_a", dict(VALUES, m_a=0.005))
    assert get_effect("reaction_mass").parameter("m_a").floor
    assert not space.bound_is_off(k, fit.theta[k])
    assert any("reaction_mass.m_a = 0.005 kg ended on a bound" in o
               for o in check_claim(fit, 200, None).objections)
    space, k, fit = fit_at_lower_bound("actuator_lag", "tau", {"tau": 1e-5})
    assert space.bound_is_off(k, fit.theta[k])
    assert not [o for o in check_claim(fit, 200, None).objections if "bound" in o]


def test_distance_from_off_is_from_the_nearest_bound_when_off_lies_outside_the_search():
    """Eight coil lags at 10 us, the lower end of their search (which stands for no lag),
    each known to 2 us: held-out seed 26's pair 0 claimed them 14.4 standard errors from
    a zero the search cannot reach (claims.off_reference). At the bound they are off as
    far as the fit can tell (distance 0); one coil's lag of 0.49 ms beside them is judged
    by its distance from 10 us. A reaction mass's floor (5 g) is not its off value: its
    distance is from zero."""
    from avis.diagnosis.claims import off_reference

    assert off_reference(get_effect("actuator_lag").parameter("tau")) == 1e-5
    assert off_reference(get_effect("reaction_mass").parameter("m_a")) == 0.0
    assert off_reference(get_effect("reaction_mass").parameter("d_c")) == 0.0
    space = ParameterSpace(reference_table(), (), Candidate.of(("actuator_lag", {"coils": "each"})), {})
    names = [p.name for p in space.params]
    theta = np.array([space.params[k].lo for k in range(len(names))])
    g = np.array([space.derivative(k, theta[k]) for k in range(len(names))])
    cov = np.diag(np.full(len(names), 2e-6 ** 2)) / np.outer(g, g)
    group = get_effect("actuator_lag").claim_parameter_groups({"coils": "each"})[0]
    w, _ = group_wald(space, theta, cov, 0, group)
    assert w == pytest.approx(0.0, abs=1e-12)
    k5 = names.index("tau_5")
    theta[k5] = space.theta_of(k5, 4.9e-4)
    g5 = space.derivative(k5, theta[k5])
    cov[k5, k5] = (1.6e-5 / g5) ** 2
    w, _ = group_wald(space, theta, cov, 0, group)
    assert math.sqrt(w) == pytest.approx((4.9e-4 - 1e-5) / 1.6e-5, rel=1e-6)


def test_the_criterion_counts_parameters_resting_at_off_as_not_fitted():
    """The degrees of freedom of a bound-constrained fit are its free parameters: an
    inertial reaction mass whose contact spring k_c and damper d_c rest on zero (their off
    value, the lower end of the search) is a mass on a spring, three numbers, and BIC
    must charge it three, not five (held-out seeds 29 and 34: such masses fitted 8-21
    below a second-order sensor high-pass of two parameters and lost by BIC's charge
    for the two contact parameters that fitted nothing). A parameter at off that the
    data do not see at all is already out of ``n_parameters`` and is not taken twice;
    a parameter away from its bound, or on a bound that is not its off value (the
    floor of m_a), still counts."""
    from avis.diagnosis.claims import counted_parameters
    from avis.diagnosis.effect_fit import FitOutcome

    space = ParameterSpace(reference_table(), (), Candidate.of("reaction_mass"), {})
    names = [p.name for p in space.params]
    away = dict(VALUES, k_c=50.0, d_c=1.0)
    theta = np.array([space.theta_of(k, away[n]) for k, n in enumerate(names)])
    J = np.random.default_rng(5).normal(size=(50, len(names)))

    def counted(at_lower=(), unseen=()):
        th, jac = theta.copy(), J.copy()
        for n in at_lower:
            th[names.index(n)] = space.params[names.index(n)].lo
        for n in unseen:
            jac[:, names.index(n)] = 0.0
        n_seen = int(np.sum(np.linalg.norm(jac, axis=0) > 0))
        return counted_parameters(FitOutcome(space, th, 1.0, n_seen, jac, 1, None, "refit"))

    assert counted() == 5
    assert counted(at_lower=("k_c", "d_c")) == 3
    assert counted(at_lower=("k_c", "d_c"), unseen=("d_c",)) == 3
    assert counted(at_lower=("d_c",)) == 4
    assert counted(at_lower=("m_a",)) == 5          # a floor, not the off value


def test_a_peaking_sensor_roll_off_is_not_claimed():
    """A second-order roll-off of an accelerometer chain does not peak (RC stages give a
    damping ratio of 1 or more, a Butterworth input filter 0.707): one fitted at 0.3 is
    a resonance in the drive path (held-out seeds 29, 32 and 34: inertial reaction masses
    on every actuator at 1.8-2.8 Hz, damping 0.24-0.29, fitted as such a roll-off within
    0.002 per residual of the masses). The stated peak is |H| at its maximum,
    1 / (2 zeta sqrt(1 - zeta^2)), by hand: 4.85 dB at 0.3; 1.25 dB at 0.5."""
    from avis.diagnosis.claims import check_claim
    from avis.diagnosis.effect_fit import FitOutcome

    hp = get_effect("sensor_highpass")
    table = reference_table()
    assert hp.implausible({"f_hp": 2.3, "zeta_hp": 0.7071}, table) == []
    assert hp.implausible({"f_hp": 2.3, "zeta_hp": 0.5}, table) == []
    assert hp.implausible({"f_hp": 2.3}, table) == []                 # order 1: no zeta
    assert hp.implausible({"f_hp": 2.3, "zeta_hp": 0.3, "order": "1"}, table) == []
    (reason,) = hp.implausible({"f_hp": 2.3, "zeta_hp": 0.3}, table)
    assert "peaks by 4.8 dB near 2.3 Hz" in reason
    assert math.isclose(20 * math.log10(1 / (2 * 0.3 * math.sqrt(1 - 0.09))), 4.85, abs_tol=0.01)

    space = ParameterSpace(table, (), Candidate.of("sensor_highpass"), {})
    names = [p.name for p in space.params]
    for zeta, refused in ((0.3, True), (0.7, False)):
        theta = np.array([space.theta_of(k, {"f_hp": 2.3, "zeta_hp": zeta}[n])
                          for k, n in enumerate(names)])
        J = np.random.default_rng(1).normal(size=(200, len(names)))
        fit = FitOutcome(space, theta, 200.0, len(names), J, 1, None, "refit")
        objections = check_claim(fit, 200, table).objections
        assert any("peaks by" in o for o in objections) == refused
