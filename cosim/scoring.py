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
import pandas as pd
import torch

from dipa import metrics
from dipa.data.instances import InstanceSet
from dipa.data.tracks import FRAME_DT_S
from dipa.evaluation import TargetPredictions, summarise
from dipa.prediction import GMMPrediction


@dataclass
class _Pending:
    keys: pd.DataFrame            # scene, track_id, frame (t0)
    agent_type: np.ndarray        # [N]
    preds: dict[str, GMMPrediction]   # per predictor, target only, target frame


@dataclass
class ScoredBlock:
    keys: pd.DataFrame
    agent_type: np.ndarray
    future: np.ndarray            # [N, Tf, 2] target frame
    mask: np.ndarray              # [N, Tf]
    preds: dict[str, GMMPrediction]


@dataclass
class OnlineScorer:
    """Collects predictions of several predictors on the same instances and scores them."""

    future_frames: int
    window_s: float = 60.0
    pending: list[_Pending] = field(default_factory=list)
    scored: list[ScoredBlock] = field(default_factory=list)
    timeline: dict[str, list[dict]] = field(default_factory=dict)
    _recent: dict[str, deque] = field(default_factory=dict)

    def add(self, instances: InstanceSet, preds: dict[str, GMMPrediction]) -> None:
        self.pending.append(_Pending(instances.target_keys(), instances.agent_types[:, 0].copy(),
                                     {k: p.target().detach() for k, p in preds.items()}))

    def due(self, now: int) -> list[_Pending]:
        """Pending blocks whose horizon has been realised by frame `now`."""
        return [p for p in self.pending if int(p.keys["frame"].iloc[0]) + self.future_frames <= now]

    def resolve(self, block: _Pending, future: np.ndarray, mask: np.ndarray, now: int) -> None:
        self.pending.remove(block)
        scored = ScoredBlock(block.keys, block.agent_type, future, mask, block.preds)
        self.scored.append(scored)
        for name, pred in block.preds.items():
            recent = self._recent.setdefault(name, deque())
            recent.append((now, _per_instance(pred, future, mask)))
            while recent and recent[0][0] < now - self.window_s / FRAME_DT_S:
                recent.popleft()
            fde = np.concatenate([r[1][0] for r in recent])
            nll = np.concatenate([r[1][1] for r in recent])
            self.timeline.setdefault(name, []).append({
                "time_s": now * FRAME_DT_S, "rolling_minFDE": float(np.nanmean(fde)) if np.isfinite(fde).any() else None,
                "rolling_NLL": float(np.nanmean(nll)) if np.isfinite(nll).any() else None,
                "n_scored": sum(len(b.keys) for b in self.scored)})

    def rolling(self, name: str) -> float | None:
        t = self.timeline.get(name)
        return t[-1]["rolling_minFDE"] if t else None

    def summary(self) -> dict[str, dict]:
        """Per predictor: the evaluate keys plus n_censored and per-agent-type breakdowns."""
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
            result["timeline"] = self.timeline.get(name, [])
            out[name] = result
        return out

    def _target_predictions(self, name: str) -> TargetPredictions:
        def cat(attr: str) -> torch.Tensor:
            return torch.cat([getattr(b.preds[name], attr)[:, 0] for b in self.scored]).double()

        return TargetPredictions(cat("means"), cat("scales"), cat("rho"), cat("weights"),
                                 torch.from_numpy(np.concatenate([b.future for b in self.scored])).double(),
                                 torch.from_numpy(np.concatenate([b.mask for b in self.scored])))


def _per_instance(pred: GMMPrediction, future: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """minFDE per instance (NaN if censored) and NLL per instance over its known steps."""
    mu, gt = pred.means[:, 0].double(), torch.from_numpy(future).double()
    full = mask.all(1)
    fde = np.full(len(full), np.nan)
    if full.any():
        fde[full] = metrics.min_fde(mu[full], gt[full]).numpy()
    nll = metrics.nll_per_instance(mu, pred.scales[:, 0].double(), pred.rho[:, 0].double(),
                                   pred.weights[:, 0].double(), gt).numpy()
    m = mask.astype(float)
    with np.errstate(invalid="ignore"):
        per = (nll * m).sum(1) / m.sum(1)
    return fde, per
