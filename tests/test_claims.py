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
