"""Track columns' lookups: realised futures by (scene, track, frame), as the featuriser reads them."""

import numpy as np
import pandas as pd

from dipa.data.track_columns import TrackColumns, realised_after
from tests.conftest import straight_track


def test_realised_after_reads_the_keys_own_scene_and_masks_unrecorded_steps():
    # track "1" in two scenes: x = 10 * (f - 1) in scene a, 100 + 10 * (f - 1) in scene b (v = 100 m/s)
    table = pd.concat([straight_track("1", 0.0, 0.0, 100.0, 0.0, range(1, 4), scene="a"),
                       straight_track("1", 100.0, 0.0, 100.0, 0.0, range(1, 6), scene="b")])
    xy, yaw, mask = realised_after(TrackColumns.from_table(table), np.array(["a", "b"]), np.array(["1", "1"]),
                                   np.array([1, 2]), 3)
    # scene a after frame 1: frames 2, 3 recorded (x 10, 20), frame 4 not
    np.testing.assert_allclose(xy[0, :2], [[10.0, 0.0], [20.0, 0.0]])
    assert np.isnan(xy[0, 2]).all() and np.isnan(yaw[0, 2])
    # scene b after frame 2: frames 3, 4, 5 (x 120, 130, 140), heading east
    np.testing.assert_allclose(xy[1, :, 0], [120.0, 130.0, 140.0])
    np.testing.assert_allclose(yaw[1], 0.0)
    assert mask.tolist() == [[True, True, False], [True, True, True]]


def test_realised_after_takes_one_scene_and_frame_for_every_key_and_masks_unknown_tracks():
    table = straight_track("1", 0.0, 0.0, 10.0, 0.0, range(1, 4))
    xy, _, mask = realised_after(TrackColumns.from_table(table), "s", np.array(["1", "nobody"]), 1, 2)
    np.testing.assert_allclose(xy[0], [[1.0, 0.0], [2.0, 0.0]])
    assert mask.tolist() == [[True, True], [False, False]]
