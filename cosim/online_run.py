"""A co-simulation run: step SUMO, predict every `predict_every_s` through the bridge, score
online, and write online_metrics.json, predictions.parquet and the realised tracks."""

from __future__ import annotations

import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cosim.export import write_interaction_csvs
from cosim.garbage_collection import startup_objects_frozen
from cosim.generation import MAP_FILE, NETWORK_FILE
from cosim.interrupts import ctrl_c_deferred, raise_pending
from cosim.lanelet2_export import write_lanelet2_map
from cosim.network_lanes import network_lane_pieces, network_lanes
from cosim.online_predicting import OnlinePredicting, OutputSink, PredictingOutcome, PredictorFailed, interrupted_at
from cosim.prediction_worker import PredictionWorker, worker_is_possible
from cosim.recorder import TrackRecorder
from cosim.scoring import minute_cluster
from cosim.simulation import SumoSimulation
from cosim.ssm import SSM_THRESHOLDS, read_ssm, ssm_flags
from dipa import __version__
from dipa.data.instances import WindowConfig
from dipa.data.lanes import DrivableArea
from dipa.data.tracks import FRAME_DT_S, FRAMES_PER_MINUTE
from dipa.eval.conflict_scoring import CONFLICT_DEFINITION, summarise_conflicts
from dipa.eval.evaluation import Predictor
from dipa.eval.intervals import CLUSTER_RULE
from dipa.eval.summary import ClusterSums
from dipa.io.atomic import atomic_output, staged_folder, write_json_atomic
from dipa.io.cluster_sums import CLUSTER_SUMS_FILE, write_cluster_sums
from dipa.runtime.cpu import usable_cores
from dipa.runtime.progress import ProgressBar

__all__ = ["OnlineResult", "PredictorFailed", "RunInterrupted", "run_online", "write_outputs"]


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C mid-run; outputs scored so far were written, marked as stopped early."""


@dataclass
class OnlineResult:
    """What a run measured of itself besides its metrics: wall time over `steps` simulated
    steps, its number of prediction times, and the seconds spent in each predictor, in the
    bridge (recent states to columns, the scene and its tensors) and in scoring (realised
    futures, scores, streaming metrics, and the flushes of scored predictions to disk).
    With a prediction worker, those seconds are the worker's, spent while SUMO stepped."""

    metrics: dict
    predict_seconds: dict[str, float]
    wall_seconds: float
    steps: int
    bridge_seconds: float = 0.0
    scoring_seconds: float = 0.0
    prediction_ticks: int = 0
    worker: bool = False


def run_online(sim: SumoSimulation, predictors: dict[str, Predictor], cfg: WindowConfig, seed: int,
               out_dir: Path | None, predict_every_s: float = 1.0, progress: bool = True,
               predictor_sources: dict[str, dict] | None = None, conflicts: bool = False,
               worker: bool | None = None) -> OnlineResult:
    """Run the simulation to its end with online prediction and scoring.

    `predictor_sources` ({label: {"spec": ..., "sha256": ...}}) goes into the predictions
    file's metadata. With `conflicts`, every pair of agents predicted at the same time is
    scored for conflict risk against what SUMO then realised (dipa.eval.conflict_scoring): a
    `conflicts` block in the metrics and conflicts.parquet; a simulation made with
    `ssm=True` also scores against its surrogate-safety device (TTC, DRAC, PET), and the
    run is closed at its end so that the device's log is complete.

    With `worker`, prediction and scoring run in a forked process beside the simulation
    (cosim.prediction_worker), with the same outputs; None (the default) uses one where
    that can help: two usable cores or more, and forking safe here (worker_is_possible).

    Every predictor predicts exactly the same instances, so comparisons are paired. A
    prediction is only made when its whole horizon fits before the end of the run.

    A predictor that fails (PredictorFailed) or Ctrl-C (RunInterrupted) stops the run: what
    was scored until then is written, with `run.stopped_early` saying why, then it is raised.
    With a worker, the tracks may go on a few seconds past the step that stopped it.

    Memory stays flat however long the run: every simulated minute (or every SUMMARY_CHUNK
    resolved predictions) the scored predictions go to predictions.parquet and into the
    streaming metrics, and recorded frames no prediction still needs go to the recorder's
    Arrow parts; the tracks csv is written from those a chunk of whole tracks at a time.
    """
    for name, predictor in predictors.items():
        predictor.window.require(cfg.history_frames, cfg.future_frames, f"predictor {name!r}")
    every = max(1, round(predict_every_s / FRAME_DT_S))
    if worker is None:
        worker = bool(predictors) and usable_cores() >= 2 and worker_is_possible() is None
    elif worker and (why := worker_is_possible()) is not None:
        raise RuntimeError(f"run_online: cannot predict in a worker process: {why}")
    sim.reset(seed)
    start_frame = sim.frame
    # the worker's mirror spills to a folder of its own under the simulation's
    recorder = TrackRecorder(sim.scenario.name, spill_root=sim.workdir) if worker else sim.recorder
    sink = OutputSink(recorder, out_dir, conflicts, np.random.default_rng(seed), {
        "scenario": sim.scenario.name, "seed": seed, "frame_dt_s": FRAME_DT_S, "history_frames": cfg.history_frames,
        "future_frames": cfg.future_frames, "coordinates": "world: SUMO network metres, as the tracks csv",
        "package_version": __version__, "predictors": predictor_sources or {name: {} for name in predictors}})
    # no bar in a log, where it leaves escape codes (tqdm's own rule for disable=None)
    show_bar = progress and hasattr(sys.stderr, "isatty") and sys.stderr.isatty()
    # the off-road rates read the network's lanes, as offline evaluation reads the exported map.osm
    # and map-aware predictors read the same lanes as offline featurising reads map.osm
    on_road = DrivableArea.of_lanes(network_lanes(sim.net_file)).contains if sim.net_file is not None else None
    reads_lanes = any(getattr(p, "reads_lanes", False) for p in predictors.values())
    lanes = network_lane_pieces(sim.net_file) if sim.net_file is not None and reads_lanes else None
    predicting = OnlinePredicting(recorder, start_frame, sim.end_frame, predictors, cfg, every, sink, show_bar,
                                  on_road, lanes, seed)
    with startup_objects_frozen():   # no full collection over the imported modules mid-run
        t_start = time.perf_counter()
        beside = None
        bar = ProgressBar(total=sim.end_frame - sim.frame, unit="step", desc=f"{sim.scenario.name} seed {seed}",
                          disable=not show_bar)
        try:
            # inside the try: a Ctrl-C or SIGTERM as the worker starts must still stop it
            beside = PredictionWorker(predicting, sim.recorder) if worker else None
            outcome, stopped, interrupted = (_steps_beside(sim, beside, every, bar) if beside is not None
                                             else _steps_in_process(sim, predicting, bar))
        except BaseException:
            if beside is not None:
                beside.kill()
            predicting.abort()     # the worker's file is its own; this drops the in-process one
            raise
        finally:
            bar.close()
    wall = time.perf_counter() - t_start
    try:
        metrics = {"run": {"scenario": sim.scenario.name, "seed": seed,
                           "minutes": (sim.end_frame - start_frame) / FRAMES_PER_MINUTE,
                           "predict_every_s": every * FRAME_DT_S, "history_frames": cfg.history_frames,
                           "future_frames": cfg.future_frames, "teleports": sim.teleports, "stopped_early": stopped},
                   "predictors": {name: m | {"by_scenario": {sim.scenario.name: {k: m[k] for k in (
                       "n_instances", "minADE", "minFDE", "MR", "NLL")}}} for name, m in outcome.summary.items()},
                   "cluster_rule": CLUSTER_RULE["online"]}
        if outcome.paired is not None:
            metrics["paired"] = outcome.paired
        pairs = outcome.conflict_pairs
        if conflicts:
            def minutes(g: pd.DataFrame) -> np.ndarray:   # the clusters the metrics' intervals resample
                return np.array([minute_cluster(f) for f in g["frame"]])

            block = summarise_conflicts(pairs, clusters=minutes, seed=seed)
            if sim.ssm_log is not None:
                sim.close()            # SUMO completes the device's log when the run ends
                pairs["ssm_conflict"] = ssm_flags(pairs, read_ssm(sim.ssm_log), FRAME_DT_S, cfg.future_frames)
                against_ssm = summarise_conflicts(pairs.assign(realised=pairs["ssm_conflict"]), clusters=minutes,
                                                  seed=seed)
                for name, c in block.items():
                    c["ssm"] = against_ssm[name] | {"thresholds": SSM_THRESHOLDS}
            metrics["conflicts"] = block | {"definition": CONFLICT_DEFINITION}
        if out_dir is not None:
            write_outputs(out_dir, metrics, sim, seed, pairs, outcome.cluster_sums)
        if stopped is not None:
            raise RunInterrupted(stopped) if interrupted else PredictorFailed(stopped)
        return OnlineResult(metrics, outcome.predict_seconds, wall, sim.end_frame - start_frame, outcome.bridge_seconds,
                            outcome.scoring_seconds, outcome.prediction_ticks, worker)
    finally:
        if beside is not None:   # its exit takes tens of ms, which the outputs need not wait for
            beside.join()


def _steps_in_process(sim: SumoSimulation, predicting: OnlinePredicting, bar: ProgressBar
                      ) -> tuple[PredictingOutcome, str | None, bool]:
    """Step to the end, predicting after each step in this process: the outcome, and the
    message of a failure or interruption (None: it ran to the end), and whether it was one."""
    stopped, interrupted = None, False
    with ctrl_c_deferred():      # Ctrl-C between steps or inside a predictor, never halfway through scoring
        try:
            while not sim.done:
                sim.step()
                bar.update()
                predicting.after_step(sim.frame)
                if not bar.disable and sim.frame % predicting.every == 0:
                    bar.set_postfix(predicting.rolling(), refresh=False)
                raise_pending()
        except PredictorFailed as exc:
            stopped = str(exc)
        except KeyboardInterrupt:
            stopped, interrupted = interrupted_at(sim.frame), True
        return predicting.finish(), stopped, interrupted


def _steps_beside(sim: SumoSimulation, worker: PredictionWorker, every: int, bar: ProgressBar
                  ) -> tuple[PredictingOutcome, str | None, bool]:
    """Step to the end, sending the frames to the prediction worker each tick and minute."""
    interrupted = None
    with ctrl_c_deferred():      # Ctrl-C between steps, never halfway through a message to the worker
        try:
            while not sim.done and not worker.stopped:
                sim.step()
                bar.update()
                minute = sim.frame % FRAMES_PER_MINUTE == 0
                if sim.frame % every == 0 or minute:
                    worker.send()
                    if worker.rolling and not bar.disable:
                        bar.set_postfix(worker.rolling, refresh=False)
                if minute:       # sent: nothing here reads them again before the tracks csv
                    sim.recorder.spill(sim.frame + 1)
                raise_pending()
        except KeyboardInterrupt:
            interrupted = interrupted_at(sim.frame)
        return worker.finish(interrupted)


def write_outputs(out_dir: Path, metrics: dict, sim: SumoSimulation, seed: int,
                  conflict_pairs: pd.DataFrame | None = None,
                  cluster_sums: dict[str, tuple[ClusterSums, int]] | None = None) -> None:
    """Each output through a temporary name and a rename, so none is ever half-written
    (predictions.parquet is already in place). The network is copied in, so that the run
    folder alone is enough to draw its scenes; the tracks are written a chunk of whole
    tracks at a time."""
    out_dir.mkdir(parents=True, exist_ok=True)
    net_file = sim.net_file
    if net_file is not None:
        with atomic_output(out_dir / NETWORK_FILE) as tmp:
            shutil.copyfile(net_file, tmp)
        write_lanelet2_map(net_file, out_dir / MAP_FILE)
    ids = sim.recorder.export_ids()
    if conflict_pairs is not None:
        table = conflict_pairs.assign(
            frame=ids.frame_id(conflict_pairs["frame"].to_numpy()), time_s=conflict_pairs["frame"] * FRAME_DT_S,
            sumo_a=conflict_pairs["track_a"], sumo_b=conflict_pairs["track_b"],
            track_a=ids.track_id(conflict_pairs["track_a"].to_numpy()),
            track_b=ids.track_id(conflict_pairs["track_b"].to_numpy()))
        with atomic_output(out_dir / "conflicts.parquet") as tmp:
            table.to_parquet(tmp, index=False)
    scenario = sim.scenario.name
    shard = out_dir / "tracks" / scenario / f"seed_{seed:04d}"
    with staged_folder(shard, replace=True) as staging:
        write_interaction_csvs(sim.recorder.track_chunks(), staging, ids)
        if net_file is not None:   # the shard carries its map, as generate's shards do
            shutil.copyfile(out_dir / MAP_FILE, staging / MAP_FILE)
    if cluster_sums:
        write_cluster_sums(out_dir / CLUSTER_SUMS_FILE, {n: c for n, (c, _) in cluster_sums.items()},
                           {n: k for n, (_, k) in cluster_sums.items()})
    write_json_atomic(out_dir / "online_metrics.json", metrics)
