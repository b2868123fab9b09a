"""The conflict experiment: a study grown by seeds until each scenario has enough realised
conflicts, resumable; and the study plans it may grow."""

import json

import pytest

from cosim.conflict_experiment import RESULT_FILE, realised_conflicts
from cosim.study import StudyPlan, differs_only_in_seeds

PLAN = StudyPlan(("junction_priority",), (0, 1), 0.5, ("cv",), 30.0, conflicts=True)


@pytest.mark.parametrize("earlier, same", [
    pytest.param(PLAN.to_json() | {"seeds": [0]}, True, id="fewer-seeds"),
    pytest.param(PLAN.to_json() | {"seeds": [0, 1, 2, 3]}, True, id="more-seeds"),
    pytest.param(PLAN.to_json() | {"minutes": 1.0}, False, id="other-minutes"),
    pytest.param(PLAN.to_json() | {"predictors": ["dipa"]}, False, id="other-predictor"),
    pytest.param(None, False, id="unreadable"),
])
def test_a_plan_over_other_seeds_is_the_same_study(earlier, same):
    assert differs_only_in_seeds(earlier, PLAN) is same


def test_realised_conflicts_are_the_fewest_any_predictor_scored():
    metrics = {"groups": {"a": {"conflicts": {"cv": {"n_realised": 5}, "dipa": {"n_realised": 4},
                                              "definition": "footprints within 0.5 m"}},
                          "b": {"predictors": {}}}}
    assert realised_conflicts(metrics, ("a", "b")) == {"a": 4, "b": 0}


@pytest.mark.integration
def test_seeds_are_added_until_the_target_is_reached_and_a_rerun_resumes(tmp_path, capsys):
    from dipa_sumo.cli import main

    # junction_priority, 30 s each after 30 s of warm-up: seeds 0-1 realise no conflict,
    # seeds 0-3 three, so a target of 3 stops after the second round of two seeds
    args = ["experiment", "conflicts", "--scenario", "junction_priority", "--seeds", "0-5", "--minutes", "0.5",
            "--warmup", "30", "--predictor", "cv", "--target", "3", "--batch", "2", "--workers", "2",
            "--out", str(tmp_path)]
    assert main(args) == 0
    result = json.loads((tmp_path / RESULT_FILE).read_text())
    assert [r["seeds"] for r in result["rounds"]] == [{"junction_priority": 2}, {"junction_priority": 4}]
    assert result["realised"] == {"junction_priority": 3} and result["reached"] == {"junction_priority": True}
    scores = result["scores"]["junction_priority"]["cv"]
    assert scores["n_realised"] == 3 and scores["ci95"]["brier"] is not None and "ssm" in scores
    study = tmp_path / "junction_priority"
    assert "| cv |" in (tmp_path / "conflicts.md").read_text()
    assert (study / "study_conflicts_junction_priority.png").is_file() and (study / "study.md").is_file()
    runs = sorted(p.name for p in (study / "runs").iterdir())
    assert runs == [f"junction_priority_seed{s}" for s in range(4)]
    logs = {p: p.stat().st_mtime_ns for p in (study / "runs").glob("*/simulate.log")}
    capsys.readouterr()
    assert main(args) == 0                                      # resumed: every run is done, none reruns
    assert {p: p.stat().st_mtime_ns for p in logs} == logs
    assert json.loads((tmp_path / RESULT_FILE).read_text())["realised"] == result["realised"]
