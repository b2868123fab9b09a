"""Online scoring: each prediction waits until its horizon is realised, then is scored with
the same metrics as offline evaluation.

A target that leaves the network or teleports (its track ends) before the horizon is
censored: its realised prefix counts for the per-step metrics (predRMS, NLL), and it is
left out of minADE, minFDE, MR and brier-minFDE.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import torch

from dipa import metrics
from dipa.data.instances import Anchors, InstanceSet
from dipa.data.tracks import FRAME_DT_S
from dipa.evaluation import SUMMARY_CHUNK, TargetPredictions, summarise
from dipa.prediction import GMMPrediction
from dipa.prediction_file import prediction_block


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
    preds: dict[str, GMMPrediction]
    resolved_frame: int           # when its horizon was realised
    origin: np.ndarray
    yaw: np.ndarray
    frame: int


@dataclass
class OnlineScorer:
    """Collects predictions of several predictors on the same instances and scores them.

    Resolving a block costs only its minFDE (for the rolling figure a progress bar shows);
    the per-instance NLL of the timeline is computed once, over every block, by summary()."""

    future_frames: int
    window_s: float = 60.0
    pending: list[_Pending] = field(default_factory=list)
    scored: list[ScoredBlock] = field(default_factory=list)
    _recent: dict[str, deque] = field(default_factory=dict)

    def add(self, instances: InstanceSet, preds: dict[str, GMMPrediction]) -> None:
        keys = Anchors(instances.scene, instances.track_ids[:, 0], instances.frame)
        self.pending.append(_Pending(int(instances.frame[0]), keys, instances.agent_types[:, 0].copy(),
                                     {k: p.target().detach() for k, p in preds.items()},
                                     instances.origin, instances.yaw))

    def due(self, now: int) -> list[_Pending]:
        """Pending blocks whose horizon has been realised by frame `now`."""
        return [p for p in self.pending if p.frame + self.future_frames <= now]

    def resolve(self, block: _Pending, future: np.ndarray, mask: np.ndarray, now: int) -> None:
        self.pending.remove(block)
        self.scored.append(ScoredBlock(block.keys, block.agent_type, future, mask, block.preds, now,
                                       block.origin, block.yaw, block.frame))
        for name, pred in block.preds.items():
            recent = self._recent.setdefault(name, deque())
            recent.append((now, _min_fde(pred, future, mask)))
            while recent and recent[0][0] < now - self.window_s / FRAME_DT_S:
                recent.popleft()

    def rolling(self, name: str) -> float | None:
        """Mean minFDE (m) of the last window_s of resolved predictions (None before any)."""
        fde = np.concatenate([r[1] for r in self._recent.get(name, ())] or [np.empty(0)])
        return float(np.nanmean(fde)) if np.isfinite(fde).any() else None

    def summary(self) -> dict[str, dict]:
        """Per predictor: the evaluate keys plus n_censored, per-agent-type breakdowns and
        the timeline (rolling minFDE and NLL over window_s at each resolve time)."""
        if not self.scored:
            return {}
        types = np.concatenate([b.agent_type for b in self.scored])
        out = {}
        for name in self.scored[0].preds:
            tp = self._target_predictions(name)
            result = summarise(tp)
            result["n_censored"] = int((~tp.mask.all(1)).sum())
            result["by_agent_type"] = {}
            for t in sorted(set(types)):
                sel = torch.from_numpy(types == t)
                sub = TargetPredictions(*(getattr(tp, f)[sel] for f in ("mu", "sigma", "rho", "weights", "gt", "mask")))
                result["by_agent_type"][t] = summarise(sub) | {"n_censored": int((~sub.mask.all(1)).sum())}
            result["timeline"] = self._timeline(tp)
            out[name] = result
        return out

    def world_blocks(self) -> list[dict]:
        """Every prediction made, scored or not, as predictions_table blocks in the world
        frame: one per prediction time and predictor, in time order. Converted block by
        block: joined into one batch, the float64 intermediates of a long run take GBs."""
        out = []
        for block in sorted(self.scored + self.pending, key=lambda b: b.frame):
            origin, yaw = torch.from_numpy(block.origin), torch.from_numpy(block.yaw)
            for name, pred in block.preds.items():
                out.append(prediction_block(name, block.keys.scene, block.keys.frame, block.keys.track_id,
                                            block.agent_type, pred.to_world(origin, yaw)))
        return out

    def _timeline(self, tp: TargetPredictions) -> list[dict]:
        fde, nll = np.full(len(tp.mask), np.nan), np.full(len(tp.mask), np.nan)
        for start in range(0, len(tp.mask), SUMMARY_CHUNK):     # float64 intermediates stay small
            part = slice(start, start + SUMMARY_CHUNK)
            mu, gt, mask = tp.mu[part].double(), tp.gt[part].double(), tp.mask[part].numpy()
            full = mask.all(1)
            if full.any():
                fde[start:start + len(mask)][full] = metrics.min_fde(mu[full], gt[full]).numpy()
            per = metrics.nll_per_instance(mu, tp.sigma[part].double(), tp.rho[part].double(),
                                           tp.weights[part].double(), gt).numpy()
            with np.errstate(invalid="ignore"):
                nll[part] = (per * mask).sum(1) / mask.sum(1)
        # blocks are scored in time order: each window is a contiguous run of instances
        resolved = np.repeat([b.resolved_frame for b in self.scored], [len(b.agent_type) for b in self.scored])
        times = np.unique(resolved)
        hi = np.searchsorted(resolved, times, "right")
        lo = np.searchsorted(resolved, times - self.window_s / FRAME_DT_S, "left")
        rolling_fde, rolling_nll = _window_means(fde, lo, hi), _window_means(nll, lo, hi)
        return [{"time_s": float(now * FRAME_DT_S), "rolling_minFDE": f, "rolling_NLL": n, "n_scored": int(h)}
                for now, f, n, h in zip(times, rolling_fde, rolling_nll, hi)]

    def _target_predictions(self, name: str) -> TargetPredictions:
        def cat(attr: str) -> torch.Tensor:    # as predicted (float32): summarise works in float64 chunks
            return torch.cat([getattr(b.preds[name], attr)[:, 0] for b in self.scored])

        return TargetPredictions(cat("means"), cat("scales"), cat("rho"), cat("weights"),
                                 torch.from_numpy(np.concatenate([b.future for b in self.scored])),
                                 torch.from_numpy(np.concatenate([b.mask for b in self.scored])))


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
