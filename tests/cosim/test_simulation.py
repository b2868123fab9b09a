"""Real SUMO through libsumo, on short runs."""

import numpy as np
import pytest

from cosim.simulation import SumoSimulation
from dipa.data.kinematics import footprint_overlaps
from dipa.data.tracks import validate_tracks
from sumo_scenarios.catalog import SCENARIOS, Route, Scenario
from sumo_scenarios.plain_xml import PlainNetwork

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def priority_tracks():
    with SumoSimulation("junction_priority", minutes=2.0, warmup_s=40.0) as sim:
        sim.reset(0)
        return sim.run()


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_scenario_runs_and_records_valid_tracks(name):
    with SumoSimulation(name, minutes=0.25, warmup_s=20.0) as sim:
        sim.reset(1)
        tracks = validate_tracks(sim.run())
        assert sim.teleports == 0
    assert tracks["frame"].min() == 201 and tracks["frame"].max() == 350
    assert tracks["track_id"].nunique() >= 3
    if name == "junction_signalised":
        assert (tracks["agent_type"] == "pedestrian").any()


def test_straight_edge_centre_on_lane_and_heading_west(priority_tracks):
    # e_in runs from x = 700 to the junction at x = 500, westbound lanes north of y = 500
    t = priority_tracks
    far = t[(t["x"] > 560) & (t["track_id"].str.startswith("e_in")) & (t["agent_type"] == "car")]
    assert len(far) > 100
    lane_centres = np.array([501.6, 504.8])      # 3.2 m lanes
    on_lane = np.abs(far["y"].to_numpy()[:, None] - lane_centres).min(1) < 1e-3
    assert on_lane.mean() > 0.9                  # the rest are mid lane change (3 s, smooth)
    np.testing.assert_allclose(np.cos(far["yaw"][on_lane]), -1.0, atol=1e-6)
    one = far[on_lane & (far["track_id"] == far["track_id"].iloc[0])].sort_values("frame")
    step_v = np.diff(one["x"].to_numpy()) / 0.1
    np.testing.assert_allclose(step_v, one["vx"].to_numpy()[1:], atol=0.05)


def test_left_turn_heading_turns_counter_clockwise_by_a_quarter(priority_tracks):
    t = priority_tracks
    turners = t[t["track_id"].str.startswith("e_in__s_out")]
    assert turners["track_id"].nunique() >= 1
    for _, g in turners.groupby("track_id"):
        yaw = np.unwrap(g.sort_values("frame")["yaw"].to_numpy())
        if np.isclose(np.cos(yaw[0]), -1, atol=1e-6) and np.isclose(np.sin(yaw[-1]), -1, atol=1e-6):
            assert yaw[-1] - yaw[0] == pytest.approx(np.pi / 2, abs=1e-3)
            return
    pytest.fail("no left-turner was recorded from arm to exit")


def test_minor_arms_yield_to_the_priority_road(priority_tracks):
    t = priority_tracks.assign(dist=np.hypot(priority_tracks["x"] - 500, priority_tracks["y"] - 500),
                               speed=np.hypot(priority_tracks["vx"], priority_tracks["vy"]))
    slowest = t[t["dist"] < 40].groupby("track_id")["speed"].min()
    route = slowest.index.str.split(".").str[0]
    minor = slowest[route.str.startswith(("n_in", "s_in"))]
    major_straight = slowest[route.isin(["e_in__w_out", "w_in__e_out"])]
    assert len(minor) >= 5 and len(major_straight) >= 5
    assert (minor < 2.0).mean() > 0.4 > (major_straight < 2.0).mean()


def test_same_seed_same_tracks_other_seed_other_tracks():
    def run(seed):
        with SumoSimulation("roundabout_1lane", minutes=0.5, warmup_s=20.0) as sim:
            sim.reset(seed)
            return sim.run()

    a, b, c = run(3), run(3), run(4)
    assert a.equals(b)
    assert not a.equals(c)


def _two_lanes_closer_than_a_car_is_wide() -> Scenario:
    """Two parallel one-lane roads whose centre lines are 1 m apart, each with the same
    flow: side by side, the cars' bodies overlap, and SUMO, which checks only vehicles on
    one lane, sees no collision."""
    def network() -> PlainNetwork:
        net = PlainNetwork()
        for road, y in (("a", 0.0), ("b", 1.0)):
            net.node(f"{road}0", 0.0, y, type="priority")
            net.node(f"{road}1", 300.0, y, type="priority")
            net.edge(road, f"{road}0", f"{road}1", 1, 13.89)
        return net

    return Scenario("close_lanes", "two lanes 1 m apart", network,
                    (Route("a", "a", "straight", 0.5), Route("b", "b", "straight", 0.5)), 1800.0,
                    vehicle_mix={"car": 1.0})


def test_vehicles_whose_bodies_overlap_are_removed_and_their_tracks_end():
    with SumoSimulation(_two_lanes_closer_than_a_car_is_wide(), minutes=1.0, warmup_s=10.0) as sim:
        sim.reset(0)
        tracks = sim.run()
        removed = sim.overlap_removals
    assert removed >= 4                      # 30 cars a minute on each road meet side by side
    assert footprint_overlaps(tracks) == 0
    # only a removed car's track ends mid-road while the run goes on (the others end where
    # the 300 m road does, or with the run); cars removed in the warm-up or on their first
    # step have no track
    last = tracks.sort_values("frame").groupby("track_id")[["frame", "x"]].last()
    ended_mid_road = ((last["frame"] < tracks["frame"].max()) & (last["x"] < 290)).sum()
    assert 4 <= ended_mid_road <= removed


def test_a_dead_runs_scratch_folder_is_removed_when_a_simulation_starts():
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from cosim.simulation import SumoSimulation

    dead = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True).stdout)
    left = Path(tempfile.mkdtemp(prefix=f"dipa-sumo-{dead}-"))
    calib = Path(tempfile.mkdtemp(prefix=f"dipa-sumo-calib-{dead}-"))
    with SumoSimulation("t_junction", minutes=0.1, warmup_s=1.0) as sim:
        own = sim.workdir
        assert own.is_dir() and not left.exists() and not calib.exists()
    assert not own.exists()
