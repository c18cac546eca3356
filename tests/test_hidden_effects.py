"""The hidden-effect generator path (avis.harness.hidden_effect), as a short smoke.

This used to be the diagnosis's success-rate check, but its campaigns are made with
avis's own effect code, so it proved only self-consistency; the check of the
diagnosis is now tests/test_diagnosis_independent.py, on campaigns of an independent
model of the table (tests/truth). What remains here is the generator itself, which the
main job's hidden-effect demonstration uses: a plant FMU built with a hidden effect and
co-simulated, whose "measured" campaign the truth model must explain within its noise
while the model without the effect must not.
"""

from __future__ import annotations

import pytest

from avis.diagnosis.effect_fit import CampaignData, FrfModel
from avis.harness.hidden_effect import (REALISTIC_RANGES, HiddenEffectOptions, draw_truth,
                                        hidden_effect_campaign, truth_model)
from avis.physics import TableModel

pytestmark = pytest.mark.slow


def test_every_realistic_range_draws_values_its_effect_accepts():
    from avis.physics import reference_table

    for effect in REALISTIC_RANGES:
        truth = draw_truth(effect, seed=3)
        TableModel(reference_table(), [(effect, {**truth["values"], **truth["options"]})])


def test_a_hidden_time_delay_campaign_is_explained_by_its_truth_and_not_without_it():
    # the twelve tests at 1 V only, short records: the FMU path, not the statistics
    options = HiddenEffectOptions(duration_s=12.0, segment_s=4.0, repeat_levels_v=())
    campaign = hidden_effect_campaign("time_delay", 1, options)
    truth = campaign.extra["truth"]
    assert truth["effect"] == "time_delay" and 5e-4 <= truth["values"]["tau"] <= 3e-3
    assert len(campaign.tests) == 12
    data = CampaignData(campaign, (0.5, 100.0))
    r = data.residuals(truth_model(campaign))
    floor = float(r @ r) / data.n_residuals
    r0 = data.residuals(FrfModel(TableModel(campaign.table), (0.5, 100.0)))
    nominal = float(r0 @ r0) / data.n_residuals
    # the truth within its noise (chi-square per residual about 1 or below; 1.5 the
    # diagnosis's own "explained" threshold), the model without the delay far off
    assert floor < 1.5, floor
    assert nominal > 20 * floor, (nominal, floor)
