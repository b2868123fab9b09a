import numpy as np
import pandas as pd
import pytest

from dipa.data.batch import collate, frame_to_world
from dipa.data.features import HISTORY_FEATURES
from dipa.data.instances import WindowConfig, make_instances, target_futures
from dipa.data.track_columns import Anchors, TrackColumns
from tests.conftest import straight_track

CFG = WindowConfig(history_frames=10, future_frames=30, stride=10)


def north_car() -> pd.DataFrame:
    """Drives north (yaw pi/2) at 1 m/s from (10, 20); at t0 = frame 9 it is at (10, 20.9)."""
    return straight_track("ego", 10.0, 20.0, 0.0, 1.0, range(40))


def test_single_window_in_target_frame():
    inst = make_instances(north_car(), CFG)
    assert len(inst) == 1 and inst.frame[0] == 9
    np.testing.assert_allclose(inst.origin[0], [10.0, 20.9])
    assert inst.yaw[0] == pytest.approx(np.pi / 2)
    x, y, c, s, vx, vy, sp = (HISTORY_FEATURES.index(n) for n in HISTORY_FEATURES)
    hist = inst.history[0, 0]
    np.testing.assert_allclose(hist[-1, [x, y]], [0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(hist[-2, [x, y]], [-0.1, 0.0], atol=1e-6)
    np.testing.assert_allclose(hist[-1, [c, s, vx, vy, sp]], [1.0, 0.0, 1.0, 0.0, 1.0], atol=1e-6)
    np.testing.assert_allclose(inst.future[0, 0, 0], [0.1, 0.0], atol=1e-5)
    np.testing.assert_allclose(inst.future[0, 0, -1], [3.0, 0.0], atol=1e-5)
    assert inst.history_mask.all() and inst.future_mask[0, 0].all()


def test_stride_gives_one_window_per_stride_while_fully_observed():
    long = straight_track("ego", 0, 0, 1, 0, range(60))
    assert list(make_instances(long, CFG).frame) == [9, 19, 29]


def test_gap_in_track_removes_windows_that_span_it():
    long = straight_track("ego", 0, 0, 1, 0, range(60))
    # windows are frames t0-9 .. t0+30: only t0 = 9 avoids frame 45
    assert list(make_instances(long[long["frame"] != 45], CFG).frame) == [9]


def test_neighbours_nearest_first_within_radius():
    ego = north_car()
    east3 = straight_track("east3", 13.0, 20.9, 0.0, 0.0, range(5, 12))     # 3 m east at t0
    west5 = straight_track("west5", 5.0, 20.9, 0.0, 0.0, range(9, 10))      # 5 m west
    far = straight_track("far", 70.0, 20.9, 0.0, 0.0, range(40))         # 60 m: outside radius
    inst = make_instances(pd.concat([ego, far, west5, east3]), CFG)
    assert sorted(inst.track_ids[:, 0]) == ["ego", "far"]
    inst = inst.subset(inst.track_ids[:, 0] == "ego")
    assert list(inst.track_ids[0]) == ["ego", "east3", "west5"]
    # east of a north-facing car is its right: (0, -3) in the target frame
    np.testing.assert_allclose(inst.history[0, 1, -1, :2], [0.0, -3.0], atol=1e-5)
    np.testing.assert_allclose(inst.history[0, 2, -1, :2], [0.0, 5.0], atol=1e-5)
    # east3 is seen from frame 5 only: history frames 0..4 are masked
    assert list(inst.history_mask[0, 1]) == [False] * 5 + [True] * 5
    assert inst.future_mask[0, 1].sum() == 2   # frames 10, 11


def test_neighbour_cap():
    others = [straight_track(f"n{i}", 10.0 + i, 20.9, 0, 0, range(9, 10)) for i in range(1, 6)]
    inst = make_instances(pd.concat([north_car(), *others]),
                          WindowConfig(max_neighbours=2))
    assert list(inst.track_ids[0]) == ["ego", "n1", "n2"]


def test_split_picks_targets_and_masks_out_of_split_futures():
    ego = north_car()
    other = straight_track("other", 12.0, 20.0, 0.0, 1.0, range(40))
    tracks = pd.concat([ego, other], ignore_index=True)
    in_split = pd.Series(tracks["track_id"] == "ego")
    inst = make_instances(tracks, CFG, in_split=in_split)
    assert list(inst.track_ids[:, 0]) == ["ego"]
    assert inst.future_mask[0, 0].all() and not inst.future_mask[0, 1].any()
    assert inst.history_mask[0, 1].all()


def test_given_anchors_and_partial_future():
    anchors = pd.DataFrame({"scene": ["s"], "track_id": ["ego"], "frame": [30]})
    inst = make_instances(north_car(), CFG, anchors=anchors)
    assert inst.frame[0] == 30 and inst.future_mask[0, 0].sum() == 9   # frames 31..39


def test_target_futures_are_the_instances_target_futures():
    # a turning target with a full future, one censored by its track's end and one out of
    # the split: the scorer's future-only path must give exactly what the featuriser gives
    track = north_car()
    track.loc[track["frame"] >= 35, ["yaw", "vx", "vy"]] = [np.pi, -2.0, 0.0]
    other = straight_track("other", 12.0, 20.0, -1.0, 0.5, range(40))
    tracks = pd.concat([track, other], ignore_index=True)
    in_split = tracks["frame"] < 38
    anchors = Anchors(np.array(["s"] * 3, object), np.array(["ego", "ego", "other"], object), np.array([9, 15, 5]))
    cols = TrackColumns.from_table(tracks, in_split.to_numpy())
    inst = make_instances(cols, WindowConfig(max_neighbours=0), anchors=anchors, require_future=False)
    future, mask, end = target_futures(cols, anchors, CFG.future_frames)
    assert mask.sum(1).tolist() == [28, 22, 30]
    np.testing.assert_array_equal(future, inst.future[:, 0])
    np.testing.assert_array_equal(mask, inst.future_mask[:, 0])
    np.testing.assert_array_equal(end, inst.target_end)


def test_frame_to_world_inverts_the_target_frame():
    tracks = pd.concat([north_car(), straight_track("b", 15.0, 25.0, -1.0, 0.5, range(40))])
    inst = make_instances(tracks, CFG)
    batch = collate(inst)
    world = frame_to_world(batch.future, batch.origin, batch.yaw)
    for i in range(len(inst)):
        for a, tid in enumerate(inst.track_ids[i]):
            frames = inst.frame[i] + np.arange(1, 31)
            truth = tracks[tracks["track_id"] == tid].set_index("frame").loc[frames, ["x", "y"]].to_numpy()
            np.testing.assert_allclose(world[i, a].numpy(), truth, atol=1e-4)


def test_a_gap_drops_only_the_windows_that_span_it():
    long = straight_track("ego", 0, 0, 1, 0, range(200))
    gappy = long[~long["frame"].between(100, 104)]
    # windows t0-9 .. t0+30 that avoid frames 100-104: t0 <= 69 before it, t0 >= 114 after it
    assert list(make_instances(gappy, CFG).frame) == [9, 19, 29, 39, 49, 59, 69, 119, 129, 139, 149, 159, 169]


def test_a_neighbour_with_a_gap_masks_only_its_missing_frames():
    ego = straight_track("ego", 0.0, 0.0, 1.0, 0.0, range(60))
    other = straight_track("other", 0.0, 5.0, 1.0, 0.0, range(60))
    other = other[~other["frame"].isin([12, 13])]          # two frames missing in ego's history
    inst = make_instances(pd.concat([ego, other], ignore_index=True), CFG)
    first = inst.frame.tolist().index(19)                  # history frames 10..19
    mask = inst.history_mask[first, 1]
    assert mask.tolist() == [True, True, False, False] + [True] * 6
    assert inst.future_mask[first, 1].all()


def test_target_end_is_the_recorded_heading_and_speed_at_the_last_future_frame():
    track = north_car()
    turn = track["frame"] >= 35                # it turns west (yaw pi) and speeds up to 2 m/s
    track.loc[turn, ["yaw", "vx", "vy"]] = [np.pi, -2.0, 0.0]
    inst = make_instances(track, CFG, anchors=pd.DataFrame({"scene": ["s", "s"], "track_id": ["ego", "ego"],
                                                            "frame": [9, 15]}), require_future=False)
    np.testing.assert_allclose(inst.target_end[0], [np.pi / 2, 2.0], atol=1e-6)   # relative to the t0 yaw
    assert np.isnan(inst.target_end[1]).all()                                     # frame 45 is not recorded


@pytest.mark.parametrize("shuffled", [False, True], ids=["rows_in_frame_order", "rows_shuffled"])
def test_keyed_rows_give_the_columns_of_the_same_table(shuffled):
    # the recorder's keyed rows come in frame order (the radix path); any other order takes
    # the two-key sort: both must give exactly what the validated table gives
    tracks = pd.concat([straight_track(name, x0, 0.0, 2.0, 1.0, range(f0, f0 + 5))
                        for name, x0, f0 in (("b", 0.0, 0), ("a", 10.0, 2), ("c", 20.0, 1))], ignore_index=True)
    tracks = tracks.sort_values(["frame", "track_id"], kind="stable", ignore_index=True)
    if shuffled:
        tracks = tracks.sample(frac=1.0, random_state=0).reset_index(drop=True)
    names = np.array(["c", "b", "a"], object)                     # keys by first appearance, not by name
    key = pd.Series(names).reset_index().set_index(0)["index"][tracks["track_id"]].to_numpy()
    keyed = TrackColumns.from_keyed("s", key, names, np.array(["car"] * 3, object),
                                    {c: tracks[c].to_numpy()
                                     for c in ("frame", "x", "y", "vx", "vy", "yaw", "length", "width")})
    expected = TrackColumns.from_table(tracks.sort_values(["track_id", "frame"], ignore_index=True))
    assert list(keyed.track_name) == ["a", "b", "c"]
    for f in ("frame", "xy", "track_code", "track_name"):
        np.testing.assert_array_equal(getattr(keyed, f), getattr(expected, f))
