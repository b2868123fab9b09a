"""Online scoring: each prediction waits until its horizon is realised, then is scored with
the same metrics as offline evaluation.

A target that leaves the network or teleports (its track ends) before the horizon is
censored: its realised prefix counts for the per-step metrics (predRMS, NLL), and it is
left out of minADE, minFDE, MR and brier-minFDE.

Memory stays flat over long runs: resolved blocks wait in a buffer of about SUMMARY_CHUNK
predictions, then `drain()` adds them to streaming accumulators and hands them back (the
run writes them to disk); only a few numbers per prediction stay, for the timeline.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from dipa.data.instances import InstanceSet
from dipa.data.track_columns import Anchors
from dipa.data.tracks import FRAME_DT_S
from dipa.eval.evaluation import TargetPredictions, offroad_scores
from dipa.eval.intervals import ONLINE_CLUSTER_S
from dipa.eval.summary import ClusterSums, MetricsAccumulator, instance_metrics, paired_differences
from dipa.io.prediction_file import PredictionArrays, prediction_block
from dipa.prediction import GMMPrediction


@dataclass
class _Pending:
    frame: int                    # t0, shared by the block
    keys: Anchors                 # scene, track_id, frame of each target
    agent_type: np.ndarray        # [N]
    preds: dict[str, GMMPrediction]   # per predictor, target only, target frame
    origin: np.ndarray            # [N, 2] world m: the targets' frames
    yaw: np.ndarray               # [N] rad


@dataclass
class ScoredBlock:
    keys: Anchors
    agent_type: np.ndarray
    future: np.ndarray            # [N, Tf, 2] target frame
    mask: np.ndarray              # [N, Tf]
    end: np.ndarray               # [N, 2] recorded yaw (target frame) and speed at the last step
    preds: dict[str, GMMPrediction]
    resolved_frame: int           # when its horizon was realised
    origin: np.ndarray
    yaw: np.ndarray
    frame: int


@dataclass
class _Scores:
    """One predictor's running scores: overall and per target agent type, and per scored
    prediction its minFDE (NaN if censored) and mean NLL for the timeline."""

    overall: MetricsAccumulator = field(default_factory=MetricsAccumulator)
    by_type: dict[str, MetricsAccumulator] = field(default_factory=dict)
    censored: dict[str, int] = field(default_factory=dict)
    fde: list[np.ndarray] = field(default_factory=list)
    nll: list[np.ndarray] = field(default_factory=list)


@dataclass
class OnlineScorer:
    """Collects predictions of several predictors on the same instances and scores them.

    Resolving a block costs only its minFDE (for the rolling figure a progress bar shows);
    the rest is computed over a buffer of resolved blocks at a time, by drain()."""

    future_frames: int
    window_s: float = 60.0
    # keep the last window_s of minFDE for rolling(), a progress bar's figure: one minFDE
    # per block and predictor at every resolve, which a run without a bar need not pay
    track_rolling: bool = True
    # says for world points [..., 2] whether they are on the road (the network's
    # DrivableArea): with it, the summary carries the off-road rates
    on_road: Callable[[np.ndarray], np.ndarray] | None = None
    seed: int = 0      # of the intervals' bootstrap
    pending: list[_Pending] = field(default_factory=list)
    buffered: list[ScoredBlock] = field(default_factory=list)
    _scores: dict[str, _Scores] = field(default_factory=dict)
    _resolved_frames: list[np.ndarray] = field(default_factory=list)
    _recent: dict[str, deque] = field(default_factory=dict)

    def add(self, instances: InstanceSet, preds: dict[str, GMMPrediction]) -> None:
        keys = Anchors(instances.scene, instances.track_ids[:, 0], instances.frame)
        self.pending.append(_Pending(int(instances.frame[0]), keys, instances.agent_types[:, 0].copy(),
                                     {k: p.target().detach() for k, p in preds.items()},
                                     instances.origin, instances.yaw))

    def due(self, now: int) -> list[_Pending]:
        """Pending blocks whose horizon has been realised by frame `now`."""
        return [p for p in self.pending if p.frame + self.future_frames <= now]

    def resolve(self, block: _Pending, future: np.ndarray, mask: np.ndarray, end: np.ndarray, now: int) -> None:
        """Score `block` against its realised future [N, Tf, 2], mask [N, Tf] and end [N, 2]
        (recorded yaw in the target frame, rad, and speed, m/s, at the last step)."""
        self.pending.remove(block)
        self.buffered.append(ScoredBlock(block.keys, block.agent_type, future, mask, end, block.preds, now,
                                         block.origin, block.yaw, block.frame))
        for name, pred in block.preds.items() if self.track_rolling else ():
            recent = self._recent.setdefault(name, deque())
            recent.append((now, _min_fde(pred, future, mask)))
            while recent and recent[0][0] < now - self.window_s / FRAME_DT_S:
                recent.popleft()

    @property
    def buffered_predictions(self) -> int:
        return sum(len(b.agent_type) for b in self.buffered)

    def oldest_frame(self) -> int | None:
        """The earliest prediction time still held (buffered or pending)."""
        return min((b.frame for b in self.buffered + self.pending), default=None)

    def drain(self) -> list[ScoredBlock]:
        """Add the buffered blocks to the scores and hand them back (in time order)."""
        blocks, self.buffered = self.buffered, []
        if not blocks:
            return blocks
        types = np.concatenate([b.agent_type for b in blocks])
        clusters = np.concatenate([np.full(len(b.agent_type), minute_cluster(b.frame)) for b in blocks])
        origin, yaw = np.concatenate([b.origin for b in blocks]), np.concatenate([b.yaw for b in blocks])
        self._resolved_frames.append(np.repeat([b.resolved_frame for b in blocks], [len(b.agent_type) for b in blocks]))
        for name in blocks[0].preds:
            tp = _target_predictions(blocks, name)
            values = instance_metrics(tp)      # each metric once; the breakdowns are sums of its parts
            k = int(tp.mu.shape[1])
            scores = self._scores.setdefault(name, _Scores())
            scores.overall.add_values(values, k, clusters)
            for t in sorted(set(types)):
                sel = types == t
                scores.by_type.setdefault(t, MetricsAccumulator()).add_values(values.subset(torch.from_numpy(sel)),
                                                                              k, clusters[sel])
                scores.censored[t] = scores.censored.get(t, 0) + int((~values.full[sel]).sum())
            if self.on_road is not None:
                scores.overall.add_offroad(*offroad_scores(tp.mu.numpy(), tp.weights.numpy(), tp.gt.numpy(),
                                                           tp.mask.numpy(), origin, yaw, self.on_road), clusters)
            scores.fde.append(values.min_fde.numpy())
            scores.nll.append(values.mean_nll().numpy())
        return blocks

    def rolling(self, name: str) -> float | None:
        """Mean minFDE (m) of the last window_s of resolved predictions (None before any, or
        without track_rolling)."""
        fde = np.concatenate([r[1] for r in self._recent.get(name, ())] or [np.empty(0)])
        return float(np.nanmean(fde)) if np.isfinite(fde).any() else None

    def summary(self) -> dict[str, dict]:
        """Per predictor: the evaluate keys plus n_censored, per-agent-type breakdowns and
        the timeline (rolling minFDE and NLL over window_s at each resolve time), over
        every drained block (drain() first)."""
        if self.buffered:
            raise RuntimeError("OnlineScorer.summary: drain() the buffered blocks first")
        out = {}
        for name, scores in self._scores.items():
            result = scores.overall.result(self.seed).to_json()
            result["n_censored"] = sum(scores.censored.values())
            result["by_agent_type"] = {t: scores.by_type[t].result(self.seed).to_json()
                                       | {"n_censored": scores.censored[t]} for t in sorted(scores.by_type)}
            result["timeline"] = self._timeline(np.concatenate(scores.fde), np.concatenate(scores.nll))
            out[name] = result
        return out

    def cluster_sums(self) -> dict[str, tuple[ClusterSums, int]]:
        """Per predictor, its metric sums per simulated minute and its K (drain() first)."""
        return {name: (scores.overall.sums, scores.overall.k) for name, scores in self._scores.items()
                if scores.overall.sums is not None}

    def paired(self) -> dict | None:
        """The paired differences of every predictor from the first (None for one)."""
        sums = {name: s for name, (s, _) in self.cluster_sums().items()}
        return paired_differences(sums, self.seed) if len(sums) > 1 else None

    @staticmethod
    def world_blocks(blocks: list[ScoredBlock] | list[_Pending]) -> list[PredictionArrays]:
        """`blocks` as predictions_table blocks in the world frame, one per block and
        predictor, in the order given."""
        out = []
        for block in blocks:
            origin, yaw = torch.from_numpy(block.origin), torch.from_numpy(block.yaw)
            for name, pred in block.preds.items():
                out.append(prediction_block(name, block.keys.scene, block.keys.frame, block.keys.track_id,
                                            block.agent_type, pred.to_world(origin, yaw)))
        return out

    def _timeline(self, fde: np.ndarray, nll: np.ndarray) -> list[dict]:
        # blocks are scored in time order: each window is a contiguous run of predictions
        resolved = np.concatenate(self._resolved_frames)
        times = np.unique(resolved)
        hi = np.searchsorted(resolved, times, "right")
        lo = np.searchsorted(resolved, times - self.window_s / FRAME_DT_S, "left")
        rolling_fde, rolling_nll = _window_means(fde, lo, hi), _window_means(nll, lo, hi)
        return [{"time_s": float(now * FRAME_DT_S), "rolling_minFDE": f, "rolling_NLL": n, "n_scored": int(h)}
                for now, f, n, h in zip(times, rolling_fde, rolling_nll, hi)]


def minute_cluster(frame: int) -> str:
    """The bootstrap cluster of a prediction made at `frame` online: its simulated minute
    ('min0003'); a study puts the scenario and seed before it."""
    return f"min{int(frame * FRAME_DT_S // ONLINE_CLUSTER_S):04d}"


def _target_predictions(blocks: list[ScoredBlock], name: str) -> TargetPredictions:
    def cat(attr: str) -> torch.Tensor:    # as predicted (float32): the metrics work in float64 chunks
        return torch.cat([getattr(b.preds[name], attr)[:, 0] for b in blocks])

    def stack(attr: str) -> torch.Tensor:
        return torch.from_numpy(np.concatenate([getattr(b, attr) for b in blocks]))

    end = stack("end")
    return TargetPredictions(cat("means"), cat("scales"), cat("rho"), cat("weights"), stack("future"),
                             stack("mask"), end[:, 0], end[:, 1])


def _min_fde(pred: GMMPrediction, future: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """[N] minFDE (m) of each instance; NaN where censored."""
    end = pred.means[:, 0, :, -1].numpy()                                   # [N, K, 2]
    fde = np.linalg.norm(end - future[:, None, -1], axis=-1).min(1)
    return np.where(mask.all(1), fde, np.nan)


def _window_means(values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> list[float | None]:
    """Mean of the finite values[lo:hi] for each window (None where there are none)."""
    ok = np.isfinite(values)
    total = np.r_[0.0, np.cumsum(np.where(ok, values, 0.0))]
    count = np.r_[0, np.cumsum(ok)]
    n = count[hi] - count[lo]
    return [float((total[h] - total[lo_]) / k) if k else None for lo_, h, k in zip(lo, hi, n)]
