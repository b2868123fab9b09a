"""What-if queries: retimed paths, counterfactual determinism, the command."""

import json

import numpy as np
import pytest

from cosim.interventions import Plan
from cosim.whatif import retimed_path, spearman, summarise_whatif

pytestmark = pytest.mark.integration


def test_retimed_path_follows_the_geometry_then_goes_straight():
    geometry = np.array([[5.0, 0.0], [5.0, 5.0]])            # east 5 m, then north 5 m
    path = retimed_path(np.zeros(2), geometry, 0.0, np.full(30, 10.0))   # 1 m per step
    assert path[4] == pytest.approx([5.0, 0.0]) and path[9] == pytest.approx([5.0, 5.0])
    assert path[29] == pytest.approx([5.0, 25.0])             # on along the last direction


def test_spearman():
    assert spearman(np.array([1, 2, 3]), np.array([10, 20, 30])) == pytest.approx(1.0)
    assert spearman(np.array([1, 2, 3]), np.array([3, 2, 1])) == pytest.approx(-1.0)
    assert spearman(np.array([1, 1, 1]), np.array([3, 2, 1])) is None


def test_counterfactual_reruns_are_deterministic_and_plans_change_the_outcome():
    from cosim.simulation import SumoSimulation
    from cosim.whatif import find_decisions, realised_outcome
    from dipa.data.instances import WindowConfig
    from dipa.predictors.constant_velocity import ConstantVelocity

    cfg = WindowConfig()
    with SumoSimulation("roundabout_1lane", 1.0, warmup_s=30.0) as sim:
        decisions = find_decisions(sim, ConstantVelocity(30), cfg, 1, 2, None)
    assert len(decisions) == 2 and decisions[0]["ego"] != decisions[1]["ego"]
    d = decisions[0]
    runs = [realised_outcome("roundabout_1lane", 1.0, 30.0, 1, d, Plan("sumo", None), 30) for _ in range(2)]
    assert runs[0] == runs[1]
    stop = realised_outcome("roundabout_1lane", 1.0, 30.0, 1, d, Plan("stop", 0.0), 30)
    assert stop != runs[0]


def test_whatif_command_writes_decisions_and_rank_agreement(tmp_path, capsys):
    from dipa_sumo.cli import main

    assert main(["whatif", "--scenario", "roundabout_1lane", "--seed", "1", "--predictor", "cv", "--decisions", "2",
                 "--minutes", "1", "--warmup", "30", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "whatif.json").read_text())
    assert len(result["decisions"]) == 2 and result["predictor"] == "cv" and not result["reads_plans"]
    # spread over the run: the second no earlier than half-way through the 57 s that leave a horizon
    assert result["decisions"][1]["time_s"] - 30.0 >= 28.5
    for d in result["decisions"]:
        assert [c["plan"] for c in d["candidates"]] == ["sumo", "stop", "slow", "keep", "go"]
        assert all(0.0 <= c["predicted_risk"] <= 1.0 and "min_distance_m" in c["realised"] for c in d["candidates"])
        # cv reads no plan: conditioned and unconditioned are the same predictions and draws
        assert all(c["predicted_risk"] == c["unconditioned"]["predicted_risk"] for c in d["candidates"])
        assert d["rank_agreement"]["conditioned"] == d["rank_agreement"]["unconditioned"]
        assert d["plan_effects"] is None
    assert result["rank_agreement"]["conditioned"] == result["rank_agreement"]["unconditioned"]
    assert "causality" not in result
    out = capsys.readouterr().out
    assert "safest predicted plan" in out and "cv reads no plan" in out
    assert main(["whatif", "--scenario", "roundabout_1lane", "--out", str(tmp_path)]) == 2      # no silent overwrite


def test_an_ego_conditioned_predictor_is_scored_with_each_plan_and_checked_for_causality(tmp_path):
    import torch

    from dipa.model.checkpoint import save_checkpoint
    from dipa.model.config import DiPAConfig
    from dipa.model.network import DiPA
    from dipa_sumo.cli import main

    torch.manual_seed(0)
    save_checkpoint(tmp_path / "plan.pt", DiPA(DiPAConfig(hidden=16, modes=3, plan=True)))   # untrained: plans move it
    assert main(["whatif", "--scenario", "junction_priority", "--seed", "2",
                 "--predictor", f"dipa:{tmp_path / 'plan.pt'}", "--decisions", "2", "--minutes", "1",
                 "--warmup", "40", "--out", str(tmp_path / "w")]) == 0
    result = json.loads((tmp_path / "w" / "whatif.json").read_text())
    assert result["reads_plans"] and set(result["rank_agreement"]) == {"conditioned", "unconditioned"}
    risks = [(c["predicted_risk"], c["unconditioned"]["predicted_risk"]) for d in result["decisions"]
             for c in d["candidates"]]
    assert any(a != b for a, b in risks)
    c = result["causality"]
    assert c["can_react_count"] + c["cannot_react_count"] > 0 and c["definition"]


def test_the_rank_agreement_interval_over_two_decisions_by_hand():
    # resampling two decisions (0.2, 0.6) gives means 0.2, 0.4, 0.6 with odds 1/4, 1/2, 1/4:
    # the 2.5th and 97.5th percentiles are the extremes
    decisions = [{"rank_agreement": {"conditioned": v, "unconditioned": None}, "plan_effects": None}
                 for v in (0.2, 0.6)]
    out = summarise_whatif(decisions)
    assert out["rank_agreement"]["conditioned"] == pytest.approx(0.4)
    assert out["rank_agreement_ci95"]["conditioned"] == pytest.approx([0.2, 0.6])
    assert out["rank_agreement"]["unconditioned"] is None and out["decisions_with_agreement"]["unconditioned"] == 0
