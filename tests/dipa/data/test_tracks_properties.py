"""Property tests: whatever a track file holds, validation either accepts a table the
featuriser can use (finite instances) or stops with one UserInputError."""

import numpy as np
import pandas as pd
from hypothesis import given, settings
from hypothesis import strategies as st

from dipa.data.features import AGENT_TYPES
from dipa.data.instances import WindowConfig, make_instances
from dipa.data.tracks import validate_tracks
from dipa.errors import UserInputError

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
ROW = st.fixed_dictionaries({
    "scene": st.sampled_from(["a", "b"]), "track_id": st.sampled_from(["1", "2", "3"]),
    "frame": st.integers(0, 40), "x": ANY_FLOAT, "y": ANY_FLOAT, "vx": ANY_FLOAT, "vy": ANY_FLOAT,
    "yaw": ANY_FLOAT, "length": ANY_FLOAT, "width": ANY_FLOAT,
    "agent_type": st.sampled_from(list(AGENT_TYPES) + ["tram", ""]),
})


@settings(max_examples=150, deadline=None)
@given(rows=st.lists(ROW, min_size=1, max_size=60))
def test_validation_accepts_a_usable_table_or_raises_one_user_error(rows):
    table = pd.DataFrame(rows)
    try:
        out = validate_tracks(table)
    except UserInputError as exc:
        assert str(exc).startswith("track table:")
        return
    for col in ("x", "y", "vx", "vy", "yaw"):
        assert np.isfinite(out[col]).all()
    assert not out.duplicated(["scene", "track_id", "frame"]).any()


@settings(max_examples=60, deadline=None)
@given(start=st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)),
       steps=st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-10, 10),
                                st.floats(-10, 10), st.floats(-10, 10)), min_size=12, max_size=12),
       gap=st.integers(0, 11))
def test_instances_of_any_valid_track_are_finite_and_zero_where_masked(start, steps, gap):
    # anywhere in a city-sized map, moving up to 5 m a frame (the validator's speed bound), its
    # recorded speed changing by at most 20 sqrt(2) m/s a frame (within its acceleration bound)
    frames = [f for f in range(12) if f != gap or gap == 0]
    x, y = start[0] + np.cumsum([s[0] for s in steps]), start[1] + np.cumsum([s[1] for s in steps])
    table = pd.DataFrame([{"scene": "s", "track_id": "t", "frame": f, "x": px, "y": py, "vx": vx, "vy": vy,
                           "yaw": yaw, "length": 4.0, "width": 2.0, "agent_type": "car"}
                          for f, px, py, (_, _, vx, vy, yaw) in zip(frames, x, y, steps)])
    inst = make_instances(table, WindowConfig(history_frames=10, future_frames=1, stride=1))
    for name in ("history", "future", "attributes"):
        assert np.isfinite(getattr(inst, name)).all()
    assert (inst.history[~inst.history_mask] == 0).all()
    assert (inst.future[~inst.future_mask] == 0).all()
