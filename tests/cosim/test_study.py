"""Studies: real simulate runs over scenarios x seeds, resumed without rerunning what is
done, pooled into intervals over seeds x minutes, and one plan per folder."""

import json

import pytest

from cosim.study import METRICS_FILE, StudyPlan, aggregate, run_folder, run_study
from dipa.errors import UserInputError

PLAN = StudyPlan(("roundabout_1lane", "t_junction"), (0, 1), 0.4, ("cv",), warmup_s=10.0)


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    from dipa_sumo.shipped import SHIPPED_CV

    out = tmp_path_factory.mktemp("study")
    plan = StudyPlan(PLAN.scenarios, PLAN.seeds, PLAN.minutes, ("cv", f"shipped=cv:{SHIPPED_CV}"), PLAN.warmup_s,
                     conflicts=True)
    failed = run_study(plan, out, workers=2)
    return out, plan, failed


def test_every_run_is_done_and_pooled_per_scenario_and_over_all(study):
    out, plan, failed = study
    assert failed == []
    metrics = aggregate(out, plan)
    assert metrics["runs_done"] == metrics["runs"] == 4
    assert set(metrics["groups"]) == {"roundabout_1lane", "t_junction", "pooled"}
    pooled = metrics["groups"]["pooled"]
    # one cluster per simulated minute of each seed: 0.4 min after a 10 s warm-up lies in minute 0
    assert pooled["predictors"]["cv"]["n_clusters"] == 4
    assert pooled["predictors"]["cv"]["n_instances"] == sum(
        m["predictors"]["cv"]["n_instances"] for m in metrics["groups"].values() if m is not pooled)
    # the same parameters under two labels: paired differences of exactly nothing
    assert pooled["paired"]["differences"]["shipped"]["minFDE"] == {"difference": 0.0, "ci95": [0.0, 0.0]}
    assert {r["predictor"] for r in pooled["ranking"]} == {"cv", "shipped"}
    assert json.loads((out / METRICS_FILE).read_text())["runs"] == 4
    # conflict pairs of every run pooled, over the same seeds x minutes
    conflicts = pooled["conflicts"]["cv"]
    assert conflicts["n_pairs"] == sum(m["conflicts"]["cv"]["n_pairs"] for m in metrics["groups"].values()
                                       if m is not pooled) > 0
    assert conflicts["n_clusters"] == 4 and "ci95" in conflicts and "definition" in pooled["conflicts"]


def test_a_rerun_does_only_what_is_not_done(study):
    out, plan, _ = study
    done = run_folder(out, "t_junction", 1) / "online_metrics.json"
    before = done.stat().st_mtime_ns
    (run_folder(out, "roundabout_1lane", 0) / "online_metrics.json").unlink()
    assert run_study(plan, out, workers=1) == []
    assert done.stat().st_mtime_ns == before
    assert (run_folder(out, "roundabout_1lane", 0) / "online_metrics.json").is_file()


def test_another_plan_in_the_same_folder_is_refused(study):
    out, plan, _ = study
    with pytest.raises(UserInputError, match="holds a study of another plan"):
        run_study(StudyPlan(plan.scenarios, (0, 1, 2), plan.minutes, plan.predictors, plan.warmup_s), out)
