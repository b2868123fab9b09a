"""Online co-simulation: the bridge is the featuriser, so offline evaluation of the exported
tracks at the same instance times reproduces the online scores."""

import dataclasses
import json
import sys

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from cosim.online_run import PredictorFailed, RunInterrupted, run_online
from cosim.simulation import SumoSimulation
from dipa.data.batch import collate
from dipa.data.instances import WindowConfig, make_instances
from dipa.data.specs import load_spec, parse_spec
from dipa.data.tracks import FRAMES_PER_MINUTE
from dipa.eval.evaluation import predict_targets
from dipa.eval.summary import summarise
from dipa.io.prediction_file import read_prediction_metadata, read_predictions
from dipa.predictors.constant_velocity import ConstantVelocity

pytestmark = pytest.mark.integration

CFG = WindowConfig()


def test_outputs_are_written(online_run):
    out, _result, _ = online_run
    metrics = json.loads((out / "online_metrics.json").read_text())
    for name in ("cv", "dipa", "dipa_map", "mfp_map"):
        m = metrics["predictors"][name]
        for key in ("n_instances", "K", "minADE", "minFDE", "MR", "brier_minFDE", "predRMS", "NLL", "NLL_raw",
                    "n_censored", "by_agent_type", "by_scenario", "timeline"):
            assert key in m
        assert m["n_instances"] > 100 and m["timeline"]
    assert metrics["predictors"]["cv"]["n_instances"] == metrics["predictors"]["dipa"]["n_instances"]
    table = pq.read_table(out / "predictions.parquet").to_pandas()
    assert set(table["predictor"]) == {"cv", "dipa", "dipa_map", "mfp_map"}
    assert len(np.asarray(table[table["predictor"] == "dipa"]["weights"].iloc[0])) == 6
    assert (out / "tracks/roundabout_1lane/seed_0002/vehicle_tracks_000.csv").is_file()
    assert (out / "map.osm").is_file() and (out / "network.net.xml").is_file()
    assert (out / "tracks/roundabout_1lane/seed_0002/map.osm").is_file()


def test_predictions_carry_metadata_and_the_exported_ids(online_run):
    out, _, _ = online_run
    meta = read_prediction_metadata(out / "predictions.parquet")
    assert meta["schema_version"] == 1 and meta["scenario"] == "roundabout_1lane" and meta["seed"] == 2
    assert meta["units"]["means"] == "m" and meta["frame_dt_s"] == 0.1 and meta["future_frames"] == 30
    assert set(meta["predictors"]) == {"cv", "dipa", "dipa_map", "mfp_map"}
    table = pq.read_table(out / "predictions.parquet").to_pandas()
    shard = out / "tracks/roundabout_1lane/seed_0002"
    tracks = pd.concat([pd.read_csv(f) for f in shard.glob("*_tracks_000.csv")])   # bicycles: pedestrian file
    exported = set(zip(tracks["track_id"].astype(str), tracks["sumo_id"]))
    assert set(zip(table["track_id"], table["sumo_id"])) <= exported
    assert table["frame"].min() >= 1 and set(table["frame"]) <= set(tracks["frame_id"])


def test_censored_predictions_are_counted_and_keep_their_prefix(online_run):
    _, result, _ = online_run
    m = result.metrics["predictors"]["cv"]
    assert 0 < m["n_censored"] < m["n_instances"]         # vehicles leave the 200 m arms


def exported_map(out):
    """The lane pieces of the online run's exported `map.osm`, by scene, as offline
    featurising reads them."""
    from dipa.data.lane_context import LanePieces

    tracks, _ = load_spec(parse_spec(f"sumo:{out / 'tracks'}"))
    return {tracks["scene"].iloc[0]: LanePieces.of_lanelet2(out / "tracks/roundabout_1lane/seed_0002/map.osm")}


# the map-aware model reads the network's lanes online and the exported map's offline: the
# same lanes to within their export's rounding (a centimetre), so its scores agree closely
# but not to the last digit, as the map-free predictors' do
TOLERANCE = {"cv": 1e-6, "dipa": 1e-6, "dipa_map": 2e-3, "mfp_map": 2e-3}


def test_offline_evaluation_of_exported_tracks_matches_online_scores(online_run):
    out, result, predictors = online_run
    tracks, _ = load_spec(parse_spec(f"sumo:{out / 'tracks'}"))
    table = pq.read_table(out / "predictions.parquet").to_pandas()
    for name, predictor in predictors.items():
        times = table[table["predictor"] == name]
        anchors = pd.DataFrame({"scene": tracks["scene"].iloc[0], "track_id": times["track_id"],
                                "frame": times["frame"]})
        instances = make_instances(tracks, CFG, anchors=anchors, maps=exported_map(out))
        assert instances.has_lanes.all()
        offline = summarise(predict_targets(predictor, instances)).to_json()
        online = result.metrics["predictors"][name]
        assert offline["n_instances"] == online["n_instances"]
        rel = TOLERANCE[name]
        for key in ("minADE", "minFDE", "MR", "brier_minFDE"):
            assert offline[key] == pytest.approx(online[key], rel=rel, abs=1e-9), (name, key)
        for key in ("predRMS", "NLL", "NLL_raw"):
            for s in offline[key]:
                assert offline[key][s] == pytest.approx(online[key][s], rel=rel, abs=1e-9), (name, key, s)


def test_online_lane_context_is_the_exported_maps(online_run):
    """online = offline for map features: each target's lane pieces, read from the network
    online and from the exported map.osm offline, in the target's frame."""
    from cosim.bridge import scene_at
    from cosim.network_lanes import network_lane_pieces
    from dipa.data.batch import lane_tensors
    from dipa.data.track_columns import Anchors, TrackColumns

    out, _, _ = online_run
    tracks, _ = load_spec(parse_spec(f"sumo:{out / 'tracks'}"))
    frame = int(np.median(tracks["frame"]))
    cols = TrackColumns.from_table(tracks[tracks["frame"] <= frame])        # as recorded up to then
    online = scene_at(cols, frame, CFG, network_lane_pieces(out / "network.net.xml")).target_instances()
    offline = make_instances(tracks, CFG, anchors=Anchors(online.scene, online.track_ids[:, 0], online.frame),
                             require_future=False, maps=exported_map(out))
    assert len(online) > 10
    (p_on, w_on, m_on), (p_off, w_off, m_off) = lane_tensors(online, 1), lane_tensors(offline, 1)
    np.testing.assert_array_equal(m_on.numpy(), m_off.numpy())
    # pieces are ranked by distance: compare them as sets, in a fixed order of their points
    def ordered(points):
        key = points[..., 0, 0] * 1e3 + points[..., 0, 1]
        return np.take_along_axis(points.numpy(), np.argsort(key.numpy(), -1)[..., None, None], -3)
    same = np.abs(ordered(p_on) - ordered(p_off)).max((-1, -2)) < 0.1           # [N, 1, L], m
    assert same[m_on.numpy()].mean() > 0.97
    np.testing.assert_allclose(np.sort(w_on.numpy(), -1), np.sort(w_off.numpy(), -1), atol=0.01)


def test_off_road_rates_online_match_those_offline_on_the_exported_map(online_run):
    """Online the road is the network's lanes, offline the `map.osm` the run exported: the
    same instances leave it at the same rates (to the odd point on a lane's edge)."""
    from dipa.data.lanelet2_maps import read_lanelet2_map
    from dipa.data.lanes import DrivableArea
    from dipa.eval.evaluation import instance_offroad

    out, result, predictors = online_run
    tracks, _ = load_spec(parse_spec(f"sumo:{out / 'tracks'}"))
    table = pq.read_table(out / "predictions.parquet").to_pandas()
    area = DrivableArea.of_lanelet2(read_lanelet2_map(out / "tracks/roundabout_1lane/seed_0002/map.osm"))
    for name, predictor in predictors.items():
        times = table[table["predictor"] == name]
        anchors = pd.DataFrame({"scene": tracks["scene"].iloc[0], "track_id": times["track_id"],
                                "frame": times["frame"]})
        instances = make_instances(tracks, CFG, anchors=anchors, maps=exported_map(out))
        mass, realised = instance_offroad(predict_targets(predictor, instances), instances.origin, instances.yaw,
                                          instances.scene, {tracks["scene"].iloc[0]: area.contains})
        online = result.metrics["predictors"][name]
        assert len(mass) == online["n_instances"]
        assert mass.mean() == pytest.approx(online["offroad_rate"], abs=0.005), name
        assert realised.mean() == pytest.approx(online["offroad_rate_realised"], abs=0.005), name


def test_world_frame_predictions_match_offline_predictions(online_run):
    out, _, predictors = online_run
    tracks, _ = load_spec(parse_spec(f"sumo:{out / 'tracks'}"))
    table = pq.read_table(out / "predictions.parquet").to_pandas()
    dipa = table[table["predictor"] == "dipa"].iloc[:50]
    anchors = pd.DataFrame({"scene": tracks["scene"].iloc[0], "track_id": dipa["track_id"], "frame": dipa["frame"]})
    inst = make_instances(tracks, CFG, anchors=anchors)
    batch = collate(inst)
    world = predictors["dipa"].predict(batch).target().to_world(batch.origin, batch.yaw)
    online_means = np.stack([np.stack([np.stack(m) for m in row]) for row in dipa["means"]])
    np.testing.assert_allclose(world.means[:, 0].numpy(), online_means, atol=1e-3)


# one torch thread, as simulate runs it and as a worker needs it
IN_PROCESS_AND_WORKER = pytest.mark.parametrize("worker", [
    pytest.param(False, id="in-process"),
    pytest.param(True, id="in-a-worker", marks=pytest.mark.skipif(
        sys.platform != "linux", reason="prediction workers are forked on Linux only"))])


@IN_PROCESS_AND_WORKER
@pytest.mark.usefixtures("one_torch_thread")
def test_a_failing_predictor_names_step_and_vehicle_and_keeps_outputs(tmp_path, worker):
    class Exploding(ConstantVelocity):
        def predict_scene(self, scene):
            if (scene.target_batch().history[:, 0, -1, 6] > 8.0).any():   # a fast vehicle
                raise ValueError("boom")
            return super().predict_scene(scene)

    with SumoSimulation("roundabout_1lane", minutes=0.5, warmup_s=40.0) as sim:
        with pytest.raises(PredictorFailed, match=r"predictor 'x' failed at step \d+ .* vehicle '.+': ValueError"):
            run_online(sim, {"x": Exploding(30)}, CFG, seed=0, out_dir=tmp_path, progress=False, worker=worker)
    metrics = json.loads((tmp_path / "online_metrics.json").read_text())
    assert metrics["run"]["stopped_early"].startswith("predictor 'x' failed")


@pytest.mark.usefixtures("one_torch_thread")
def test_a_predictor_returning_nan_stops_the_run_naming_it_and_the_vehicle(tmp_path):
    class Diverged(ConstantVelocity):
        def predict_scene(self, scene):
            pred = super().predict_scene(scene)
            means = pred.means.clone()
            means[-1] = float("nan")                  # the last target of every tick
            return dataclasses.replace(pred, means=means)

    with SumoSimulation("roundabout_1lane", minutes=0.5, warmup_s=40.0) as sim:
        with pytest.raises(PredictorFailed, match=r"at step \d+ .*predictor 'x' returned NaN or infinite values "
                                                  r"for 1 of \d+ targets \(first: vehicle '.+'\)"):
            run_online(sim, {"x": Diverged(30)}, CFG, seed=0, out_dir=tmp_path, progress=False, worker=False)


@IN_PROCESS_AND_WORKER
@pytest.mark.usefixtures("one_torch_thread")
def test_ctrl_c_writes_what_was_scored_marked_as_stopped_early(tmp_path, worker):
    class InterruptedAtTick11(ConstantVelocity):   # Ctrl-C arrives during the eleventh prediction
        def predict_scene(self, scene):
            if self.calls == 10:
                raise KeyboardInterrupt
            self.calls += 1
            return super().predict_scene(scene)

    cv = InterruptedAtTick11(30)
    cv.calls = 0
    with SumoSimulation("roundabout_1lane", minutes=0.5, warmup_s=40.0) as sim:
        with pytest.raises(RunInterrupted, match=r"interrupted \(Ctrl-C\) at step \d+"):
            run_online(sim, {"cv": cv}, CFG, seed=0, out_dir=tmp_path, progress=False, worker=worker)
    metrics = json.loads((tmp_path / "online_metrics.json").read_text())
    assert metrics["run"]["stopped_early"].startswith("interrupted (Ctrl-C)")
    scored = metrics["predictors"]["cv"]["n_instances"]
    assert scored > 0 and len(read_predictions(tmp_path / "predictions.parquet", "cv").frame) >= scored


def test_a_long_run_holds_only_recent_frames_and_writes_every_recorded_row(tmp_path):
    with SumoSimulation("roundabout_1lane", minutes=2.5, warmup_s=40.0) as sim:
        result = run_online(sim, {"cv": ConstantVelocity(30)}, CFG, seed=1, out_dir=tmp_path, progress=False)
        # spilled each simulated minute, keeping what the pending predictions still need
        assert sim.recorder.frames_in_memory <= FRAMES_PER_MINUTE + CFG.future_frames + CFG.history_frames
        recorded = len(sim.tracks())
    shard = tmp_path / "tracks/roundabout_1lane/seed_0001"
    assert sum(len(pd.read_csv(f)) for f in shard.glob("*_tracks_000.csv")) == recorded
    written = read_predictions(tmp_path / "predictions.parquet", "cv")
    assert len(written.frame) >= result.metrics["predictors"]["cv"]["n_instances"] > 1000
    assert (np.diff(written.frame) >= 0).all()          # flushed in time order
    # one prediction time a second while a whole horizon still fits; the run's own timing
    # splits into parts no larger than the whole
    assert result.prediction_ticks == len(np.unique(written.frame))
    assert 0 < result.bridge_seconds + result.scoring_seconds + result.predict_seconds["cv"] < result.wall_seconds
