"""The DiPA network: temporal-convolution agent encoder, edge-based interaction with max
reduction, scene context, and a decoder to K trajectory modes with 2D Gaussians and two
mode-weight heads (W_s, W_n).

Every agent is encoded and decoded in its own frame (origin at its last observed centre,
x along its heading); pair features carry where the other agent is in that frame. The
network is therefore independent of which agent defines the batch frame, and a set
function of the agents: permuting agents permutes the outputs.
"""

from __future__ import annotations

import torch
from torch import nn

from dipa.data.batch import AgentBatch
from dipa.data.instances import HISTORY_FEATURES
from dipa.data.tracks import FRAME_DT_S
from dipa.model.config import DiPAConfig
from dipa.prediction import GMMPrediction, agent_frame_to_batch

_X, _Y, _COS, _SIN, _VX, _VY, _SPEED = range(len(HISTORY_FEATURES))
# Fixed input scales so that features are O(1): positions /10 m, speeds /10 m/s, sizes /5 m.
_POS_SCALE, _VEL_SCALE, _SIZE_SCALE = 10.0, 10.0, 5.0
PAIR_FEATURES = 8


def local_history(batch: AgentBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Each agent's history in its own frame.

    Returns history [B, A, Th, F] (same features, own frame), position [B, A, 2] and
    heading [B, A, 2] (cos, sin) of each agent's last observed state in the batch frame.
    """
    h = batch.history
    last = h[:, :, -1]
    pos = last[..., [_X, _Y]]
    c, s = last[..., _COS][..., None], last[..., _SIN][..., None]
    d = h[..., [_X, _Y]] - pos[:, :, None]
    hc, hs = h[..., _COS], h[..., _SIN]
    vx, vy = h[..., _VX], h[..., _VY]
    local = torch.stack([
        c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1],
        c * hc + s * hs, -s * hc + c * hs,
        c * vx + s * vy, -s * vx + c * vy,
        h[..., _SPEED],
    ], -1) * batch.history_mask[..., None]
    return local, pos, last[..., [_COS, _SIN]]


def pair_features(pos: torch.Tensor, heading: torch.Tensor, vel: torch.Tensor) -> torch.Tensor:
    """[B, A, A, PAIR_FEATURES]: agent j as seen from agent i's frame (row i, column j):
    relative position, distance, relative velocity, relative heading (cos, sin), closing speed."""
    c, s = heading[..., 0][:, :, None], heading[..., 1][:, :, None]
    d = pos[:, None, :, :] - pos[:, :, None, :]
    dv = vel[:, None, :, :] - vel[:, :, None, :]
    dx, dy = c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]
    dvx, dvy = c * dv[..., 0] + s * dv[..., 1], -s * dv[..., 0] + c * dv[..., 1]
    hc = c * heading[..., 0][:, None] + s * heading[..., 1][:, None]
    hs = -s * heading[..., 0][:, None] + c * heading[..., 1][:, None]
    dist = torch.sqrt(dx**2 + dy**2 + 1e-6)
    closing = -(dx * dvx + dy * dvy) / dist
    return torch.stack([dx / _POS_SCALE, dy / _POS_SCALE, dist / _POS_SCALE, dvx / _VEL_SCALE,
                        dvy / _VEL_SCALE, hc, hs, closing / _VEL_SCALE], -1)


class DiPA(nn.Module):
    """forward(batch) -> GMMPrediction in the batch frame, for every agent of the batch."""

    def __init__(self, cfg: DiPAConfig):
        super().__init__()
        self.cfg = cfg
        h, f = cfg.hidden, cfg.history_features + 1  # + the history mask as a channel
        self.temporal = nn.Sequential(
            nn.Conv1d(f, h, kernel_size=3, padding=1), nn.ReLU(),
            nn.Conv1d(h, h, kernel_size=3, padding=1), nn.ReLU(),
        )
        self.agent = nn.Sequential(nn.Linear(h * cfg.history_frames + cfg.attribute_features, h), nn.ReLU(),
                                   nn.Linear(h, h), nn.ReLU())
        # First edge layer on concat(e_i, e_j, pair_ij) split into three linear maps: the
        # same function, without materialising the [B, A, A, 2H + P] concatenation.
        self.edge_i = nn.Linear(h, h)
        self.edge_j = nn.Linear(h, h, bias=False)
        self.edge_pair = nn.Linear(PAIR_FEATURES, h, bias=False)
        self.edge_out = nn.Linear(h, h)
        self.decoder = nn.Sequential(nn.Linear(3 * h, 2 * h), nn.ReLU(), nn.Linear(2 * h, 2 * h), nn.ReLU())
        k, tf = cfg.modes, cfg.future_frames
        self.head_means = nn.Linear(2 * h, k * tf * 2)
        self.head_scales = nn.Linear(2 * h, k * tf * 2)
        self.head_rho = nn.Linear(2 * h, k * tf)
        self.head_w_s = nn.Linear(2 * h, k)
        self.head_w_n = nn.Linear(2 * h, k)
        t = torch.arange(1, tf + 1, dtype=torch.float32) * FRAME_DT_S
        self.register_buffer("horizon_s", t, persistent=False)
        scale = torch.tensor([1 / _POS_SCALE] * 2 + [1.0, 1.0] + [1 / _VEL_SCALE] * 3)
        self.register_buffer("feature_scale", scale, persistent=False)

    def forward(self, batch: AgentBatch, targets_only: bool = False) -> GMMPrediction:
        """Predict every agent, or only agent 0 of each instance (`targets_only`: the
        interaction still sees every agent; decoding the rest is skipped)."""
        cfg = self.cfg
        b, a, th, _ = batch.history.shape
        mask = batch.agent_mask
        local, pos, heading = local_history(batch)
        x = torch.cat([local * self.feature_scale,
                       batch.history_mask[..., None].to(local.dtype)], -1)
        enc = self.temporal(x.reshape(b * a, th, -1).transpose(1, 2)).reshape(b, a, -1)
        attrs = batch.attributes.clone()
        attrs[..., :2] = attrs[..., :2] / _SIZE_SCALE
        e = self.agent(torch.cat([enc, attrs], -1))                                   # [B, A, H]

        pairs = pair_features(pos, heading, batch.history[:, :, -1, [_VX, _VY]])                                     # [B, A, A, P]
        edges = torch.relu(self.edge_i(e)[:, :, None] + self.edge_j(e)[:, None] + self.edge_pair(pairs))
        edges = torch.relu(self.edge_out(edges))                                      # [B, A, A, H]
        edges = edges.masked_fill(~mask[:, None, :, None], float("-inf"))
        summary = edges.max(2).values                                                 # [B, A, H]
        summary = summary.masked_fill(~mask[..., None], 0.0)
        context = summary.masked_fill(~mask[..., None], float("-inf")).max(1).values  # [B, H]
        context = torch.where(torch.isfinite(context), context, torch.zeros_like(context))
        if targets_only:
            e, summary, local, pos, heading, a = e[:, :1], summary[:, :1], local[:, :1], pos[:, :1], heading[:, :1], 1
        z = self.decoder(torch.cat([e, summary, context[:, None].expand(b, a, -1)], -1))

        k, tf = cfg.modes, cfg.future_frames
        v_lon = local[:, :, -1, _VX][..., None, None]
        v_lat = local[:, :, -1, _VY][..., None, None]
        cv = torch.stack([v_lon * self.horizon_s, v_lat * self.horizon_s], -1)      # [B, A, 1, Tf, 2]
        # Means integrate a residual velocity on top of constant velocity, and standard
        # deviations integrate a non-negative growth rate: paths stay smooth, spreads never
        # shrink with horizon, and one step cannot wander off on its own.
        residual_v = self.head_means(z).reshape(b, a, k, tf, 2) * _VEL_SCALE
        means = cv + torch.cumsum(residual_v, -2) * FRAME_DT_S
        growth = nn.functional.softplus(self.head_scales(z).reshape(b, a, k, tf, 2))
        scales = cfg.sigma_min_m + torch.cumsum(growth, -2) * FRAME_DT_S
        rho = 0.95 * torch.tanh(self.head_rho(z).reshape(b, a, k, tf))
        means, scales, rho = agent_frame_to_batch(means, scales, rho, pos, heading)
        w_s = torch.softmax(self.head_w_s(z), -1)
        w_n = torch.softmax(self.head_w_n(z), -1)
        w_o = (1.0 - cfg.k_n) * w_s + cfg.k_n * w_n
        return GMMPrediction(means, scales, rho, w_o, w_s, w_n)
