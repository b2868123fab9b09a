"""Exports read by the field's own tools: INTERACTION recordings (the devkit's rules),
the prediction-challenge layout (trajdata's rules) and the lanelet2 map."""

import csv
import re

import numpy as np
import pandas as pd
import pytest

from cosim.export import CASE_FRAMES, ExportIds
from cosim.generation import ShardTask, challenge_scene_name, generate_shard
from dipa.data.lanelet2_maps import read_lanelet2_map

pytestmark = pytest.mark.integration

VEHICLE_HEADER = ["track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy", "psi_rad",
                  "length", "width"]
VOCABULARY = {"car", "pedestrian/bicycle"}
THREE_DECIMALS = re.compile(r"^-?\d+(\.\d{1,3})?$")


def read_tracks_as_the_devkit_does(path, pedestrians=False) -> dict:
    """The INTERACTION devkit's documented rules: the standard columns at fixed positions in
    the header, ids parsed with int() (pedestrians 'P' + int), each track's rows contiguous
    and in time order, timestamp_ms = 100 * frame_id, INTERACTION's agent-type vocabulary."""
    header_len = 8 if pedestrians else 11
    tracks = {}
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:header_len] == VEHICLE_HEADER[:header_len]
    last_id = None
    for row in rows[1:]:
        track_id = int(row[0][1:]) if pedestrians else int(row[0])
        assert not pedestrians or row[0].startswith("P")
        if track_id != last_id:
            assert track_id not in tracks, f"track {track_id} not contiguous"
            tracks[track_id] = []
            last_id = track_id
        frame, stamp = int(row[1]), int(row[2])
        assert stamp == 100 * frame and row[3] in VOCABULARY
        assert not tracks[track_id] or frame > tracks[track_id][-1][0]
        for value in row[4:header_len]:
            assert THREE_DECIMALS.match(value) and value not in ("-0", "-0.0"), value
        tracks[track_id].append((frame, float(row[4]), float(row[5])))
    return tracks


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    root = tmp_path_factory.mktemp("exports")
    out = {}
    for layout in ("recording", "challenge"):
        task = ShardTask("junction_signalised", 3, 1.0, str(root / layout), warmup_s=30.0, layout=layout)
        generate_shard(task)
        out[layout] = task
    return out


def test_recording_reads_with_the_devkits_rules(shards):
    folder = shards["recording"].folder
    vehicles = read_tracks_as_the_devkit_does(folder / "vehicle_tracks_000.csv")
    walkers = read_tracks_as_the_devkit_does(folder / "pedestrian_tracks_000.csv", pedestrians=True)
    assert sorted(vehicles) == list(range(1, len(vehicles) + 1))
    assert sorted(walkers) == list(range(1, len(walkers) + 1))
    assert min(f for t in [*vehicles.values(), *walkers.values()] for f, _, _ in t) == 1


def test_finer_type_and_sumo_id_ride_along(shards):
    vehicles = pd.read_csv(shards["recording"].folder / "vehicle_tracks_000.csv")
    walkers = pd.read_csv(shards["recording"].folder / "pedestrian_tracks_000.csv")
    assert set(vehicles["agent_type"]) == {"car"} and {"car", "bus"} <= set(vehicles["agent_subtype"])
    assert set(walkers["agent_subtype"]) <= {"pedestrian", "bicycle"}
    # one SUMO id per exported id and back
    pairs = pd.concat([vehicles, walkers])[["track_id", "sumo_id"]].astype(str).drop_duplicates()
    assert pairs["track_id"].is_unique and pairs["sumo_id"].is_unique


def test_export_ids_number_by_first_appearance():
    tracks = pd.DataFrame({"track_id": ["b", "a", "p", "a", "c"], "frame": [601, 602, 601, 601, 603],
                           "agent_type": ["car", "bus", "pedestrian", "bus", "bicycle"]})
    ids = ExportIds.of(tracks)
    assert ids.track_ids == {"a": "1", "b": "2", "p": "P1", "c": "P2"}
    assert ids.frame_id(np.array([601, 603])).tolist() == [1, 3]


def test_a_branch_keeps_the_runs_ids_and_numbers_its_new_tracks_after_them():
    run = ExportIds(601, {"a": "1", "b": "2", "p": "P1"})
    branch = pd.DataFrame({"track_id": ["b", "a#1", "q", "z"], "frame": [700, 702, 701, 701],
                           "agent_type": ["car", "car", "pedestrian", "truck"]})
    ids = run.with_tracks_of(branch)
    assert ids.track_ids == {"a": "1", "b": "2", "p": "P1", "z": "3", "a#1": "4", "q": "P2"}
    assert ids.first_frame == 601 and run.with_tracks_of(branch.iloc[:1]) is run


def test_challenge_layout_reads_with_trajdatas_rules(shards):
    task = shards["challenge"]
    scene = challenge_scene_name(task)
    for split in ("train", "val"):
        path = task.folder / split / f"{scene}_{split}.csv"
        table = pd.read_csv(path, index_col=False, dtype={"case_id": int})
        assert list(table.columns[:12]) == ["case_id", *VEHICLE_HEADER]
        last_line = path.read_text().strip().splitlines()[-1]
        assert int(float(last_line.split(",")[0])) == table["case_id"].max()   # how trajdata counts cases
        assert sorted(table["case_id"].unique()) == list(range(1, table["case_id"].max() + 1))
        assert table["frame_id"].between(1, CASE_FRAMES).all() and set(table["agent_type"]) <= VOCABULARY
        assert (table["timestamp_ms"] == 100 * table["frame_id"]).all()
        assert not table.duplicated(["case_id", "track_id", "frame_id"]).any()


def test_challenge_cases_never_mix_train_and_val_seconds(shards):
    task = shards["challenge"]
    scene = challenge_scene_name(task)
    seen = {}
    for split in ("train", "val"):
        table = pd.read_csv(task.folder / split / f"{scene}_{split}.csv")
        moving = table[np.hypot(table["vx"], table["vy"]) > 0.5]   # a moving agent is never twice at one point
        seen[split] = set(zip(moving["sumo_id"], moving["x"], moving["y"]))
    assert seen["train"] and seen["val"] and not seen["train"] & seen["val"]


@pytest.mark.parametrize("layout", ["recording", "challenge"])
def test_every_shard_carries_a_map_that_lanelet2_loads(shards, layout):
    lanelet2 = pytest.importorskip("lanelet2")
    from lanelet2.io import Origin
    from lanelet2.projection import UtmProjector

    path = shards[layout].folder / "map.osm"
    lanelet_map, errors = lanelet2.io.loadRobust(str(path), UtmProjector(Origin(0, 0)))
    assert not errors and len(lanelet_map.laneletLayer) == len(read_lanelet2_map(path).lanelets) >= 20
    # lanelet2's projection and ours give the same metres
    lanelet = next(iter(lanelet_map.laneletLayer))
    ours = read_lanelet2_map(path).ways[str(lanelet.leftBound.id)][0]
    assert (lanelet.leftBound[0].x, lanelet.leftBound[0].y) == pytest.approx(tuple(ours), abs=1e-6)


def test_exported_vehicles_drive_inside_the_map(shards):
    folder = shards["recording"].folder
    vehicles = pd.read_csv(folder / "vehicle_tracks_000.csv")
    assert read_lanelet2_map(folder / "map.osm").share_inside(vehicles[["x", "y"]].to_numpy()) >= 0.85


def test_a_challenge_folder_reads_as_data_with_its_cases_and_its_map(shards):
    from dipa.data.datasets import load_instances
    from dipa.data.specs import parse_spec

    task = shards["challenge"]
    table = pd.read_csv(task.folder / "train" / f"{challenge_scene_name(task)}_train.csv")
    # a case is 40 frames, the default window (1 s observed, 3 s predicted) exactly: one
    # instance per agent seen in all 40 frames of its case, predicted from frame 10
    whole = table.groupby(["case_id", "track_id"])["frame_id"].nunique() == CASE_FRAMES
    instances = load_instances(parse_spec(f"interaction:{task.folder}/train"))
    assert len(instances) == whole.sum()
    assert sorted({s.rpartition("/case")[2] for s in instances.scene}, key=int) == \
        [str(c) for c in sorted(whole[whole].index.get_level_values("case_id").unique())]
    assert (instances.frame == 10).all()
    assert (instances.lanes[:, 0] >= 0).any(), "the shard's map.osm gives the cases lane context"
