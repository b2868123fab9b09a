import numpy as np
import pandas as pd
import pytest

from dipa.data.tracks import by_key, realised_after, validate_tracks
from dipa.errors import UserInputError
from tests.conftest import straight_track


def good() -> pd.DataFrame:
    return straight_track("1", 0.0, 0.0, 1.0, 0.0, range(5))


def test_valid_table_passes_with_canonical_dtypes():
    out = validate_tracks(good())
    assert out["frame"].dtype == np.int64
    assert out["track_id"].iloc[0] == "1"


@pytest.mark.parametrize("mutate, message", [
    pytest.param(lambda t: t.drop(columns=["yaw"]), "missing column(s) yaw", id="missing-column"),
    pytest.param(lambda t: t.assign(x=[0.0, np.nan, 0, 0, 0]), "'x' has NaN", id="nan-position"),
    pytest.param(lambda t: pd.concat([t, t.iloc[[2]]]), "duplicate row", id="duplicate-frame"),
    pytest.param(lambda t: t.iloc[[0, 2, 1, 3, 4]], "frames not sorted", id="unsorted-frames"),
    pytest.param(lambda t: t.assign(agent_type="spaceship"), "unknown agent_type", id="unknown-type"),
    pytest.param(lambda t: t.assign(x=[0.0, 0.1, 1e12, 0.3, 0.4]), r"track '1' in scene 's' moves 1e\+12 m from "
                 r"frame 1 to 2 (1e\+13 m/s, above 100 m/s; row 2)", id="corrupt-position-jump"),
])
def test_validator_rejects_with_clear_message(mutate, message):
    with pytest.raises(UserInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        validate_tracks(mutate(good()))


def test_realised_after_reads_the_keys_own_scene_and_masks_unrecorded_steps():
    # track "1" in two scenes: x = 10 * (f - 1) in scene a, 100 + 10 * (f - 1) in scene b (v = 100 m/s)
    table = pd.concat([straight_track("1", 0.0, 0.0, 100.0, 0.0, range(1, 4), scene="a"),
                       straight_track("1", 100.0, 0.0, 100.0, 0.0, range(1, 6), scene="b")])
    values, mask = realised_after(by_key(table), np.array(["a", "b"]), np.array(["1", "1"]), np.array([1, 2]), 3)
    # scene a after frame 1: frames 2, 3 recorded (x 10, 20), frame 4 not
    np.testing.assert_allclose(values[0, :2], [[10.0, 0.0], [20.0, 0.0]])
    assert np.isnan(values[0, 2]).all()
    # scene b after frame 2: frames 3, 4, 5 (x 120, 130, 140)
    np.testing.assert_allclose(values[1, :, 0], [120.0, 130.0, 140.0])
    assert mask.tolist() == [[True, True, False], [True, True, True]]


def test_realised_after_takes_one_scene_and_frame_for_every_key_and_any_columns():
    table = straight_track("1", 0.0, 0.0, 10.0, 0.0, range(1, 4))
    values, mask = realised_after(by_key(table), "s", np.array(["1"]), 1, 2, ("x", "yaw"))
    np.testing.assert_allclose(values[0], [[1.0, 0.0], [2.0, 0.0]])
    assert mask.all()
