"""The prediction type every predictor returns: a Gaussian mixture per agent per future step."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import torch

from dipa.geometry import from_frame


@dataclass
class GMMPrediction:
    """K-mode GMM over Tf future positions for B instances of A agents.

    means [B, A, K, Tf, 2] (m), scales [B, A, K, Tf, 2] (standard deviations, m),
    rho [B, A, K, Tf] (correlation in (-1, 1)), weights [B, A, K] (W_o, sums to 1),
    weights_s / weights_n [B, A, K] (DiPA's trajectory- and distribution-based weights;
    equal to `weights` for predictors without them). Coordinates are those of the batch
    (the target frame) unless `to_world` was applied.
    """

    means: torch.Tensor
    scales: torch.Tensor
    rho: torch.Tensor
    weights: torch.Tensor
    weights_s: torch.Tensor
    weights_n: torch.Tensor

    def detach(self) -> "GMMPrediction":
        return GMMPrediction(**{f.name: getattr(self, f.name).detach() for f in fields(self)})

    def to(self, device: torch.device | str) -> "GMMPrediction":
        return GMMPrediction(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    def reblend(self, k_n: float) -> "GMMPrediction":
        """W_o = (1 - k_n) W_s + k_n W_n, without retraining."""
        return replace(self, weights=(1.0 - k_n) * self.weights_s + k_n * self.weights_n)

    def target(self) -> "GMMPrediction":
        """Only agent 0 of each instance (the evaluated target), keeping the agent axis."""
        return GMMPrediction(**{f.name: getattr(self, f.name)[:, :1] for f in fields(self)})

    def to_world(self, origin: torch.Tensor, yaw: torch.Tensor) -> "GMMPrediction":
        """Rotate and shift means and covariances from the target frame (origin [B, 2] m,
        yaw [B] rad in the world) to the world (float64)."""
        b, a = self.means.shape[:2]
        yaw = yaw.double()
        heading = torch.stack([torch.cos(yaw), torch.sin(yaw)], -1)[:, None].expand(b, a, 2)
        means, scales, rho = agent_frame_to_batch(self.means.double(), self.scales.double(), self.rho.double(),
                                                  origin.double()[:, None].expand(b, a, 2), heading)
        return replace(self, means=means, scales=scales, rho=rho)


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
