import gzip
import re
from pathlib import Path

import numpy as np
import pytest

from dipa.data.datasets import load_instances
from dipa.data.interaction import load_interaction, map_for
from dipa.data.specs import parse_spec
from dipa.errors import UserInputError

V11 = ("track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n"
       "1,1,100,car,1.0,2.0,1.0,0.0,0.0,4.5,1.8\n"
       "1,2,200,car,1.1,2.0,1.0,0.0,0.0,4.5,1.8\n")
V10 = ("track_id,frame_id,timestamp_ms,x,y,vx,vy,psi_rad,length,width\n"
       "7,5,500,1.0,2.0,0.0,1.0,1.57,4.5,1.8\n")
CHALLENGE = ("case_id,track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width,extra\n"
             "1.0,1,1,100,car,0,0,1,0,0,4,2,zz\n"
             "2.0,1,1,100,car,5,5,1,0,0,4,2,zz\n")
PEDESTRIAN = ("track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy\n"
              "P1,1,100,pedestrian/bicycle,0,0,0.0,1.0\n"
              "P1,2,200,pedestrian/bicycle,0,0.1,0.0,0.0\n")


def write(tmp_path: Path, name: str, text: str, folder: str = "rec") -> Path:
    path = tmp_path / folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_v11_layout(tmp_path):
    t = load_interaction(write(tmp_path, "vehicle_tracks_000.csv", V11))
    assert list(t["frame"]) == [1, 2] and t["scene"].iloc[0].endswith("/rec/000")
    assert t["agent_type"].iloc[0] == "car" and t["length"].iloc[0] == 4.5


def test_v10_layout_defaults_to_car(tmp_path):
    t = load_interaction(write(tmp_path, "vehicle_tracks_000.csv", V10))
    assert t["agent_type"].iloc[0] == "car" and t["yaw"].iloc[0] == pytest.approx(1.57)


def test_challenge_layout_makes_one_scene_per_case_and_ignores_extra_columns(tmp_path):
    t = load_interaction(write(tmp_path, "vehicle_tracks_000.csv", CHALLENGE))
    # the release writes case ids as 1.0: a case's scene is named by its whole number
    assert sorted(s.split("/", 1)[1] for s in t["scene"]) == ["rec/000/case1", "rec/000/case2"]


def test_a_challenge_folder_reads_its_case_files_and_leaves_other_csv_files(tmp_path):
    write(tmp_path, "DR_X_train.csv", CHALLENGE, folder="train")
    write(tmp_path, "notes_train.csv", "a,b\n1,2\n", folder="train")     # no case_id: not a case file
    t = load_interaction(tmp_path / "train")
    assert sorted(set(t["scene"])) == [f"{tmp_path.name}/train/DR_X_train/case{k}" for k in (1, 2)]
    # the release keeps maps/<scenario>.osm beside train/ and val/
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "DR_X.osm").write_text("<osm/>")
    assert map_for(tmp_path / "train" / "DR_X_train.csv") == (tmp_path / "maps" / "DR_X.osm").resolve()


def test_pedestrians_get_heading_from_motion_held_when_standing(tmp_path):
    t = load_interaction(write(tmp_path, "pedestrian_tracks_000.csv", PEDESTRIAN))
    np.testing.assert_allclose(t["yaw"], [np.pi / 2, np.pi / 2])
    assert t["length"].isna().all() and set(t["agent_type"]) == {"pedestrian"}


def test_directory_is_searched_recursively_and_recordings_share_a_scene(tmp_path):
    write(tmp_path, "vehicle_tracks_000.csv", V11, folder="a/rec")
    write(tmp_path, "pedestrian_tracks_000.csv", PEDESTRIAN, folder="a/rec")
    t = load_interaction(tmp_path)
    assert set(t["scene"]) == {"a/rec/000"} and set(t["track_id"]) == {"1", "P1"}


@pytest.mark.parametrize("text, message", [
    pytest.param(V11.replace("psi_rad", "heading"), "missing column(s) psi_rad", id="misnamed-column"),
    pytest.param(V11.replace("1.1,2.0", "abc,2.0"), "line 3, column 'x' is 'abc'", id="non-numeric"),
    pytest.param(V11.replace("1.1,2.0", "nan,2.0"), "line 3, column 'x'", id="nan-value"),
    pytest.param(V11 + "1,3,300,car,1.2", "line 4, column 'y' is empty", id="truncated-last-line"),
    pytest.param(V11.replace("car", "tank"), "agent_type' is 'tank'", id="unknown-type"),
])
def test_bad_files_name_file_line_and_column(tmp_path, text, message):
    path = write(tmp_path, "vehicle_tracks_000.csv", text)
    with pytest.raises(UserInputError) as info:
        load_interaction(path)
    assert str(path) in str(info.value) and message in str(info.value)


def test_missing_path(tmp_path):
    with pytest.raises(UserInputError, match="no such file or directory"):
        load_interaction(tmp_path / "nope")


def test_loads_every_real_excerpt(interaction_dir):
    t = load_interaction(interaction_dir)
    per_scene = t.groupby("scene")["track_id"].nunique()
    assert per_scene["recorded_trackfiles/DR_DEU_Roundabout_OF/000"] == 99 + 8
    assert per_scene["recorded_trackfiles/Roundabout_v1_0_excerpt/000"] == 36
    walkers = t[t["track_id"].str.startswith("P")]
    assert set(walkers["agent_type"]) <= {"pedestrian", "bicycle"} and walkers["length"].isna().all()


def test_hidden_staging_folders_of_unfinished_runs_are_not_data(tmp_path):
    from dipa.data.interaction import find_track_files

    (tmp_path / "t" / ".seed_0000.partial-1").mkdir(parents=True)
    (tmp_path / "t" / ".seed_0000.partial-1" / "vehicle_tracks_000.csv").write_text(V11)
    (tmp_path / "t" / "seed_0001").mkdir()
    (tmp_path / "t" / "seed_0001" / "vehicle_tracks_000.csv").write_text(V11)
    assert [p.parent.name for p in find_track_files(tmp_path)] == ["seed_0001"]


@pytest.mark.parametrize("content, message", [
    pytest.param(gzip.compress(V11.encode()), "is gzip-compressed; decompress it first", id="gzip-named-csv"),
    pytest.param(bytes(range(256)) * 4, "holds binary or non-UTF-8 bytes", id="binary-named-csv"),
    pytest.param(b"", "file is empty", id="empty"),
])
def test_files_that_are_not_csv_text_are_one_clear_error(tmp_path, content, message):
    path = tmp_path / "rec" / "vehicle_tracks_000.csv"
    path.parent.mkdir()
    path.write_bytes(content)
    with pytest.raises(UserInputError, match=message):
        load_interaction(path)


def test_a_header_only_recording_is_one_clear_error(tmp_path):
    write(tmp_path, "vehicle_tracks_000.csv", V11.splitlines()[0] + "\n")
    with pytest.raises(UserInputError, match="the files hold no track rows"):
        load_instances(parse_spec(f"interaction:{tmp_path}"))


def _at_30_hz(rows: int) -> str:
    return V11.splitlines()[0] + "\n" + "".join(
        f"1,{f},{33 * f},car,{f * 0.033:.3f},2.0,1.0,0.0,0.0,4.5,1.8\n" for f in range(1, rows + 1))


def test_a_recording_at_another_frame_rate_is_refused_naming_the_line(tmp_path):
    with pytest.raises(UserInputError, match=r"line 3: timestamp_ms advances 33 ms per frame_id \(30.3 Hz\)"):
        load_interaction(write(tmp_path, "vehicle_tracks_000.csv", _at_30_hz(5)))


def test_a_recording_with_a_gap_in_frames_keeps_its_10_hz(tmp_path):
    text = V11 + "1,5,500,car,1.4,2.0,1.0,0.0,0.0,4.5,1.8\n"        # frames 2 -> 5, 300 ms later
    assert list(load_interaction(write(tmp_path, "vehicle_tracks_000.csv", text))["frame"]) == [1, 2, 5]


def test_fractional_frame_ids_are_refused(tmp_path):
    text = V11.replace("1,2,200,car", "1,2.5,250,car")
    with pytest.raises(UserInputError, match=r"line 3, column 'frame_id' is 2.5; it must be a whole number"):
        load_interaction(write(tmp_path, "vehicle_tracks_000.csv", text))


@pytest.mark.parametrize("row, message", [
    ("1,2,200,car,1.1,2.0,1.0,0.0,0.0,0.0,1.8", "length 0 is not in (0, 30] m"),
    ("1,2,200,car,1.1,2.0,1.0,0.0,0.0,4.5,1000000", "width 1e+06 is not in (0, 5] m"),
    ("1,2,200,car,1.1,2.0,1.0,0.0,0.0,-4.5,1.8", "length -4.5 is not in (0, 30] m"),
    ("1,2,200,car,1.1,2.0,1e300,0.0,0.0,4.5,1.8", "speed (vx, vy) 1e+300 is not at most 100 m/s"),
    ("1,2,200,car,1.1,2.0,90.0,0.0,0.0,4.5,1.8", "changes speed at 890 m/s^2 by frame 2"),
], ids=["zero-length", "huge-width", "negative-length", "huge-speed", "speed-jump"])
def test_a_physically_impossible_row_is_refused_naming_it(tmp_path, row, message):
    text = V11.splitlines()[0] + "\n" + V11.splitlines()[1] + "\n" + row + "\n"
    with pytest.raises(UserInputError, match=re.escape(message)):
        load_interaction(write(tmp_path, "vehicle_tracks_000.csv", text))


def test_a_symlinked_recording_folder_is_read_once_even_in_a_link_loop(tmp_path):
    real = write(tmp_path, "vehicle_tracks_000.csv", V11, folder="elsewhere/rec").parent
    data = tmp_path / "data"
    data.mkdir()
    (data / "rec").symlink_to(real, target_is_directory=True)
    (real / "loop").symlink_to(data, target_is_directory=True)          # data/rec/loop -> data
    t = load_interaction(data)
    assert len(t) == 2 and set(t["scene"]) == {"elsewhere/rec/000"}


def test_an_infinite_value_is_named_plainly(tmp_path):
    text = V11.replace("1,2,200,car,1.1,", "1,2,200,car,inf,")
    with pytest.raises(UserInputError, match=r"line 3, column 'x' is inf, not a finite number$"):
        load_interaction(write(tmp_path, "vehicle_tracks_000.csv", text))
