"""A co-simulation run: step SUMO, predict every `predict_every_s` through the bridge, score
online, and write online_metrics.json, predictions.parquet and the realised tracks."""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from cosim.bridge import current_scene, realised_futures
from cosim.export import ExportIds, write_interaction_csvs
from cosim.garbage_collection import startup_objects_frozen
from cosim.generation import MAP_FILE, NETWORK_FILE
from cosim.lanelet2_export import write_lanelet2_map
from cosim.scoring import OnlineScorer, ScoredBlock
from cosim.simulation import SumoSimulation
from cosim.ssm import SSM_THRESHOLDS, read_ssm, ssm_flags
from dipa import __version__
from dipa.atomic_io import write_json_atomic
from dipa.conflict_scoring import CONFLICT_DEFINITION, PAIR_COLUMNS, score_conflicts, summarise_conflicts
from dipa.data.instances import TrackColumns, WindowConfig
from dipa.data.scenes import SceneBatch, SceneSet
from dipa.data.tracks import FRAME_DT_S, FRAMES_PER_MINUTE
from dipa.evaluation import Predictor
from dipa.prediction import GMMPrediction
from dipa.metrics_summary import SUMMARY_CHUNK
from dipa.prediction_file import PredictionWriter


class PredictorFailed(Exception):
    """A predictor raised mid-run; outputs scored so far were written."""


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C mid-run; outputs scored so far were written, marked as stopped early."""


@dataclass
class OnlineResult:
    """What a run measured of itself besides its metrics: wall time over `steps` simulated
    steps, its number of prediction times, and the seconds spent in each predictor, in the
    bridge (recent states to columns, the scene and its tensors) and in scoring (realised
    futures, scores, streaming metrics, and the flushes of scored predictions to disk)."""

    metrics: dict
    predict_seconds: dict[str, float]
    wall_seconds: float
    steps: int
    bridge_seconds: float = 0.0
    scoring_seconds: float = 0.0
    prediction_ticks: int = 0


def run_online(sim: SumoSimulation, predictors: dict[str, Predictor], cfg: WindowConfig, seed: int,
               out_dir: Path | None, predict_every_s: float = 1.0, progress: bool = True,
               predictor_sources: dict[str, dict] | None = None, conflicts: bool = False) -> OnlineResult:
    """Run the simulation to its end with online prediction and scoring.

    `predictor_sources` ({label: {"spec": ..., "sha256": ...}}) goes into the predictions
    file's metadata. With `conflicts`, every pair of agents predicted at the same time is
    scored for conflict risk against what SUMO then realised (dipa.conflict_scoring): a
    `conflicts` block in the metrics and conflicts.parquet; a simulation made with
    `ssm=True` also scores against its surrogate-safety device (TTC, DRAC, PET), and the
    run is closed at its end so that the device's log is complete.

    Every predictor predicts exactly the same instances, so comparisons are paired. A
    prediction is only made when its whole horizon fits before the end of the run.

    A predictor that fails (PredictorFailed) or Ctrl-C (RunInterrupted) stops the run: what
    was scored until then is written, with `run.stopped_early` saying why, then it is raised.

    Memory stays flat however long the run: every simulated minute (or every SUMMARY_CHUNK
    resolved predictions) the scored predictions go to predictions.parquet and into the
    streaming metrics, and recorded frames no prediction still needs go to the recorder's
    Arrow parts; the tracks csv is written from those a chunk of whole tracks at a time.
    """
    for name, predictor in predictors.items():
        predictor.window.require(cfg.history_frames, cfg.future_frames, f"predictor {name!r}")
    every = max(1, round(predict_every_s / FRAME_DT_S))
    sink = _OutputSink(sim, out_dir, conflicts, np.random.default_rng(seed), {
        "scenario": sim.scenario.name, "seed": seed, "frame_dt_s": FRAME_DT_S, "history_frames": cfg.history_frames,
        "future_frames": cfg.future_frames, "coordinates": "world: SUMO network metres, as the tracks csv",
        "package_version": __version__, "predictors": predictor_sources or {name: {} for name in predictors}})
    spent = {name: 0.0 for name in predictors}
    bridge_s = scoring_s = 0.0
    ticks = 0
    sim.reset(seed)
    start_frame = sim.frame
    bar = tqdm(total=sim.end_frame - sim.frame, unit="step", desc=f"{sim.scenario.name} seed {seed}",
               disable=None if progress else True)   # None: no bar in a log, where it leaves escape codes
    scorer = OnlineScorer(cfg.future_frames, track_rolling=not bar.disable)
    with startup_objects_frozen():   # no full collection over the imported modules mid-run
        t_start = time.perf_counter()
        failure: PredictorFailed | RunInterrupted | None = None
        try:
            while not sim.done:
                sim.step()
                bar.update()
                if sim.frame % FRAMES_PER_MINUTE == 0:   # memory stays flat: scored blocks and old frames to disk
                    t = time.perf_counter()
                    sink.write_scored(scorer.drain())
                    scoring_s += time.perf_counter() - t
                    oldest = scorer.oldest_frame()
                    sim.recorder.spill(min(sim.frame - cfg.history_frames + 1, sim.frame if oldest is None else oldest))
                if sim.frame % every or not predictors:
                    continue
                # one table of recent states per tick serves both the scoring and the new scene
                t = time.perf_counter()
                due = scorer.due(sim.frame)
                cols = _recent_columns(sim, due, cfg)
                t_cols = time.perf_counter()
                _resolve_due(scorer, due, cols, cfg, sim.frame)
                if scorer.buffered_predictions >= SUMMARY_CHUNK:
                    sink.write_scored(scorer.drain())
                t_scored = time.perf_counter()
                bridge_s, scoring_s = bridge_s + t_cols - t, scoring_s + t_scored - t_cols
                if sim.frame + cfg.future_frames > sim.end_frame:
                    continue
                scene = current_scene(sim, cfg, cols)
                if scene is None:
                    continue
                tensors = scene.tensors()
                bridge_s += time.perf_counter() - t_scored
                ticks += 1
                preds = {}
                for name, predictor in predictors.items():
                    t = time.perf_counter()
                    preds[name] = _predict_or_name_the_vehicle(name, predictor, scene, tensors, sim.frame)
                    spent[name] += time.perf_counter() - t
                t = time.perf_counter()
                scorer.add(scene.target_instances(), preds)
                scoring_s += time.perf_counter() - t
                if not bar.disable:
                    bar.set_postfix({f"minFDE[{n}]": f"{scorer.rolling(n):.2f}m" for n in predictors
                                     if scorer.rolling(n) is not None}, refresh=False)
        except PredictorFailed as exc:
            failure = exc
        except KeyboardInterrupt:
            failure = RunInterrupted(f"interrupted (Ctrl-C) at step {sim.frame} (t = {sim.frame * FRAME_DT_S:.1f} s); "
                                     "the metrics score the predictions resolved until then")
        finally:
            bar.close()
    t = time.perf_counter()
    due = scorer.due(sim.frame)
    _resolve_due(scorer, due, _recent_columns(sim, due, cfg), cfg, sim.frame)
    sink.write_scored(scorer.drain())
    sink.write_unscored(sorted(scorer.pending, key=lambda b: b.frame))
    t_end = time.perf_counter()
    wall, scoring_s = t_end - t_start, scoring_s + t_end - t
    metrics = {"run": {"scenario": sim.scenario.name, "seed": seed, "minutes": (sim.end_frame - start_frame) / FRAMES_PER_MINUTE,
                       "predict_every_s": every * FRAME_DT_S, "history_frames": cfg.history_frames,
                       "future_frames": cfg.future_frames, "teleports": sim.teleports,
                       "stopped_early": str(failure) if failure else None},
               "predictors": {name: m | {"by_scenario": {sim.scenario.name: {k: m[k] for k in (
                   "n_instances", "minADE", "minFDE", "MR", "NLL")}}} for name, m in scorer.summary().items()}}
    pairs = None
    if conflicts:
        pairs = sink.conflict_pairs()
        block = summarise_conflicts(pairs)
        if sim.ssm_log is not None:
            sim.close()            # SUMO completes the device's log when the run ends
            pairs["ssm_conflict"] = ssm_flags(pairs, read_ssm(sim.ssm_log), FRAME_DT_S, cfg.future_frames)
            for name, c in block.items():
                c["ssm"] = summarise_conflicts(pairs.assign(realised=pairs["ssm_conflict"]))[name] | {
                    "thresholds": SSM_THRESHOLDS}
        metrics["conflicts"] = block | {"definition": CONFLICT_DEFINITION}
    if out_dir is not None:
        write_outputs(out_dir, metrics, sink, sim, seed, pairs)
    if failure:
        raise failure
    return OnlineResult(metrics, spent, wall, sim.end_frame - start_frame, bridge_s, scoring_s, ticks)


class _OutputSink:
    """Where resolved and unresolved predictions go as the run proceeds: predictions.parquet
    (written a flush at a time, renamed into place at the end) and, with `conflicts`, the
    conflict scores of each flush against the recorded futures. Nothing is converted to the
    world frame when neither is wanted (a run without an output folder)."""

    def __init__(self, sim: SumoSimulation, out_dir: Path | None, conflicts: bool, rng: np.random.Generator,
                 metadata: dict):
        self._sim, self._out_dir, self._conflicts, self._rng = sim, out_dir, conflicts, rng
        self._metadata = metadata
        self._writer: PredictionWriter | None = None
        self._pairs: list[pd.DataFrame] = []
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)

    def write_scored(self, blocks: list[ScoredBlock]) -> None:
        world = self._world(blocks)
        if self._conflicts and world:
            recent = self._sim.recorder.table(since_frame=min(b.frame for b in blocks))
            pairs = score_conflicts(world, recent, seed=self._rng)
            if len(pairs):
                self._pairs.append(pairs)
        self._write(world)

    def write_unscored(self, blocks: list) -> None:
        self._write(self._world(blocks))

    def conflict_pairs(self) -> pd.DataFrame:
        return pd.concat(self._pairs, ignore_index=True) if self._pairs else pd.DataFrame(columns=list(PAIR_COLUMNS))

    def close(self, ids: ExportIds) -> None:
        """Put predictions.parquet in place (an empty one if nothing was predicted)."""
        if self._out_dir is None:
            return
        self._open(ids).close()

    def _world(self, blocks: list) -> list[dict]:
        return OnlineScorer.world_blocks(blocks) if blocks and (self._out_dir is not None or self._conflicts) else []

    def _write(self, world: list[dict]) -> None:
        if self._out_dir is not None and world:
            ids = self._sim.recorder.export_ids()
            self._open(ids).write(_exported(world, ids))

    def _open(self, ids: ExportIds) -> PredictionWriter:
        if self._writer is None:   # the export ids' first frame is known once something was recorded
            self._writer = PredictionWriter(self._out_dir / "predictions.parquet", self._metadata | ids.manifest())
        return self._writer


def _recent_columns(sim: SumoSimulation, due: list, cfg: WindowConfig) -> TrackColumns | None:
    """The recorded states since the oldest of the `due` blocks or the current history
    window, whichever starts first."""
    since = min([b.frame for b in due] + [sim.frame - cfg.history_frames + 1])
    return sim.recorder.columns(since_frame=since)


def _resolve_due(scorer: OnlineScorer, due: list, cols: TrackColumns | None, cfg: WindowConfig, now: int) -> None:
    """Score the `due` blocks (scorer.due(now): their horizon is realised by frame `now`)
    from `cols` (_recent_columns)."""
    for block in due:     # their targets were recorded at block.frame >= cols' first frame
        future, mask, end = realised_futures(cols, block.keys, cfg)
        scorer.resolve(block, future, mask, end, now)


def _predict_or_name_the_vehicle(name: str, predictor: Predictor, scene: SceneSet, tensors: SceneBatch,
                                 frame: int) -> GMMPrediction:
    try:
        return predictor.predict_scene(tensors)
    except Exception as exc:
        culprit = "one of the vehicles"
        for i in range(len(scene)):  # find the first instance that fails on its own
            try:
                predictor.predict_scene(scene.subset(np.array([i])).tensors())
            except Exception:
                culprit = f"vehicle {scene.agents.track_ids[scene.targets[i], 0]!r}"
                break
        raise PredictorFailed(f"predictor {name!r} failed at step {frame} (t = {frame * FRAME_DT_S:.1f} s) "
                              f"predicting {culprit}: {type(exc).__name__}: {exc}") from None


def _exported(rows: list[dict], ids: ExportIds) -> list[dict]:
    """Prediction rows keyed like the exported tracks: their frame_id and track_id."""
    return [r | {"frame": ids.frame_id(r["frame"]), "track_id": ids.track_id(r["track_id"]), "sumo_id": r["track_id"]}
            for r in rows]


def write_outputs(out_dir: Path, metrics: dict, sink: _OutputSink, sim: SumoSimulation, seed: int,
                  conflict_pairs: pd.DataFrame | None = None) -> None:
    """Each output through a temporary name and a rename, so none is ever half-written. The
    network is copied in, so that the run folder alone is enough to draw its scenes; the
    tracks are written a chunk of whole tracks at a time."""
    out_dir.mkdir(parents=True, exist_ok=True)
    net_file = sim.net_file
    if net_file is not None:
        shutil.copyfile(net_file, out_dir / f".network.{os.getpid()}.tmp")
        os.replace(out_dir / f".network.{os.getpid()}.tmp", out_dir / NETWORK_FILE)
        write_lanelet2_map(net_file, out_dir / MAP_FILE)
    ids = sim.recorder.export_ids()
    sink.close(ids)
    if conflict_pairs is not None:
        table = conflict_pairs.assign(
            frame=ids.frame_id(conflict_pairs["frame"].to_numpy()), time_s=conflict_pairs["frame"] * FRAME_DT_S,
            sumo_a=conflict_pairs["track_a"], sumo_b=conflict_pairs["track_b"],
            track_a=ids.track_id(conflict_pairs["track_a"].to_numpy()),
            track_b=ids.track_id(conflict_pairs["track_b"].to_numpy()))
        tmp = out_dir / f".conflicts.parquet.{os.getpid()}.tmp"
        table.to_parquet(tmp, index=False)
        os.replace(tmp, out_dir / "conflicts.parquet")
    scenario = sim.scenario.name
    shard = out_dir / "tracks" / scenario / f"seed_{seed:04d}"
    staging = shard.parent / f".{shard.name}.partial-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    write_interaction_csvs(sim.recorder.track_chunks(), staging, ids)
    if net_file is not None:   # the shard carries its map, as generate's shards do
        shutil.copyfile(out_dir / MAP_FILE, staging / MAP_FILE)
    shutil.rmtree(shard, ignore_errors=True)
    staging.rename(shard)
    write_json_atomic(out_dir / "online_metrics.json", metrics)
