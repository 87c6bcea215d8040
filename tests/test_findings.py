"""The paper's findings (SPEC section 6) on a moderate, deterministic run (marked slow).

20 repeats of the seven Table 1 cases, 750 steps, in both dynamics modes: about two minutes
on two cores. The runs are seeded, so the verdicts are fixed for a given code base; a change
that flips one is a change in behaviour worth a look (see the README's reproduction notes).
"""

from __future__ import annotations

import pytest

from baselines.cases import TABLE1_CASES
from baselines.claims import check_claims, physics_claims
from baselines.evaluate import EvalConfig, evaluate

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def summaries():
    return {
        mode: evaluate(EvalConfig(cases=TABLE1_CASES, repeats=20, workers=2,
                                  env={"dynamics": mode}), progress=False)
        for mode in ("ideal", "physics")
    }


@pytest.mark.parametrize("number", ["1", "2", "3", "4a", "4b", "5"])
def test_finding_holds_in_ideal_mode(summaries, number):
    claims = {c.number: c for c in check_claims(summaries["ideal"])}
    assert claims[number].holds, claims[number].measured


def test_physics_mode_close_to_ideal_and_dvc_best(summaries):
    claim = physics_claims(summaries["ideal"], summaries["physics"])[0]
    assert claim.number == "6a" and claim.holds, claim.measured
    # 6b (the paper's Gazebo DVC mean of ~47 m) is reported, not asserted: our reconstructed
    # course is not the paper's (it gives no dimensions), so absolute fitness differs.
