"""Lane pieces and each agent's nearest ones, on hand-made lanes."""

import numpy as np
import pandas as pd
import pytest

from dipa.data.batch import collate
from dipa.data.cache import load_cached, store
from dipa.data.instances import InstanceSet, WindowConfig, make_instances
from dipa.data.lane_context import (
    LANE_LOOKAHEAD_S,
    LANE_RADIUS_M,
    LANES_PER_AGENT,
    PIECE_POINTS,
    LanePieces,
    base_scene,
)
from dipa.data.lanes import Lanes
from tests.conftest import straight_track


def straight_lane(x0: float, x1: float, y: float) -> np.ndarray:
    """A lane along +x at height y, resampled every metre as dipa.data.lanes does."""
    n = int(round(x1 - x0)) + 1
    return np.stack([np.linspace(x0, x1, n), np.full(n, y)], 1)


def test_a_30_m_lane_is_cut_into_pieces_that_end_at_its_end():
    # 31 points every metre -> 16 every 2 m; pieces of 8 start at 0 and 7, and a last one
    # at 8 ends on the lane's end, overlapping the one before
    pieces = LanePieces.of_lanes(Lanes(("a",), (straight_lane(0.0, 30.0, 5.0),), np.array([3.5])))
    assert len(pieces) == 3
    np.testing.assert_allclose(pieces.points[:, 0, 0], [0.0, 14.0, 16.0])
    np.testing.assert_allclose(pieces.points[:, -1, 0], [14.0, 28.0, 30.0])
    np.testing.assert_allclose(np.diff(pieces.points[..., 0], axis=1), 2.0)
    np.testing.assert_allclose(pieces.points[..., 1], 5.0)
    np.testing.assert_allclose(pieces.widths_m, 3.5)


def test_a_lane_shorter_than_a_piece_is_one_piece_of_distinct_points():
    pieces = LanePieces.of_lanes(Lanes(("short",), (straight_lane(0.0, 5.0, 0.0),), np.array([3.0])))
    assert pieces.points.shape == (1, PIECE_POINTS, 2)
    np.testing.assert_allclose(pieces.points[0, :, 0], np.linspace(0.0, 5.0, PIECE_POINTS))


def test_nearest_pieces_come_nearest_first_within_the_radius():
    # three parallel lanes at y = 0, 4 and 100 m, each one piece from x = 0 to 14 m
    lanes = Lanes(("a", "b", "far"), tuple(straight_lane(0.0, 14.0, y) for y in (0.0, 4.0, 100.0)),
                  np.array([3.0, 3.0, 3.0]))
    pieces = LanePieces.of_lanes(lanes)
    near = pieces.nearest(np.array([[7.0, 3.0], [7.0, 1.0], [-30.0, 0.0], [7.0, 52.0]]))
    assert near.shape == (4, LANES_PER_AGENT)
    assert list(near[0, :3]) == [1, 0, -1]        # 1 m from b, 3 m from a; the far lane is out of reach
    assert list(near[1, :3]) == [0, 1, -1]
    assert list(near[2, :3]) == [0, 1, -1]        # 30 m behind both: ties broken by piece order
    assert (near[3] == -1).all()                   # 48 m from b and from far: beyond LANE_RADIUS_M
    assert LANE_RADIUS_M < 48.0


def test_a_challenge_case_is_on_its_recordings_map():
    assert base_scene("recorded_trackfiles/DR_X/000/case12") == "recorded_trackfiles/DR_X/000"
    assert base_scene("recorded_trackfiles/DR_X/000") == "recorded_trackfiles/DR_X/000"


def two_agents() -> pd.DataFrame:
    frames = range(40)
    return pd.concat([straight_track("a", 0.0, 1.0, 5.0, 0.0, frames),
                      straight_track("b", 10.0, 5.0, 5.0, 0.0, frames)], ignore_index=True)


def lanes_at_1_and_5_m() -> LanePieces:
    return LanePieces.of_lanes(Lanes(("low", "high"),
                                     (straight_lane(-50.0, 300.0, 1.0), straight_lane(-50.0, 300.0, 5.0)),
                                     np.array([3.5, 3.0])))


def test_instances_carry_each_agents_pieces_in_the_instance_frame():
    tracks = two_agents()
    scene = tracks["scene"].iloc[0]
    inst = make_instances(tracks, WindowConfig(), maps={scene: lanes_at_1_and_5_m()})
    assert inst.has_lanes.all()
    batch = collate(inst)
    first = np.flatnonzero(inst.track_ids[:, 0] == "a")[0]
    # target a drives along y = 1 m: its nearest pieces lie on its own lane, at y = 0 in its frame
    points, mask = batch.lane_points[first, 0].numpy(), batch.lane_mask[first, 0].numpy()
    nearest = points[0]
    np.testing.assert_allclose(nearest[:, 1], 0.0, atol=1e-6)
    assert batch.lane_widths[first, 0, 0].item() == pytest.approx(3.5)
    # and the lane at y = 5 m is among them, 4 m to its left
    assert np.isclose(points[mask][:, :, 1], 4.0).all(1).any()


def test_an_agents_pieces_are_those_nearest_to_where_it_heads():
    # a car at 20 m/s along the lane at y = 1 m (pieces every 14 m from x = -50 m): its
    # pieces are the 12 nearest to the point 1.5 s x 20 m/s = 30 m ahead, not the 12
    # nearest to where it stands
    tracks = straight_track("fast", 0.0, 1.0, 20.0, 0.0, range(40))
    pieces = lanes_at_1_and_5_m()
    inst = make_instances(tracks, WindowConfig(), maps={"s": pieces})
    ahead = inst.origin[0] + [30.0, 0.0]
    assert pytest.approx(30.0) == LANE_LOOKAHEAD_S * 20.0
    assert inst.lanes[0, 0].tolist() == pieces.nearest(ahead[None])[0].tolist()
    assert set(inst.lanes[0, 0].tolist()) != set(pieces.nearest(inst.origin[0][None])[0].tolist())


def test_instances_of_a_scene_without_a_map_have_no_lanes():
    inst = make_instances(two_agents(), WindowConfig(), maps={"another scene": lanes_at_1_and_5_m()})
    assert not inst.has_lanes.any() and not collate(inst).lane_mask.any()


def test_joining_instance_sets_moves_their_piece_indices_with_the_tables():
    tracks = two_agents()
    scene = tracks["scene"].iloc[0]
    one = make_instances(tracks, WindowConfig(), maps={scene: lanes_at_1_and_5_m()})
    shifted = LanePieces(lanes_at_1_and_5_m().points + [0.0, 100.0], lanes_at_1_and_5_m().widths_m)
    moved = tracks.assign(y=tracks["y"] + 100.0)
    two = make_instances(moved, WindowConfig(), maps={scene: shifted})
    joined = InstanceSet.concat([one, two])
    assert len(joined.lane_pieces) == len(one.lane_pieces) + len(two.lane_pieces)
    np.testing.assert_allclose(collate(joined).lane_points.numpy(),
                               np.concatenate([collate(one).lane_points.numpy(), collate(two).lane_points.numpy()]))


def test_cached_instances_keep_their_lanes(tmp_path, monkeypatch):
    monkeypatch.setenv("DIPA_SUMO_CACHE", str(tmp_path))
    tracks = two_agents()
    inst = make_instances(tracks, WindowConfig(), maps={tracks["scene"].iloc[0]: lanes_at_1_and_5_m()})
    store("k" * 24, inst)
    back = load_cached("k" * 24)
    np.testing.assert_array_equal(back.lanes, inst.lanes)
    np.testing.assert_array_equal(back.lane_pieces.points, inst.lane_pieces.points)
    np.testing.assert_allclose(collate(back).lane_points.numpy(), collate(inst).lane_points.numpy())
