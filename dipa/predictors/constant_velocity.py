"""Constant-velocity baseline with a fitted, horizon-growing Gaussian (the paper's CV row)."""

from __future__ import annotations

import torch

from dipa.data.batch import AgentBatch
from dipa.data.features import HISTORY_FEATURES
from dipa.data.scenes import SceneBatch
from dipa.data.tracks import FRAME_DT_S
from dipa.geometry import from_frame, to_frame
from dipa.prediction import GMMPrediction, PredictionWindow, agent_frame_to_batch

_X, _Y, _COS, _SIN, _VX, _VY = (HISTORY_FEATURES.index(n) for n in ("x", "y", "cos_yaw", "sin_yaw", "vx", "vy"))


class ConstantVelocity:
    """One mode: each agent keeps its last velocity. Errors are Gaussian with standard
    deviations along and across the agent's heading per step, fitted by maximum likelihood
    (the closed form: per-step RMS of the along/across errors on training instances)."""

    k = 1

    def __init__(self, future_frames: int, sigma_lon: torch.Tensor | None = None,
                 sigma_lat: torch.Tensor | None = None):
        self.future_frames = future_frames
        t = torch.arange(1, future_frames + 1, dtype=torch.float32) * FRAME_DT_S
        self._horizon_s = t
        # Until fitted: 0.5 m/s along and 0.2 m/s across track, an arbitrary but sane start.
        self.sigma_lon = sigma_lon if sigma_lon is not None else 0.1 + 0.5 * t
        self.sigma_lat = sigma_lat if sigma_lat is not None else 0.1 + 0.2 * t

    @property
    def window(self) -> PredictionWindow:
        """Any history (only its last frame is read), `future_frames` predicted."""
        return PredictionWindow(None, self.future_frames)

    def _local_means(self, batch: AgentBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        last = batch.history[:, :, -1]                                        # [B, A, F]
        heading = last[..., [_COS, _SIN]]
        vel = last[..., [_VX, _VY]]
        v_lon, v_lat = to_frame(vel, heading[..., 0], heading[..., 1]).unbind(-1)
        t = self._horizon_s.to(last.dtype)
        local = torch.stack([v_lon[..., None] * t, v_lat[..., None] * t], -1)  # [B, A, Tf, 2]
        return local, last[..., [_X, _Y]], heading

    def fit(self, batch: AgentBatch) -> ConstantVelocity:
        """Fit the per-step along/across standard deviations on the batch's known futures."""
        local, pos, heading = self._local_means(batch)
        c, s = heading[..., 0][..., None], heading[..., 1][..., None]
        err = batch.future - pos[:, :, None] - from_frame(local, c, s)
        e_lon, e_lat = to_frame(err, c, s).unbind(-1)
        m = batch.future_mask.to(err.dtype)
        n = m.sum((0, 1)).clamp_min(1.0)
        self.sigma_lon = ((e_lon**2 * m).sum((0, 1)) / n).sqrt().clamp_min(1e-3)
        self.sigma_lat = ((e_lat**2 * m).sum((0, 1)) / n).sqrt().clamp_min(1e-3)
        return self

    @torch.inference_mode()
    def predict(self, batch: AgentBatch, targets_only: bool = False) -> GMMPrediction:
        """GMMPrediction with K = 1 for every agent (or agent 0 alone), batch frame."""
        local, pos, heading = self._local_means(batch)
        if targets_only:
            local, pos, heading = local[:, :1], pos[:, :1], heading[:, :1]
        b, a, tf, _ = local.shape
        scales = torch.stack([self.sigma_lon, self.sigma_lat], -1).to(local.dtype).expand(b, a, 1, tf, 2)
        means, scales, rho = agent_frame_to_batch(local[:, :, None], scales, torch.zeros(b, a, 1, tf),
                                                  pos, heading)
        w = torch.ones(b, a, 1)
        return GMMPrediction(means, scales, rho, w, w, w)

    @torch.inference_mode()
    def predict_scene(self, scene: SceneBatch) -> GMMPrediction:
        """Each instance's target [N, 1, ...] in its own frame; neighbours play no part.

        A scene's agents stand in their own frames (at the origin, heading +x), so the
        last velocity is already along and across the heading, and the mixture needs no
        move into another frame: the same values as predict(targets_only) on instances."""
        vel = scene.agents.history[scene.members[:, 0], 0, -1, _VX:_VY + 1]   # [N, 2]
        t = self._horizon_s.to(vel.dtype)
        n, tf = len(vel), self.future_frames
        means = (vel[:, None, :] * t[:, None]).reshape(n, 1, 1, tf, 2)
        scales = torch.stack([self.sigma_lon, self.sigma_lat], -1).to(vel.dtype).expand(n, 1, 1, tf, 2)
        w = torch.ones(n, 1, 1)
        return GMMPrediction(means, scales, torch.zeros(n, 1, 1, tf), w, w, w)

    def to_json(self) -> dict:
        """Plain parameters: per-step standard deviations (m) along and across the heading."""
        return {"predictor": "constant_velocity", "future_frames": self.future_frames,
                "sigma_lon_m": [round(float(v), 6) for v in self.sigma_lon],
                "sigma_lat_m": [round(float(v), 6) for v in self.sigma_lat]}

    @staticmethod
    def from_json(d: dict) -> ConstantVelocity:
        """From `to_json`'s dict; ValueError for anything else (a horizon outside 1-600
        frames, spreads that are not one positive finite number per step)."""
        frames = d["future_frames"]
        if isinstance(frames, bool) or not isinstance(frames, int) or not 1 <= frames <= 600:
            raise ValueError(f"future_frames {frames!r} is not a whole number from 1 to 600")
        spreads = []
        for key in ("sigma_lon_m", "sigma_lat_m"):
            sigma = torch.tensor(d[key], dtype=torch.float64)
            if sigma.shape != (frames,) or not (torch.isfinite(sigma) & (sigma > 0)).all():
                raise ValueError(f"{key} must hold {frames} positive finite numbers")
            spreads.append(sigma.float())
        return ConstantVelocity(frames, *spreads)

