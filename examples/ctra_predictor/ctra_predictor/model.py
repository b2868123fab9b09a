"""CTRA rollouts under K manoeuvre hypotheses, returned as trajectories with probabilities.

Works on dipa-sumo's AgentBatch (history [B, A, Th, F] in the batch frame, features x, y,
cos_yaw, sin_yaw, vx, vy, speed; 0.1 s steps) and returns a TrajectoryPrediction
(trajectories [B, A, K, Tf, 2] m, probabilities [B, A, K], spread per step [Tf] m).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import torch

from dipa.data.batch import AgentBatch
from dipa.data.features import HISTORY_FEATURES
from dipa.prediction import PredictionWindow, TrajectoryPrediction

DT_S = 0.1
LAG = 5            # frames over which speed change and turn rate are estimated (0.5 s)
# (acceleration change m/s^2, turn-rate change rad/s) of each hypothesis, most common first
HYPOTHESES = ((0.0, 0.0), (-2.5, 0.0), (1.0, 0.0), (0.0, 0.25), (0.0, -0.25))
_X, _Y, _C, _S, _SPEED = (HISTORY_FEATURES.index(n) for n in ("x", "y", "cos_yaw", "sin_yaw", "speed"))


class CTRAPredictor:
    """K = len(priors) hypotheses; spread_m [Tf] the stated standard deviation per step."""

    reads_lanes = False

    def __init__(self, priors: list[float], spread_m: list[float]):
        self.k = len(priors)
        self.priors = torch.tensor(priors, dtype=torch.float32) / sum(priors)
        self.spread_m = torch.tensor(spread_m, dtype=torch.float32)
        # only the last LAG + 1 frames are read, so any longer history will do
        self.window = PredictionWindow(None, len(spread_m))

    def rollouts(self, batch: AgentBatch, targets_only: bool = False) -> torch.Tensor:
        """[B, A, K, Tf, 2] positions (m, batch frame) of every hypothesis."""
        h = batch.history[:, :1] if targets_only else batch.history
        mask = batch.history_mask[:, :1] if targets_only else batch.history_mask
        last, before = h[:, :, -1], h[:, :, -1 - LAG]
        seen = mask[:, :, -1 - LAG] & mask[:, :, -1]
        yaw = torch.atan2(last[..., _S], last[..., _C])
        turned = torch.remainder(yaw - torch.atan2(before[..., _S], before[..., _C]) + math.pi, 2 * math.pi) - math.pi
        omega = torch.where(seen, turned / (LAG * DT_S), 0.0).clamp(-0.6, 0.6)
        accel = torch.where(seen, (last[..., _SPEED] - before[..., _SPEED]) / (LAG * DT_S), 0.0).clamp(-4.0, 3.0)
        d_accel, d_omega = torch.tensor(HYPOTHESES[:self.k], dtype=h.dtype).unbind(-1)
        a = (accel[..., None] + d_accel)[..., None]                           # [B, A, K, 1]
        w = (omega[..., None] + d_omega)[..., None]
        t = torch.arange(1, len(self.spread_m) + 1, dtype=h.dtype) * DT_S     # [Tf]
        speed = (last[..., _SPEED][..., None, None] + a * t).clamp_min(0.0)   # [B, A, K, Tf]
        heading = yaw[..., None, None] + w * t
        step = torch.stack([speed * torch.cos(heading), speed * torch.sin(heading)], -1) * DT_S
        return last[..., None, None, [_X, _Y]] + step.cumsum(-2)

    def predict(self, batch: AgentBatch, targets_only: bool = False) -> TrajectoryPrediction:
        paths = self.rollouts(batch, targets_only)
        probabilities = self.priors.to(paths.dtype).expand(paths.shape[:3]).contiguous()
        return TrajectoryPrediction(paths, probabilities, self.spread_m.to(paths.dtype))

    def to_json(self) -> dict:
        return {"predictor": "ctra", "priors": self.priors.tolist(), "spread_m": self.spread_m.tolist()}


def default_spread(future_frames: int) -> list[float]:
    """0.3 m growing by 1 m per second: a guess until `ctra-fit` measures it."""
    return [0.3 + 1.0 * DT_S * (i + 1) for i in range(future_frames)]


def make_predictor(k: int = 5, params: str | None = None, future_frames: int = 30) -> CTRAPredictor:
    """The plugin's factory (the options of `--predictor 'example?k=3&params=ctra.json'`):
    `params` a file `ctra-fit` wrote (its priors and spread), else uniform priors over the
    first `k` hypotheses and default_spread."""
    if params is not None:
        fitted = json.loads(Path(params).read_text())
        return CTRAPredictor(fitted["priors"], fitted["spread_m"])
    if not 1 <= int(k) <= len(HYPOTHESES):
        raise ValueError(f"k={k}: this predictor has 1 to {len(HYPOTHESES)} hypotheses")
    return CTRAPredictor([1.0] * int(k), default_spread(int(future_frames)))
