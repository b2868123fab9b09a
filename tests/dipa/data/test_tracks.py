import numpy as np
import pandas as pd
import pytest

from dipa.data.tracks import validate_tracks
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
