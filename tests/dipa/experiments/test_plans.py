"""The plans experiment: an ego-conditioned predictor on intervention branches, with the
ego's plan and with it masked, and the command that runs it."""

import json

import numpy as np
import pytest
import torch

from cosim.generation import ShardTask, generate_shard
from dipa.data.interaction import BRANCHES, branch_decision
from dipa.eval.evaluation import predict_targets
from dipa.experiments.plans import REACTED_M, PlanMasked, plan_experiment, planned_instances, realised_spread
from dipa.model.checkpoint import save_checkpoint
from dipa.model.config import DiPAConfig
from dipa.model.network import DiPA
from dipa.predictors.registry import load_predictor

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def branches(tmp_path_factory):
    """A shard with two decisions' branches, its instances, and an untrained plan model
    (untrained, the plan moves every prediction it reaches)."""
    out = tmp_path_factory.mktemp("plans")
    generate_shard(ShardTask("roundabout_1lane", 1, 1.0, str(out), warmup_s=30.0, interventions=2))
    from dipa.data.datasets import load_instances
    from dipa.data.specs import parse_spec

    shard = out / "roundabout_1lane" / "seed_0001"
    torch.manual_seed(0)
    save_checkpoint(out / "plan.pt", DiPA(DiPAConfig(hidden=16, modes=3, plan=True)))
    predictor = load_predictor(f"dipa:{out / 'plan.pt'}")
    return shard, load_instances(parse_spec(f"sumo:{shard}"), predictor.window.windowing(), use_cache=False), \
        predictor, out


def test_planned_instances_are_branch_targets_with_the_ego_among_their_agents(branches):
    _, instances, _, _ = branches
    sub, unable = planned_instances(instances)
    assert 0 < len(sub) < len(instances) and unable.shape == (len(sub),)
    assert all(str(s).startswith(f"{BRANCHES}/") for s in sub.scene)
    assert not sub.ego[:, 0].any() and sub.ego[:, 1:].any(1).all()
    assert unable.any() and (~unable).any()          # both groups are present at a roundabout


def test_masking_the_plan_equals_the_batch_without_an_ego(branches):
    _, instances, predictor, _ = branches
    sub, _ = planned_instances(instances)
    masked = predict_targets(PlanMasked(predictor), sub)
    unmarked = sub.subset(np.arange(len(sub)))
    unmarked.ego[:] = False
    plain = predict_targets(predictor, unmarked)
    torch.testing.assert_close(masked.mu, plain.mu)
    assert not torch.allclose(predict_targets(predictor, sub).mu, masked.mu)


def test_the_experiment_compares_both_variants_per_group_clustered_by_decision(branches):
    _, instances, predictor, _ = branches
    result = plan_experiment(instances, predictor, seed=0)
    sub, unable = planned_instances(instances)
    groups = result["groups"]
    assert result["instances"] == len(sub) == groups["can_react"]["instances"] + groups["cannot_react"]["instances"]
    spread, row = realised_spread(sub, np.array([branch_decision(str(s)) for s in sub.scene], dtype=object))
    assert groups["reacted"]["instances"] == sum(r >= 0 and spread[r] > REACTED_M for r in row)
    assert result["clusters"] == len({branch_decision(str(s)) for s in sub.scene}) >= 1
    can = result["groups"]["can_react"]
    assert can["instances"] == int((~unable).sum())
    assert can["with_plan"]["minFDE"] != can["plan_masked"]["minFDE"]
    assert can["paired"]["differences"]["with_plan"]["minFDE"]["difference"] == pytest.approx(
        can["with_plan"]["minFDE"] - can["plan_masked"]["minFDE"], abs=1e-6)
    assert can["targets_in_several_branches"] > 0 and can["realised_spread_m"] >= 0
    assert 0 <= can["targets_reacted"] <= can["targets_in_several_branches"]
    c = result["causality"]
    assert c["can_react_change_m"] > 0 and c["ratio"] == pytest.approx(c["cannot_react_change_m"]
                                                                       / c["can_react_change_m"])


def test_realised_spread_is_the_mean_distance_from_the_branches_mean_final_position(branches):
    _, instances, _, _ = branches
    four = instances.subset(np.arange(4))
    four.frame[:], four.track_ids[:, 0] = 10, "v1"
    four.future_mask[:, 0, -1] = True
    # world final positions (0, 0), (0, 3) (the target frame turned a quarter), (0, 3); the
    # fourth is another decision's only branch
    four.origin[:] = [[0, 0], [0, 0], [0, 3], [5, 5]]
    four.yaw[:] = [0, np.pi / 2, 0, 0]
    four.future[:, 0, -1] = [[0, 0], [3, 0], [0, 0], [1, 1]]
    spread, row = realised_spread(four, np.array(["d", "d", "d", "e"], dtype=object))
    # their mean is (0, 2): distances 2, 1, 1
    np.testing.assert_allclose(spread, [4 / 3], atol=1e-5)
    assert row.tolist() == [0, 0, 0, -1]


def test_the_command_writes_plans_json_and_refuses_a_predictor_that_reads_no_plan(branches, tmp_path, capsys):
    from dipa_sumo.cli import main

    shard, _, _, out = branches
    for plain in ("cv", "dipa"):                  # the shipped model reads no plan either
        assert main(["experiment", "plans", "--data", f"sumo:{shard}", "--predictor", plain,
                     "--out", str(tmp_path / "p")]) == 2
        assert f"--predictor {plain}: reads no plan" in capsys.readouterr().err
    args = ["experiment", "plans", "--data", f"sumo:{shard}", "--predictor", f"dipa:{out / 'plan.pt'}",
            "--out", str(tmp_path / "p")]
    assert main(args) == 0
    written = json.loads((tmp_path / "p" / "plans.json").read_text())
    assert written["groups"]["can_react"]["instances"] > 0 and "causality check" in capsys.readouterr().out
    assert main(args) == 2                                    # an existing result is never replaced silently
