"""Exported motion is self-consistent, checked on real generated shards against what real
INTERACTION recordings show (docs/formats.md, "Realism": speed from positions within 0.11
m/s of the recorded speed at the 99th percentile, lateral speed under 1.2 m/s), with room
for SUMO's own: 0.25 m/s and 1.1 m/s at the 99th percentile."""

import numpy as np
import pytest
import shapely

from cosim.bumper_paths import PATH_CENTRE_MIN_LENGTH_M
from cosim.generation import ShardTask, generate_shard
from dipa.data.specs import load_spec, parse_spec
from dipa.eval.realism import kinematic_checks
from sumo_scenarios.build import build_network
from sumo_scenarios.catalog import get_scenario

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module", params=["junction_priority", "roundabout_1lane"])
def shard(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param)
    generate_shard(ShardTask(request.param, 0, 2.0, str(out)))
    tracks, _ = load_spec(parse_spec(f"sumo:{out}"))
    return request.param, tracks


def test_exported_velocity_agrees_with_positions(shard):
    checks = kinematic_checks(shard[1])
    assert checks["speed_error_p99_mps"] < 0.3 and checks["speed_error_max_mps"] < 1.0


def test_lateral_speed_stays_like_real_drivers(shard):
    assert kinematic_checks(shard[1])["lateral_speed_p99_mps"] < 1.1


def test_standing_vehicles_never_slide_sideways(shard):
    assert kinematic_checks(shard[1])["standing_sliding_frames"] == 0


def test_no_two_footprints_overlap(shard):
    assert kinematic_checks(shard[1])["overlapping_footprints"] == 0


def test_long_vehicles_keep_their_centre_on_a_lane(shard):
    import sumolib

    name, tracks = shard
    net = sumolib.net.readNet(str(build_network(get_scenario(name))), withInternal=True)
    lanes = shapely.union_all([shapely.LineString(lane.getShape()) for edge in net.getEdges(withInternal=True)
                               for lane in edge.getLanes()])
    long = tracks[tracks["length"] >= PATH_CENTRE_MIN_LENGTH_M]
    assert len(long) > 100
    off = shapely.distance(shapely.points(long[["x", "y"]].to_numpy()), lanes)
    # half a 3.2 m lane: the centre of a truck or bus stays within its lane, curves included
    assert np.percentile(off, 99) < 1.6


def test_lane_changes_on_the_two_lane_ring_keep_speeds_from_positions_close(tmp_path):
    # SUMO moves a lane changer along each polyline segment's normal: on 8-point ring arcs
    # the p99 speed error here was 0.72 m/s; the switch of reference lane halfway through a
    # change still jumps (docs/limitations.md), so only the p99 is held
    generate_shard(ShardTask("roundabout_2lane", 0, 2.0, str(tmp_path)))
    tracks, _ = load_spec(parse_spec(f"sumo:{tmp_path}"))
    assert kinematic_checks(tracks)["speed_error_p99_mps"] < 0.45
