"""The prediction type every predictor returns: a Gaussian mixture per agent per future step."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import torch

from dipa.data.instances import WindowConfig
from dipa.data.tracks import FRAME_DT_S
from dipa.errors import UserInputError
from dipa.geometry import from_frame


@dataclass(frozen=True)
class PredictionWindow:
    """What a predictor reads and predicts: `history_frames` observed frames (None: any
    number, as constant velocity needs only the last) and `future_frames` predicted ones,
    `frame_dt_s` seconds apart. The predictor owns it; data and runs are windowed by it."""

    history_frames: int | None
    future_frames: int
    frame_dt_s: float = FRAME_DT_S

    def require(self, history_frames: int, future_frames: int, who: str) -> None:
        """Refuse data windowed otherwise (one clear line naming `who`); all data here is
        at FRAME_DT_S."""
        if abs(self.frame_dt_s - FRAME_DT_S) > 1e-9:
            raise UserInputError(f"{who}: predicts steps of {self.frame_dt_s:g} s but the data has {FRAME_DT_S:g} s "
                                 "steps; give it a window at the data's rate")
        for name, have, want in (("history_frames", self.history_frames, history_frames),
                                 ("future_frames", self.future_frames, future_frames)):
            if have is not None and have != want:
                raise UserInputError(f"{who}: predicts with {name}={have} but the data has {want}; "
                                     "use data windowed like its training data")

    def windowing(self) -> WindowConfig:
        """How to cut instances for this predictor (the default history where any will do)."""
        return WindowConfig(history_frames=self.history_frames or WindowConfig.history_frames,
                            future_frames=self.future_frames)


def common_window(windows: dict[str, PredictionWindow]) -> PredictionWindow:
    """The one window that predictors (by label) share: one horizon, and the history of
    those that fix one (constant velocity takes any)."""
    horizons = {w.future_frames for w in windows.values()}
    histories = {w.history_frames for w in windows.values()} - {None}
    if len(horizons) > 1 or len(histories) > 1:
        listed = ", ".join(f"{label}: {w.history_frames} + {w.future_frames} frames" for label, w in windows.items())
        raise UserInputError(f"the predictors use different history/future lengths ({listed}); "
                             "predict together only with models trained on one window")
    return PredictionWindow(histories.pop() if histories else None, horizons.pop())


@dataclass
class GMMPrediction:
    """K-mode GMM over Tf future positions for B instances of A agents.

    means [B, A, K, Tf, 2] (m), scales [B, A, K, Tf, 2] (standard deviations, m),
    rho [B, A, K, Tf] (correlation in (-1, 1)), weights [B, A, K] (W_o, sums to 1),
    weights_s / weights_n [B, A, K] (DiPA's trajectory- and distribution-based weights;
    equal to `weights` for predictors without them), log_weights_n [B, A, K] or None: ln W_n
    straight from log_softmax where a network has it, so that the losses stay exact where
    W_n underflows. Coordinates are those of the batch (the target frame) unless
    `to_world` was applied.
    """

    means: torch.Tensor
    scales: torch.Tensor
    rho: torch.Tensor
    weights: torch.Tensor
    weights_s: torch.Tensor
    weights_n: torch.Tensor
    log_weights_n: torch.Tensor | None = None

    def _map(self, fn) -> GMMPrediction:
        return GMMPrediction(**{f.name: None if getattr(self, f.name) is None else fn(getattr(self, f.name))
                                for f in fields(self)})

    @staticmethod
    def concat(parts: list[GMMPrediction]) -> GMMPrediction:
        """The predictions of consecutive parts of a batch as one (along instances)."""
        if len(parts) == 1:
            return parts[0]
        return GMMPrediction(**{f.name: None if getattr(parts[0], f.name) is None
                                else torch.cat([getattr(p, f.name) for p in parts]) for f in fields(GMMPrediction)})

    def detach(self) -> GMMPrediction:
        return self._map(lambda t: t.detach())

    def to(self, device: torch.device | str) -> GMMPrediction:
        return self._map(lambda t: t.to(device))

    def reblend(self, k_n: float) -> GMMPrediction:
        """W_o = (1 - k_n) W_s + k_n W_n, without retraining."""
        return replace(self, weights=(1.0 - k_n) * self.weights_s + k_n * self.weights_n)

    def target(self) -> GMMPrediction:
        """Only agent 0 of each instance (the evaluated target), keeping the agent axis."""
        return self._map(lambda t: t[:, :1])

    def non_finite(self) -> torch.Tensor:
        """[B, A] bool: where an agent's mixture holds a NaN or infinite mean, scale,
        correlation or weight (a diverged model, or inputs far outside its training)."""
        return (~torch.isfinite(self.means).flatten(2).all(-1) | ~torch.isfinite(self.scales).flatten(2).all(-1)
                | ~torch.isfinite(self.rho).flatten(2).all(-1) | ~torch.isfinite(self.weights).all(-1))

    def to_world(self, origin: torch.Tensor, yaw: torch.Tensor) -> GMMPrediction:
        """Rotate and shift means and covariances from the target frame (origin [B, 2] m,
        yaw [B] rad in the world) to the world (float64)."""
        b, a = self.means.shape[:2]
        yaw = yaw.double()
        heading = torch.stack([torch.cos(yaw), torch.sin(yaw)], -1)[:, None].expand(b, a, 2)
        means, scales, rho = agent_frame_to_batch(self.means.double(), self.scales.double(), self.rho.double(),
                                                  origin.double()[:, None].expand(b, a, 2), heading)
        return replace(self, means=means, scales=scales, rho=rho)


@dataclass
class TrajectoryPrediction:
    """K trajectories with probabilities per agent, for predictors that output no spread:
    trajectories [B, A, K, Tf, 2] (m, batch or target frame as GMMPrediction), probabilities
    [B, A, K] (sum to 1 over K), and `spread_m`, the standard deviation (m) the predictor
    states for every trajectory: one number, or one per step [Tf].

    `to_mixture` makes each trajectory an isotropic Gaussian mode of that spread, so every
    metric is defined for it: minADE, minFDE and MR read the trajectories alone; NLL then
    scores the trajectories *with the stated spread*, so it compares predictors only as far
    as their stated spreads are apt (a spread too small or too large costs NLL, not the
    displacement metrics)."""

    trajectories: torch.Tensor
    probabilities: torch.Tensor
    spread_m: float | torch.Tensor

    def to_mixture(self) -> GMMPrediction:
        """The GMMPrediction: means the trajectories, scales spread_m on x and y, rho 0,
        all three weights the probabilities. ValueError for a spread that is not positive
        and finite, or shapes that do not match."""
        traj, prob = self.trajectories, self.probabilities
        if traj.ndim != 5 or traj.shape[-1] != 2 or prob.shape != traj.shape[:3]:
            raise ValueError(f"trajectories must be [B, A, K, Tf, 2] and probabilities [B, A, K]; got "
                             f"{tuple(traj.shape)} and {tuple(prob.shape)}")
        spread = torch.as_tensor(self.spread_m, dtype=traj.dtype, device=traj.device)
        if spread.ndim not in (0, 1) or (spread.ndim == 1 and spread.shape[0] != traj.shape[3]):
            raise ValueError(f"spread_m must be one number or one per step ({traj.shape[3]}); got shape "
                             f"{tuple(spread.shape)}")
        if not bool((torch.isfinite(spread) & (spread > 0)).all()):
            raise ValueError("spread_m must be positive and finite")
        scales = spread.reshape(-1, 1).expand(traj.shape[3], 2).expand(traj.shape).contiguous()
        return GMMPrediction(traj, scales, torch.zeros(traj.shape[:4], dtype=traj.dtype, device=traj.device),
                             prob, prob, prob)


class NonFinitePrediction(UserInputError):
    """A predictor returned NaN or infinite values: never scored (NaN would count as a hit)."""


def require_finite(prediction: GMMPrediction, who: str, where: Callable[[int], str]) -> None:
    """Raise NonFinitePrediction naming `who` (the predictor) and, through `where(i)`, the
    first instance i whose target's mixture is not finite."""
    parts = (prediction.means, prediction.scales, prediction.rho, prediction.weights)
    if all(bool(torch.isfinite(t).all()) for t in parts):     # one reduction each: the online loop's usual case
        return
    bad = prediction.non_finite()[:, 0]
    if bad.any():
        i = int(torch.nonzero(bad)[0, 0])
        raise NonFinitePrediction(
            f"predictor {who!r} returned NaN or infinite values for {int(bad.sum())} of {bad.numel()} targets "
            f"(first: {where(i)}); its weights or these inputs hold extreme values: check the checkpoint "
            "(retrain or use an earlier one) and the data")


def agent_frame_to_batch(means: torch.Tensor, scales: torch.Tensor, rho: torch.Tensor,
                         position: torch.Tensor, heading: torch.Tensor
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Move per-agent GMM parameters from each agent's own frame into the batch frame.

    means, scales [B, A, K, T, 2] and rho [B, A, K, T] in the frame of agent a (origin at its
    last observed centre, x along its heading); position [B, A, 2] (m) and heading [B, A, 2]
    (cos, sin of its yaw) in the batch frame. Returns means, scales, rho in the batch frame.
    """
    c = heading[..., 0][..., None, None]
    s = heading[..., 1][..., None, None]
    out_means = from_frame(means, c, s) + position[:, :, None, None, :]
    sx, sy = scales[..., 0], scales[..., 1]
    cxy = rho * sx * sy
    # Sigma' = R Sigma R^T written out for 2x2
    vxx = c * c * sx**2 - 2 * c * s * cxy + s * s * sy**2
    vyy = s * s * sx**2 + 2 * c * s * cxy + c * c * sy**2
    vxy = c * s * (sx**2 - sy**2) + (c * c - s * s) * cxy
    out_sx, out_sy = vxx.clamp_min(1e-12).sqrt(), vyy.clamp_min(1e-12).sqrt()
    out_rho = (vxy / (out_sx * out_sy)).clamp(-0.999, 0.999)
    return out_means, torch.stack([out_sx, out_sy], -1), out_rho
