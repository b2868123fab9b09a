import gzip
from pathlib import Path

import numpy as np
import pytest

from dipa.data.datasets import load_instances
from dipa.data.interaction import load_interaction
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
    assert sorted(s.split("/", 1)[1] for s in t["scene"]) == ["rec/000/case1.0", "rec/000/case2.0"]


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
