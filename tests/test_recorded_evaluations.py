"""Each shipped policy's recorded evaluation still holds on today's code (issue 25).

`rat-hil evaluate --record` stores every episode's outcome (seed, termination, forward
distance) in the policy's contract. Re-running a few of those seeds must give the same
outcome: an episode is deterministic for its seed on the pinned versions (constraints.txt),
whatever ran before it in the process (evaluation.py: results do not depend on workers). A
change of the twin, the estimator, the env or the reward that moves a shipped policy's numbers
fails here, and the fix is to re-record (`rat-hil evaluate POLICY --record`, docs/learning.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import onnx
import pytest

from mujoco_twin import physics_version
from rat_hil.sim.evaluation import evaluate

REPO = Path(__file__).resolve().parents[1]
SHIPPED = sorted((REPO / "rat_hil" / "policies").rglob("*.onnx"))
#: seeds re-run per policy: the first recorded one and the first that did not succeed (or the
#: second), so a policy's failures are checked as well as its successes
SEEDS_PER_POLICY = 2


def recorded(policy: Path) -> dict:
    meta = {p.key: p.value for p in onnx.load(str(policy), load_external_data=False).metadata_props}
    return json.loads(meta["evaluation"])


def seeds_to_check(outcomes: list[dict]) -> list[dict]:
    picked = [outcomes[0]]
    misses = [o for o in outcomes[1:] if o["termination"] != "course_end"]
    picked.append(misses[0] if misses else outcomes[1])
    return picked[:SEEDS_PER_POLICY]


def test_every_shipped_policy_records_its_episodes() -> None:
    assert len(SHIPPED) == 16  # 5 privileged, 5 randomised, 5 deployable, 1 estimated
    for policy in SHIPPED:
        e = recorded(policy)
        assert len(e["outcomes"]) == e["n_episodes"] == 50, policy
        assert [o["seed"] for o in e["outcomes"]] == list(
            range(e["first_seed"], e["first_seed"] + 50)
        )
        successes = sum(o["termination"] == "course_end" for o in e["outcomes"])
        assert successes == round(e["success_rate"] * 50), policy


@pytest.mark.skipif(physics_version() != "4.1.0", reason="recorded on MuJoCo 4.1.0")
@pytest.mark.parametrize("policy", SHIPPED, ids=lambda p: str(p.relative_to(p.parents[1])))
def test_recorded_outcomes_hold_on_a_few_seeds(policy: Path) -> None:
    e = recorded(policy)
    assert e["mujoco_version"] == physics_version()
    for want in seeds_to_check(e["outcomes"]):
        (got,) = evaluate(policy, e["terrain"], episodes=1, seed=want["seed"]).episodes
        assert got.termination == want["termination"], (want, got)
        # deterministic: the same binary and seed give the same trajectory; 1 mm of slack
        # only for the 6 decimals the record keeps
        assert got.forward_distance_m == pytest.approx(want["forward_distance_m"], abs=1e-3), (
            want,
            got,
        )
