"""Interventions: plans and their speed profiles, branches of a run at decision points, and
`generate --interventions`."""

import json

import numpy as np
import pandas as pd
import pytest

from cosim.generation import PLANS_PER_DECISION, ShardTask, generate_shard
from cosim.interventions import Plan, candidate_plans, speed_profile
from dipa.data.interaction import BRANCH_FILE, BRANCHES, branch_decision

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("v0, plan, last", [
    pytest.param(10.0, Plan("stop", 0.0), 4.0, id="braking-2-mps2"),     # 30 steps of 0.2 m/s
    pytest.param(4.0, Plan("go", 13.0), 10.0, id="accelerating"),
    pytest.param(7.0, Plan("sumo", None), 7.0, id="own-driving-keeps-v0"),
])
def test_speed_profile_by_hand(v0, plan, last):
    v = speed_profile(v0, plan, 30)
    assert v[-1] == pytest.approx(last) and np.all(np.abs(np.diff(np.r_[v0, v])) <= 0.2 + 1e-9)


def test_the_branch_estimate_counts_every_plan_of_every_decision():
    assert len(candidate_plans(8.0, 13.9)) == PLANS_PER_DECISION
    # 60 s recorded; decisions from 0 s and from 28.5 s of the 57 s that leave a horizon,
    # each rerun that far and then held 3 s, five plans each: 60 + 5 * (0 + 3 + 28.5 + 3)
    assert ShardTask("t_junction", 0, 1.0, "out", interventions=2).simulated_s == pytest.approx(232.5)
    assert ShardTask("t_junction", 0, 1.0, "out").simulated_s == 60.0


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    out = tmp_path_factory.mktemp("interventions")
    generate_shard(ShardTask("roundabout_1lane", 1, 1.0, str(out), warmup_s=30.0, interventions=2))
    return out / "roundabout_1lane" / "seed_0001"


def _branch(shard, decision: int, plan: str) -> tuple[dict, pd.DataFrame]:
    folder = shard / BRANCHES / f"roundabout_1lane_s0001_d{decision:02d}_{plan}"
    return json.loads((folder / BRANCH_FILE).read_text()), pd.read_csv(folder / "vehicle_tracks_000.csv")


def test_every_plan_of_every_decision_is_a_branch_listed_in_the_manifest(shard):
    manifest = json.loads((shard / "manifest.json").read_text())
    listed = manifest["interventions"]["branches"]
    assert manifest["interventions"]["found"] == 2 and len(listed) == 2 * PLANS_PER_DECISION
    assert {b["name"] for b in listed} == {p.name for p in (shard / BRANCHES).iterdir()}
    for entry in listed:
        folder = shard / BRANCHES / entry["name"]
        assert {p.name for p in folder.iterdir()} >= {"vehicle_tracks_000.csv", "map.osm", "network.net.xml",
                                                      BRANCH_FILE}
    first, second = (json.loads((shard / BRANCHES / listed[k]["name"] / BRANCH_FILE).read_text())
                     for k in (0, PLANS_PER_DECISION))
    assert first["ego"] != second["ego"]                       # one decision per ego
    # spread over the run: the second no earlier than half-way through the 57 s that leave a horizon
    assert second["decision_frame_id"] > 285


@pytest.mark.parametrize("decision", [1, 2])
def test_a_branch_on_sumos_own_plan_equals_the_unbranched_run(shard, decision):
    meta, branch = _branch(shard, decision, "sumo")
    run = pd.read_csv(shard / "vehicle_tracks_000.csv")
    lo, hi = meta["frames"]
    assert hi - lo + 1 == 40 and meta["decision_frame_id"] == lo + 9     # 1 s history, 3 s horizon
    window = run[run["frame_id"].between(lo, hi)].reset_index(drop=True)
    pd.testing.assert_frame_equal(branch, window)


def test_a_held_plan_changes_the_ego_and_keeps_the_history(shard):
    meta, stopped = _branch(shard, 1, "stop")
    _, own = _branch(shard, 1, "sumo")
    ego = int(meta["ego"])
    before = meta["decision_frame_id"]
    pd.testing.assert_frame_equal(stopped[stopped["frame_id"] <= before].reset_index(drop=True),
                                  own[own["frame_id"] <= before].reset_index(drop=True))
    held = stopped[stopped["track_id"] == ego].set_index("frame_id")
    speed = np.hypot(held["vx"], held["vy"])
    # the exported speed is the position change over a step, which the commanded speed sets
    assert speed.loc[meta["frames"][1]] == pytest.approx(meta["plan_speeds_mps"][-1], abs=0.05)
    free = own[own["track_id"] == ego].set_index("frame_id")
    assert np.hypot(free["vx"], free["vy"]).loc[meta["frames"][1]] > speed.loc[meta["frames"][1]] + 2.0
    assert meta["plan"] == "stop" and meta["target_mps"] == 0.0 and meta["ego_recorded_to_end"]


def test_branches_read_as_data_each_with_its_own_map_and_an_instance_at_the_decision(shard):
    from dipa.data.datasets import load_instances
    from dipa.data.specs import parse_spec

    meta, _ = _branch(shard, 2, "go")
    folder = shard / BRANCHES / meta["name"]
    instances = load_instances(parse_spec(f"sumo:{folder}"), use_cache=False)
    assert set(instances.scene) == {f"{BRANCHES}/{meta['name']}/000"}
    at_decision = instances.frame == meta["decision_frame_id"]
    assert meta["ego"] in set(instances.track_ids[at_decision, 0])
    assert (instances.lanes[at_decision] >= 0).any()            # the branch's map.osm gives lanes
    # branch.json names the ego: marked wherever it is an agent, and nowhere else
    np.testing.assert_array_equal(instances.ego, instances.track_ids == meta["ego"])
    assert instances.ego[:, 1:].any()


def test_a_time_split_of_the_shard_takes_no_instance_from_its_branches(shard):
    from dipa.data.datasets import load_instances
    from dipa.data.specs import parse_spec

    instances = load_instances(parse_spec(f"sumo:{shard}?split=train"), use_cache=False)
    assert len(instances) > 0 and {str(s).split("/")[0] for s in instances.scene} == {"roundabout_1lane"}


def test_the_branches_of_one_decision_share_a_cluster():
    assert branch_decision("branches/roundabout_1lane_s0003_d02_stop/000") == "branches/roundabout_1lane_s0003_d02"
    assert branch_decision("branches/roundabout_1lane_s0003_d02_go/000") == "branches/roundabout_1lane_s0003_d02"
    assert branch_decision("roundabout_1lane/seed_0003/000") == "roundabout_1lane/seed_0003/000"
