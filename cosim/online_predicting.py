"""The prediction side of an online run, a simulated frame at a time: every prediction
tick, the scene from the recorded states, each predictor's predictions, and the scoring of
the predictions whose horizon has been realised; every simulated minute, the scored
predictions to disk and the old frames out of memory.

The same object does this work in the simulation's process or beside it in a worker
(cosim.prediction_worker), from the recording or from a mirror of it, so both give the
same outputs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from cosim.bridge import scene_at
from cosim.export import ExportIds
from cosim.interrupts import interruptible, terminated
from cosim.recorder import TrackRecorder
from cosim.scoring import OnlineScorer, ScoredBlock
from dipa.data.instances import WindowConfig, target_futures
from dipa.data.lane_context import LanePieces
from dipa.data.scenes import SceneBatch, SceneSet
from dipa.data.track_columns import TrackColumns
from dipa.data.tracks import FRAME_DT_S, FRAMES_PER_MINUTE
from dipa.eval.conflict_scoring import PAIR_COLUMNS, score_conflicts
from dipa.eval.evaluation import Predictor
from dipa.eval.summary import SUMMARY_CHUNK, ClusterSums
from dipa.io.prediction_file import PredictionArrays, PredictionWriter
from dipa.prediction import GMMPrediction, NonFinitePrediction, require_finite


class PredictorFailed(Exception):
    """A predictor raised mid-run; outputs scored so far were written."""


def interrupted_at(frame: int) -> str:
    """How a run stopped by Ctrl-C (or SIGTERM) at `frame` says so (online_metrics.json
    run.stopped_early)."""
    how = "terminated (SIGTERM)" if terminated() else "interrupted (Ctrl-C)"
    return (f"{how} at step {frame} (t = {frame * FRAME_DT_S:.1f} s); "
            "the metrics score the predictions resolved until then")


@dataclass
class PredictingOutcome:
    """What the prediction side hands back at the end of a run: each predictor's summary
    (OnlineScorer.summary), the seconds spent in each predictor, in the bridge and in
    scoring, the number of prediction ticks, the scored conflict pairs (None without
    conflicts), each predictor's metric sums per simulated minute with its K, and the paired
    differences from the first predictor (None for one)."""

    summary: dict[str, dict]
    predict_seconds: dict[str, float]
    bridge_seconds: float
    scoring_seconds: float
    prediction_ticks: int
    conflict_pairs: pd.DataFrame | None
    cluster_sums: dict[str, tuple[ClusterSums, int]]
    paired: dict | None


class OnlinePredicting:
    """Predicts and scores a run from `recorder`, which holds the run's frames up to the
    one `after_step` is told of.

    Every predictor predicts exactly the same instances, so comparisons are paired. A
    prediction is only made when its whole horizon fits before `end_frame`."""

    def __init__(self, recorder: TrackRecorder, start_frame: int, end_frame: int, predictors: dict[str, Predictor],
                 cfg: WindowConfig, every: int, sink: OutputSink, track_rolling: bool,
                 on_road: Callable[[np.ndarray], np.ndarray] | None = None, lanes: LanePieces | None = None,
                 seed: int = 0):
        """`on_road`: the network's drivable area (off-road rates); `lanes`: its lane pieces
        (the map-aware predictors' lane context); `seed`: the intervals' bootstrap's."""
        self.recorder = recorder
        self._lanes = lanes
        self.frame = start_frame
        self.every = every     # steps between prediction ticks
        self._end_frame, self._predictors, self._cfg, self._sink = end_frame, predictors, cfg, sink
        self._scorer = OnlineScorer(cfg.future_frames, track_rolling=track_rolling, on_road=on_road, seed=seed)
        self._spent = dict.fromkeys(predictors, 0.0)
        self._bridge_s = self._scoring_s = 0.0
        self._ticks = 0

    def after_step(self, frame: int) -> None:
        """Do frame `frame`'s work, just recorded. Raises PredictorFailed when a predictor
        fails, and lets a KeyboardInterrupt from a predictor through."""
        self.frame = frame
        cfg, scorer = self._cfg, self._scorer
        if frame % FRAMES_PER_MINUTE == 0:   # memory stays flat: scored blocks and old frames to disk
            t = time.perf_counter()
            self._sink.write_scored(scorer.drain())
            self._scoring_s += time.perf_counter() - t
            oldest = scorer.oldest_frame()
            self.recorder.spill(min(frame - cfg.history_frames + 1, frame if oldest is None else oldest))
        if frame % self.every or not self._predictors:
            return
        # one table of recent states per tick serves both the scoring and the new scene
        t = time.perf_counter()
        due = scorer.due(frame)
        cols = self._recent_columns(due)
        t_cols = time.perf_counter()
        self._resolve_due(due, cols)
        if scorer.buffered_predictions >= SUMMARY_CHUNK:
            self._sink.write_scored(scorer.drain())
        t_scored = time.perf_counter()
        self._bridge_s += t_cols - t
        self._scoring_s += t_scored - t_cols
        if frame + cfg.future_frames > self._end_frame:
            return
        scene = scene_at(cols, frame, cfg, self._lanes)
        if scene is None:
            return
        tensors = scene.tensors()
        self._bridge_s += time.perf_counter() - t_scored
        self._ticks += 1
        preds = {}
        for name, predictor in self._predictors.items():
            t = time.perf_counter()
            with interruptible():    # Ctrl-C stops a predictor stuck in a loop (cosim.interrupts)
                preds[name] = _predict_or_name_the_vehicle(name, predictor, scene, tensors, frame)
            self._spent[name] += time.perf_counter() - t
        t = time.perf_counter()
        scorer.add(scene.target_instances(), preds)
        self._scoring_s += time.perf_counter() - t

    def rolling(self) -> dict[str, str]:
        """Each predictor's rolling minFDE as a progress bar shows it (those with one)."""
        return {f"minFDE[{n}]": f"{self._scorer.rolling(n):.2f}m" for n in self._predictors
                if self._scorer.rolling(n) is not None}

    def finish(self) -> PredictingOutcome:
        """Score what the recording has realised by the last frame, write every prediction
        (scored or not) and put predictions.parquet in place."""
        t = time.perf_counter()
        due = self._scorer.due(self.frame)
        self._resolve_due(due, self._recent_columns(due))
        self._sink.write_scored(self._scorer.drain())
        self._sink.write_unscored(sorted(self._scorer.pending, key=lambda b: b.frame))
        self._sink.close(self.recorder.export_ids())
        self._scoring_s += time.perf_counter() - t
        return PredictingOutcome(self._scorer.summary(), self._spent, self._bridge_s, self._scoring_s, self._ticks,
                                 self._sink.conflict_pairs() if self._sink.conflicts else None,
                                 self._scorer.cluster_sums(), self._scorer.paired())

    def abort(self) -> None:
        """Drop the unfinished predictions file: the run failed before finish()."""
        self._sink.abort()

    def _recent_columns(self, due: list) -> TrackColumns | None:
        """The recorded states since the oldest of the `due` blocks or the current history
        window, whichever starts first."""
        since = min([b.frame for b in due] + [self.frame - self._cfg.history_frames + 1])
        return self.recorder.columns(since_frame=since)

    def _resolve_due(self, due: list, cols: TrackColumns | None) -> None:
        """Score the `due` blocks (their horizon is realised by now) from `cols` (_recent_columns)."""
        for block in due:     # their targets were recorded at block.frame >= cols' first frame
            future, mask, end = target_futures(cols, block.keys, self._cfg.future_frames)
            self._scorer.resolve(block, future, mask, end, self.frame)


class OutputSink:
    """Where resolved and unresolved predictions go as the run proceeds: predictions.parquet
    (written a flush at a time, renamed into place by `close`) and, with `conflicts`, the
    conflict scores of each flush against the recorded futures. Nothing is converted to the
    world frame when neither is wanted (a run without an output folder)."""

    def __init__(self, recorder: TrackRecorder, out_dir: Path | None, conflicts: bool, rng: np.random.Generator,
                 metadata: dict):
        self._recorder, self._out_dir, self.conflicts, self._rng = recorder, out_dir, conflicts, rng
        self._metadata = metadata
        self._writer: PredictionWriter | None = None
        self._pairs: list[pd.DataFrame] = []
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)

    def write_scored(self, blocks: list[ScoredBlock]) -> None:
        world = self._world(blocks)
        if self.conflicts and world:
            recent = self._recorder.table(since_frame=min(b.frame for b in blocks))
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

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.abort()

    def _world(self, blocks: list) -> list[PredictionArrays]:
        return OnlineScorer.world_blocks(blocks) if blocks and (self._out_dir is not None or self.conflicts) else []

    def _write(self, world: list[PredictionArrays]) -> None:
        if self._out_dir is not None and world:
            ids = self._recorder.export_ids()
            self._open(ids).write(_exported(world, ids))

    def _open(self, ids: ExportIds) -> PredictionWriter:
        if self._writer is None:   # the export ids' first frame is known once something was recorded
            self._writer = PredictionWriter(self._out_dir / "predictions.parquet", self._metadata | ids.manifest())
        return self._writer


def _predict_or_name_the_vehicle(name: str, predictor: Predictor, scene: SceneSet, tensors: SceneBatch,
                                 frame: int) -> GMMPrediction:
    try:
        prediction = predictor.predict_scene(tensors)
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
    try:
        require_finite(prediction, name, lambda i: f"vehicle {scene.agents.track_ids[scene.targets[i], 0]!r}")
    except NonFinitePrediction as exc:
        raise PredictorFailed(f"at step {frame} (t = {frame * FRAME_DT_S:.1f} s): {exc}") from None
    return prediction


def _exported(blocks: list[PredictionArrays], ids: ExportIds) -> list[PredictionArrays]:
    """Prediction blocks keyed like the exported tracks: their frame_id and track_id."""
    return [replace(b, frame=ids.frame_id(b.frame), track_id=ids.track_id(b.track_id), sumo_id=b.track_id)
            for b in blocks]
