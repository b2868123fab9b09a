from dataclasses import fields

import numpy as np
import pandas as pd
import pytest

from cosim.export import ExportIds, write_interaction_csvs
from cosim.recorder import TrackRecorder, sumo_to_centre
from dipa.data.track_columns import TrackColumns


@pytest.mark.parametrize("angle, centre, yaw", [
    pytest.param(0.0, (10.0, 18.0), np.pi / 2, id="north"),
    pytest.param(90.0, (8.0, 20.0), 0.0, id="east"),
    pytest.param(180.0, (10.0, 22.0), -np.pi / 2, id="south"),
    pytest.param(270.0, (12.0, 20.0), np.pi, id="west"),
])
def test_front_bumper_to_centre_and_yaw(angle, centre, yaw):
    # a 4 m vehicle with its front bumper at (10, 20)
    cx, cy, y = sumo_to_centre(np.array([10.0]), np.array([20.0]), np.array([angle]), np.array([4.0]))
    np.testing.assert_allclose([cx[0], cy[0]], centre, atol=1e-12)
    assert np.isclose(np.cos(y[0]), np.cos(yaw)) and np.isclose(np.sin(y[0]), np.sin(yaw))


def test_table_since_frame_and_rounding():
    rec = TrackRecorder("s")
    for f in (1, 2, 3):
        rec.add(f, ["a"], np.array([1.234567]), np.array([0.0]), np.array([0.0]), np.array([2.0]),
                np.array([0.0]), np.array([4.5]), np.array([1.8]), ["car"])
    t = rec.table(since_frame=2)
    assert list(t["frame"]) == [2, 3] and t["x"].iloc[0] == 1.235 and t["vx"].iloc[0] == 2.0


# five tracks that come and go, two of them first seen together (ties go by SUMO id), and a walker
SPANS = {"veh_b": (1, 30), "veh_a": (1, 12), "ped_1": (5, 40), "veh_c": (20, 60), "veh_d": (35, 41)}


def recorded(spill_every: int | None, after_frame=None) -> TrackRecorder:
    rec = TrackRecorder("s")
    rng = np.random.default_rng(0)
    for f in range(1, 61):
        ids = [t for t, (lo, hi) in SPANS.items() if lo <= f <= hi]
        n = len(ids)
        rec.add(f, ids, *(rng.normal(size=n) for _ in range(5)), np.full(n, 4.5), np.full(n, 1.8),
                ["pedestrian" if t.startswith("ped") else "car" for t in ids])
        if spill_every and f % spill_every == 0:
            rec.spill(f - 3)
        if after_frame is not None:
            after_frame(rec, f)
    return rec


def test_spilled_frames_read_back_exactly():
    kept, spilled = recorded(None), recorded(spill_every=10)
    assert spilled.frames_in_memory <= 10 and kept.frames_in_memory == 60
    pd.testing.assert_frame_equal(spilled.table(), kept.table())
    pd.testing.assert_frame_equal(spilled.table(since_frame=25), kept.table(since_frame=25))
    a, b = spilled.columns(since_frame=8), kept.columns(since_frame=8)
    for name in ("track_name", "frame", "xy", "vel", "yaw", "track_code"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_the_recorders_columns_are_those_of_its_table():
    rec = recorded(spill_every=10)
    fast, validated = rec.columns(since_frame=8), TrackColumns.from_table(rec.table(since_frame=8))
    for f in fields(TrackColumns):
        np.testing.assert_array_equal(getattr(fast, f.name), getattr(validated, f.name), err_msg=f.name)


def test_export_ids_follow_first_appearance_as_the_table_says():
    rec = recorded(spill_every=10)
    assert rec.export_ids() == ExportIds.of(rec.table())
    assert rec.export_ids().track_ids == {"veh_a": "1", "veh_b": "2", "ped_1": "P1", "veh_c": "3", "veh_d": "4"}


def test_chunks_hold_whole_tracks_in_id_order_and_write_the_same_csv(tmp_path):
    rec = recorded(spill_every=10)
    chunks = list(rec.track_chunks(max_rows=40))
    assert len(chunks) > 2
    assert [t for c in chunks for t in c["track_id"].unique()] == ["veh_a", "veh_b", "ped_1", "veh_c", "veh_d"]
    for c in chunks:
        for t, rows in c.groupby("track_id"):
            assert len(rows) == SPANS[t][1] - SPANS[t][0] + 1
    one, streamed = tmp_path / "one", tmp_path / "streamed"
    one.mkdir(), streamed.mkdir()
    counts = write_interaction_csvs(rec.table(), one, rec.export_ids())
    assert write_interaction_csvs(rec.track_chunks(max_rows=40), streamed, rec.export_ids()) == counts
    for name in ("vehicle_tracks_000.csv", "pedestrian_tracks_000.csv"):
        assert (streamed / name).read_bytes() == (one / name).read_bytes()


@pytest.mark.parametrize("send_every", [
    pytest.param(1, id="every-frame"),
    pytest.param(7, id="every-7-frames-across-track-starts"),
    pytest.param(60, id="all-at-once"),
])
def test_a_mirror_fed_the_recorded_frames_holds_the_same_recording(send_every):
    mirror, sent = TrackRecorder("s"), []

    def send(rec: TrackRecorder, frame: int) -> None:
        if frame % send_every == 0 or frame == 60:     # as the prediction worker is fed; then the sender spills
            batch = rec.recorded_since(sent[-1] if sent else None)
            mirror.extend(batch)
            sent.extend(batch.frames)
            rec.spill(frame + 1)

    source = recorded(None, after_frame=send)
    assert sent == list(range(1, 61)) and source.frames_in_memory == 0
    assert mirror.export_ids() == source.export_ids()
    pd.testing.assert_frame_equal(mirror.table(), source.table())
    a, b = mirror.columns(since_frame=8), source.columns(since_frame=8)
    for f in fields(TrackColumns):
        np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name), err_msg=f.name)


def test_recorded_frames_one_by_one_carry_the_tracks_each_names():
    one = list(recorded(None).recorded_since(30).one_by_one())
    assert [r.frames for r in one[:2]] == [[31], [32]]
    assert {r.frames[0]: [t[1] for t in r.new_tracks] for r in one if r.new_tracks} == {35: ["veh_d"]}
    assert recorded(None).recorded_since(60).frames == []


@pytest.mark.parametrize("damage", [
    pytest.param(lambda a, b: a.write_bytes(a.read_bytes()[:100]), id="truncated"),
    pytest.param(lambda a, b: (a.write_bytes(b.read_bytes())), id="replaced-by-another-part"),
])
def test_a_spilled_part_damaged_on_disk_is_one_error_never_wrong_tracks(damage):
    from sumo_scenarios.errors import ScenarioError

    rec = recorded(spill_every=10)
    first, second = (part.path for part in rec._parts[:2])
    damage(first, second)
    with pytest.raises(ScenarioError, match=r"recorded frames 1-\d+ were damaged or replaced"):
        rec.table()
    rec.close()
