"""Split rules: time blocks by default (no shared seconds), cross-validation folds of those
blocks, track hash and NGSIM id order on request."""

import numpy as np
import pandas as pd
import pytest

from dipa.data.datasets import load_instances
from dipa.data.specs import load_split_rows, parse_spec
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


@pytest.mark.parametrize("fold, frame, expected", [
    pytest.param(0, 1, "test", id="fold0-block-0"),
    pytest.param(0, 35, "val", id="fold0-block-3"),
    pytest.param(0, 55, "test", id="fold0-block-5"),
    pytest.param(0, 25, "train", id="fold0-block-2"),
    pytest.param(4, 45, "test", id="fold4-block-4"),
    pytest.param(4, 100, "test", id="fold4-last-frame-block-9"),
    pytest.param(4, 75, "val", id="fold4-block-7"),
])
def test_fold_blocks_by_hand(fold, frame, expected):
    # fold k: blocks k and k + 5 test, block k + 3 validation
    tracks = pd.DataFrame({"scene": "s", "frame": np.arange(1, 101)})
    assert split_by_time(tracks, fold).iloc[frame - 1] == expected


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


def test_fold_test_instances_cover_the_recording_once_and_share_no_second_with_their_training(interaction_dir):
    d = interaction_dir / "recorded_trackfiles" / "DR_DEU_Roundabout_OF"
    tests = []
    for k in (0, 3):
        frames = {s: _window_frames(load_instances(parse_spec(f"interaction:{d}?split={s}&hz=10&fold={k}"),
                                                   use_cache=False)) for s in ("train", "val", "test")}
        assert all(frames.values())
        assert not frames["train"] & frames["test"] and not frames["val"] & frames["test"]
        assert not frames["train"] & frames["val"]
        tests.append(frames["test"])
    assert not tests[0] & tests[1]


def test_track_split_on_request_keeps_tracks_apart_but_shares_seconds(interaction_dir):
    d = interaction_dir / "recorded_trackfiles" / "DR_DEU_Roundabout_OF"
    train = load_instances(parse_spec(f"interaction:{d}?split=train&by=track"), use_cache=False)
    val = load_instances(parse_spec(f"interaction:{d}?split=val&by=track"), use_cache=False)
    assert not set(train.track_ids[:, 0]) & set(val.track_ids[:, 0])
    assert _window_frames(train) & _window_frames(val)


@pytest.mark.parametrize("spec, shown", [
    pytest.param("interaction:x?split=val&by=track", "interaction:x?split=val&by=track", id="track"),
    pytest.param("sumo:x?split=test", "sumo:x?split=test", id="default-rule-not-spelled-out"),
    pytest.param("interaction:x?fold=2&split=test&hz=5", "interaction:x?split=test&hz=5&fold=2", id="fold"),
])
def test_spec_round_trips_its_split_rule(spec, shown):
    assert str(parse_spec(spec)) == shown


def test_unknown_split_rule_is_one_clear_error():
    with pytest.raises(UserInputError, match=r"by=time\|track\|id"):
        parse_spec("interaction:x?split=val&by=hash")


@pytest.mark.parametrize("spec, message", [
    pytest.param("interaction:x?split=test&fold=5", r"fold=K \(0 <= K < 5\)", id="fold-out-of-range"),
    pytest.param("interaction:x?fold=1", "fold=K picks the blocks of a split; add split=", id="fold-without-split"),
    pytest.param("interaction:x?split=val&by=track&fold=1", "folds cut time blocks; drop by=track", id="fold-of-hash"),
])
def test_bad_fold_is_one_clear_error(spec, message):
    with pytest.raises(UserInputError, match=message):
        parse_spec(spec)


def test_split_rows_of_several_specs_are_stacked(tmp_path):
    # one car over frames 1..100: the validation block is block 5, frames 51-60
    rows = [f"1,{f},{100 * f},car,{0.1 * f:.1f},0,1,0,0,4,2" for f in range(1, 101)]
    (tmp_path / "vehicle_tracks_000.csv").write_text(
        "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n" + "\n".join(rows) + "\n")
    stacked = load_split_rows([f"interaction:{tmp_path}?split=val", f"interaction:{tmp_path}"])
    assert len(stacked) == 10 + 100
    assert stacked["frame"].iloc[:10].tolist() == list(range(51, 61))


def test_split_rows_refuse_an_empty_split(tmp_path):
    (tmp_path / "vehicle_tracks_000.csv").write_text(
        "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n1,1,100,car,0,0,1,0,0,4,2\n")
    with pytest.raises(UserInputError, match="no track rows"):
        load_split_rows([f"interaction:{tmp_path}?split=val"])
