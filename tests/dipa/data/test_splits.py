"""Split rules: time blocks by default (no shared seconds), track hash and NGSIM id order on request."""

import numpy as np
import pandas as pd
import pytest

from dipa.data.datasets import load_instances
from dipa.data.specs import parse_spec
from dipa.data.splits import split_by_time
from dipa.errors import UserInputError


@pytest.mark.parametrize("frame, expected", [
    pytest.param(1, "train", id="first-frame-block-0"),
    pytest.param(25, "test", id="block-2"),
    pytest.param(55, "val", id="block-5"),
    pytest.param(85, "test", id="block-8"),
    pytest.param(100, "train", id="last-frame-block-9"),
])
def test_time_blocks_by_hand(frame, expected):
    # one scene of frames 1..100: ten blocks of ten frames, blocks 0-9 assigned as TIME_BLOCKS
    tracks = pd.DataFrame({"scene": "s", "frame": np.arange(1, 101)})
    assert split_by_time(tracks).iloc[frame - 1] == expected


def test_each_scene_is_cut_on_its_own_frame_range():
    tracks = pd.DataFrame({"scene": ["a"] * 10 + ["b"] * 10, "frame": list(range(10)) + list(range(500, 510))})
    split = split_by_time(tracks)
    assert list(split[:10]) == list(split[10:])


def _window_frames(instances) -> set[tuple[str, int]]:
    return {(s, f) for s, t0 in zip(instances.scene, instances.frame) for f in range(t0 - 9, t0 + 31)}


def test_time_split_instances_share_no_second_and_use_all_three_splits(interaction_dir):
    d = interaction_dir / "recorded_trackfiles" / "DR_DEU_Roundabout_OF"
    frames = {s: _window_frames(load_instances(parse_spec(f"interaction:{d}?split={s}&hz=10"), use_cache=False))
              for s in ("train", "val", "test")}
    assert all(frames.values())
    assert not frames["train"] & frames["val"] and not frames["train"] & frames["test"]
    assert not frames["val"] & frames["test"]


def test_track_split_on_request_keeps_tracks_apart_but_shares_seconds(interaction_dir):
    d = interaction_dir / "recorded_trackfiles" / "DR_DEU_Roundabout_OF"
    train = load_instances(parse_spec(f"interaction:{d}?split=train&by=track"), use_cache=False)
    val = load_instances(parse_spec(f"interaction:{d}?split=val&by=track"), use_cache=False)
    assert not set(train.track_ids[:, 0]) & set(val.track_ids[:, 0])
    assert _window_frames(train) & _window_frames(val)


@pytest.mark.parametrize("spec, shown", [
    pytest.param("interaction:x?split=val&by=track", "interaction:x?split=val&by=track", id="track"),
    pytest.param("sumo:x?split=test", "sumo:x?split=test", id="default-rule-not-spelled-out"),
])
def test_spec_round_trips_its_split_rule(spec, shown):
    assert str(parse_spec(spec)) == shown


def test_unknown_split_rule_is_one_clear_error():
    with pytest.raises(UserInputError, match=r"by=time\|track\|id"):
        parse_spec("interaction:x?split=val&by=hash")
