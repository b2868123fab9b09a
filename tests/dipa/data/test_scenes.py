import numpy as np
import pandas as pd
import pytest

from dipa.data.batch import collate
from dipa.data.instances import WindowConfig, make_instances
from dipa.data.scenes import make_scene
from dipa.data.track_columns import Anchors, TrackColumns
from tests.conftest import straight_track

CFG = WindowConfig(history_frames=10, future_frames=30, max_neighbours=2, neighbour_radius_m=50.0)


def crossing_scene() -> pd.DataFrame:
    """At frame 9: ego at (0, 0) heading east, a car 3 m north heading north, a pedestrian 5 m
    south, a late car (seen from frame 6) 8 m east and a far car 80 m west."""
    return pd.concat([
        straight_track("ego", -0.9, 0.0, 1.0, 0.0, range(10)),
        straight_track("north3", 0.0, 2.1, 0.0, 1.0, range(10)),
        straight_track("ped5", 0.0, -5.0, 0.0, 0.0, range(10), agent_type="pedestrian"),
        straight_track("late8", 8.0, 0.0, 0.0, 0.0, range(6, 10)),
        straight_track("far80", -80.0, 0.0, 0.0, 0.0, range(10)),
    ], ignore_index=True)


def test_each_agent_is_featurised_once_in_its_own_frame():
    cols = TrackColumns.from_table(crossing_scene())
    scene = make_scene(cols, CFG, 9, np.ones(5, bool))
    ids = list(scene.agents.track_ids[:, 0])
    assert sorted(ids) == ["ego", "far80", "late8", "north3", "ped5"]
    north = ids.index("north3")
    # its own frame: it stands at the origin heading along +x, and moved 0.9 m along it
    np.testing.assert_allclose(scene.agents.history[north, 0, -1, :4], [0, 0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(scene.agents.history[north, 0, 0, :2], [-0.9, 0], atol=1e-6)
    np.testing.assert_allclose(scene.agents.origin[north], [0.0, 3.0], atol=1e-9)
    assert scene.agents.yaw[north] == pytest.approx(np.pi / 2)
    late = ids.index("late8")
    assert list(scene.agents.history_mask[late, 0]) == [False] * 6 + [True] * 4


@pytest.mark.parametrize("target, expected", [
    pytest.param("ego", ["ego", "north3", "ped5"], id="two-nearest-of-three-within-radius"),
    pytest.param("far80", ["far80"], id="nobody-within-radius"),
    pytest.param("late8", ["late8", "ego", "north3"], id="partial-history-target"),
])
def test_members_are_make_instances_neighbours(target, expected):
    tracks = crossing_scene()
    cols = TrackColumns.from_table(tracks)
    agents_at_9 = cols.track_name[cols.track_code[cols.frame == 9]]
    scene = make_scene(cols, CFG, 9, agents_at_9 == target)
    members = scene.agents.track_ids[scene.members[0][scene.members[0] >= 0], 0]
    assert list(members) == expected
    inst = make_instances(tracks, CFG, anchors=pd.DataFrame({"scene": ["s"], "track_id": [target], "frame": [9]}),
                          require_future=False)
    assert list(inst.track_ids[0][inst.agent_mask[0]]) == expected


def test_scene_features_equal_the_instance_features_of_each_target_alone():
    tracks = crossing_scene()
    cols = TrackColumns.from_table(tracks)
    scene = make_scene(cols, CFG, 9, np.ones(5, bool))
    targets = scene.target_instances()
    alone = make_instances(tracks, WindowConfig(max_neighbours=0),
                           anchors=Anchors(targets.scene, targets.track_ids[:, 0], targets.frame), require_future=False)
    np.testing.assert_array_equal(targets.history, alone.history)
    np.testing.assert_array_equal(targets.attributes, alone.attributes)
    np.testing.assert_array_equal(targets.origin, alone.origin)


def turning_scene() -> pd.DataFrame:
    """Frames 0-39: ego heading east, a car heading north-west, a pedestrian walking south."""
    return pd.concat([
        straight_track("ego", -0.9, 0.0, 1.0, 0.0, range(40)),
        straight_track("nw", 3.0, 2.1, -2.0, 2.0, range(40)),
        straight_track("ped", 1.0, -5.0, 0.0, -1.0, range(40), agent_type="pedestrian"),
    ], ignore_index=True)


def test_a_scene_as_instances_equals_the_instances_make_instances_cuts():
    tracks = turning_scene()
    cols = TrackColumns.from_table(tracks)
    scene = make_scene(cols, CFG, 9, np.ones(3, bool)).tensors()
    got = scene.instance_batch()
    ids = list(make_scene(cols, CFG, 9, np.ones(3, bool)).target_instances().track_ids[:, 0])
    want = collate(make_instances(tracks, CFG, anchors=pd.DataFrame({"scene": "s", "track_id": ids, "frame": 9})))
    for name in ("history", "history_mask", "attributes", "agent_mask", "future", "future_mask", "target_end",
                 "origin", "yaw"):
        np.testing.assert_allclose(getattr(got, name).double(), getattr(want, name).double(), atol=1e-5,
                                   err_msg=name)
