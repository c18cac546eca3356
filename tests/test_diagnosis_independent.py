"""The diagnosis on campaigns it did not generate: one campaign per class of the
independent truth model (tests/truth), at a fixed seed, judged by the truth's own
answer table (tests/truth/right_answers.toml, with its reasons).

The truth model is a second model of the table written from the physics without
avis's code (tests/truth/README.md); its campaigns carry a table 3 % off Table 1 in
every unknown (d2 = d1), an effect drawn over a wide physical range, noise from the
floor, the sensor and the amplifier, and for friction and hardening a time-domain
simulation with H1 at two drive levels. Right answers: the avis name of the same
physics; "no missing effect" on clean campaigns; "unexplained" where no catalog effect
applies (a hysteretic loss factor, a hardening spring); a pair only when both members
and nothing else are named.

The campaigns are generated and diagnosed once, in two worker processes, in a module
fixture. Measured 2026-12-16: 33 min wall on the shared 2-core machine (load average
5-7 from other processes), 15.3 min of CPU in the two workers, so about 8 min when both
cores are free; the friction campaign alone is about half of it (15 tests at two levels,
and pairs on top of friction, each evaluation solving the random-drive linearisation
per test).
"""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from truth.campaigns import CATALOG_FREE_CLASSES, CLASSES
from truth.score import judge

pytestmark = pytest.mark.slow

#: The fixed set: case 0 of each class at this seed (also the first of the development
#: set; the per-class rates in docs/diagnosis.md come from other seeds).
SEED = 1
#: The time-domain classes first: they take longest.
ORDER = sorted(CLASSES, key=lambda c: c not in ("friction", "hardening_mounts"))


def _diagnose_class(args):
    cls, folder = args
    from truth.campaigns import draw_truth, measure, write_campaign

    from avis.diagnosis.diagnose import diagnose
    from avis.identification.campaign_io import load_campaign

    truth = draw_truth(cls, SEED, 0)
    tests, info = measure(truth)
    path = write_campaign(Path(folder) / f"{cls}_0", truth, tests, info)
    result = diagnose(load_campaign(path))
    return cls, json.loads((path / "truth.json").read_text()), result.to_dict()


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    root = tmp_path_factory.mktemp("truth_campaigns")
    with ProcessPoolExecutor(max_workers=2) as pool:
        out = {cls: (truth, result) for cls, truth, result in
               pool.map(_diagnose_class, [(c, str(root)) for c in ORDER])}
    for cls in CLASSES:
        truth, result = out[cls]
        outcome, said = judge(truth, result)
        print(f"{cls:<24} {outcome:<8} {said:<60} chi2 nominal "
              f"{result['error_before']['chi2_per_point']:.4g} after "
              f"{(result['error_after'] or {}).get('chi2_per_point')} {result['elapsed_s']:.0f} s")
    return out


@pytest.mark.parametrize("cls", CLASSES)
def test_the_right_answer_for_each_class(results, cls):
    truth, result = results[cls]
    outcome, said = judge(truth, result)
    assert outcome == "right", f"{cls}: avis said {said}: {result['verdict']['text']}"


def test_a_clean_campaign_has_no_missing_effect(results):
    truth, result = results["clean"]
    assert result["verdict"]["kind"] == "no_missing_effect", result["verdict"]["text"]
    assert result["best"] is None
    # the refitted nominal model (d2 tied to d1) reaches the noise
    assert result["error_before"]["chi2_per_point"] < 1.5


@pytest.mark.parametrize("cls", CATALOG_FREE_CLASSES)
def test_physics_no_catalog_holds_is_unexplained_not_a_wrong_name(results, cls):
    truth, result = results[cls]
    assert result["verdict"]["kind"] == "unexplained", result["verdict"]["text"]
    assert result["error_before"]["chi2_per_point"] > 1.5  # the misfit is there
