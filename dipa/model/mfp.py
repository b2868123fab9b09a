"""MFP-general: the paper's revised Multiple-Futures Prediction baseline (its appendix).

Tang and Salakhutdinov's MFP with the paper's changes for junctions and roundabouts:
every instance in its target's frame, and the 13 x 3 neighbour grid built from lane
pieces (dipa.model.neighbour_grid). The network:

- each agent's history (in the target's frame) through a GRU;
- the neighbours' encodings placed in the grid and pooled by convolutions, as MFP's
  highway model pools them (the convolutional social pooling of CS-LSTM);
- K discrete latent modes with a prior p(z | x) from the target's encoding and the
  pooled grid;
- a recurrent decoder per mode that rolls out positions step by step, each step fed the
  mode, the context and its previous position, and gives a 2D Gaussian per step;
- trained by EM over the modes (dipa.model.losses.mfp_loss).

Left out of MFP: its interactive rollouts, which re-encode every agent's predicted state
at each decoder step; here the decoder sees the neighbours as they were at t0. Only the
target is decoded: predicting every agent of a batch predicts each in turn as the target
of its own instance.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from dipa.data.batch import AgentBatch
from dipa.data.features import HISTORY_FEATURES
from dipa.data.scenes import SceneBatch
from dipa.data.tracks import FRAME_DT_S
from dipa.geometry import from_frame, to_frame
from dipa.model.config import DiPAConfig
from dipa.model.neighbour_grid import GRID_COLUMNS, GRID_ROWS, neighbour_cells
from dipa.model.network import HISTORY_SCALE, POS_SCALE, SIZE_SCALE, VEL_SCALE
from dipa.prediction import GMMPrediction, agent_frame_to_batch

_X, _Y, _COS, _SIN, _VX, _VY, _SPEED = range(len(HISTORY_FEATURES))
SOCIAL_CHANNELS = 16
# the pooled grid's rows: 13 -> 11 (3x3 conv) -> 9 (3x1 conv) -> 5 (2x1 max-pool, padded)
_POOLED_ROWS = (GRID_ROWS - 4 + 2 - 2) // 2 + 1


@dataclass
class TargetInputs:
    """N instances in their targets' frames (agent 0 the target, at the origin heading +x):
    history [N, A, Th, F], history_mask [N, A, Th], attributes [N, A, C], agent_mask [N, A];
    the target's lane pieces points [N, L, P, 2] (m), widths [N, L] (m), mask [N, L]."""

    history: torch.Tensor
    history_mask: torch.Tensor
    attributes: torch.Tensor
    agent_mask: torch.Tensor
    lane_points: torch.Tensor
    lane_widths: torch.Tensor
    lane_mask: torch.Tensor


def moved_history(history: torch.Tensor, mask: torch.Tensor, c: torch.Tensor, s: torch.Tensor,
                  shift: torch.Tensor) -> torch.Tensor:
    """History features [..., Th, F] in another frame: positions p -> R p + shift, headings and
    velocities v -> R v, with R the rotation by (c, s) [..., 1] and shift [..., 1, 2] (m),
    both broadcasting over the steps; masked steps zero."""
    moved = torch.cat([from_frame(history[..., _X:_Y + 1], c, s) + shift,
                       from_frame(history[..., _COS:_SIN + 1], c, s),
                       from_frame(history[..., _VX:_VY + 1], c, s),
                       history[..., _SPEED:_SPEED + 1]], -1)
    return moved * mask[..., None]


def targets_of_batch(batch: AgentBatch) -> TargetInputs:
    """Each instance as it is: its batch frame is its target's frame."""
    return TargetInputs(batch.history, batch.history_mask, batch.attributes, batch.agent_mask,
                        batch.lane_points[:, 0], batch.lane_widths[:, 0], batch.lane_mask[:, 0])


def every_agent_as_target(batch: AgentBatch) -> tuple[TargetInputs, torch.Tensor, torch.Tensor]:
    """B * A instances: instance (b, a) is instance b in agent a's frame with a first. Also
    each agent's position [B, A, 2] (m) and heading [B, A, 2] (cos, sin) in the batch frame."""
    a = batch.agent_mask.shape[1]
    last = batch.history[:, :, -1]
    pos, c, s = last[..., _X:_Y + 1], last[..., _COS], last[..., _SIN]
    order = torch.tensor([[i] + [j for j in range(a) if j != i] for i in range(a)], device=pos.device)   # [A, A]

    def per_target(t: torch.Tensor) -> torch.Tensor:
        return t[:, order].flatten(0, 1)                                             # [B * A, A, ...]

    # into agent i's frame: rotation by -yaw_i, shift -R(-yaw_i) p_i
    rc, rs = c.reshape(-1, 1, 1), -s.reshape(-1, 1, 1)
    shift = to_frame(-pos, c, s).reshape(-1, 1, 1, 2)
    history = moved_history(per_target(batch.history), per_target(batch.history_mask), rc, rs, shift)
    lanes = to_frame(batch.lane_points - pos[:, :, None, None], c[..., None, None], s[..., None, None])
    inputs = TargetInputs(history, per_target(batch.history_mask), per_target(batch.attributes),
                          per_target(batch.agent_mask), lanes.flatten(0, 1), batch.lane_widths.flatten(0, 1),
                          batch.lane_mask.flatten(0, 1))
    return inputs, pos, torch.stack([c, s], -1)


def targets_of_scene(scene: SceneBatch) -> TargetInputs:
    """Each instance of a scene in its target's frame, from the agents' own-frame features."""
    agents, members = scene.agents, scene.members
    present = members >= 0
    index = members.clamp_min(0)
    target = members[:, :1]
    yaw = agents.yaw.double()
    # agent j's own frame seen from the target's: rotation by yaw_j - yaw_t, shift its
    # origin in the target's frame (in float64: map coordinates are large)
    turn = yaw[index] - yaw[target]
    c_t, s_t = torch.cos(yaw[target]), torch.sin(yaw[target])
    offset = to_frame(agents.origin[index] - agents.origin[target], c_t, s_t)
    dtype = agents.history.dtype
    history = moved_history(agents.history[index, 0], agents.history_mask[index, 0] & present[..., None],
                            torch.cos(turn).to(dtype)[..., None], torch.sin(turn).to(dtype)[..., None],
                            offset.to(dtype)[:, :, None])
    t = members[:, 0]
    return TargetInputs(history, agents.history_mask[index, 0] & present[..., None], agents.attributes[index, 0],
                        agents.agent_mask[index, 0] & present, agents.lane_points[t, 0], agents.lane_widths[t, 0],
                        agents.lane_mask[t, 0])


def parameter_count(cfg: DiPAConfig) -> int:
    """The number of parameters MFPGeneral(cfg) has, from its layer sizes, without building it."""
    h, f, k, d = cfg.hidden, cfg.history_features + 1, cfg.modes, 2 * cfg.hidden

    def linear(n_in: int, n_out: int) -> int:
        return n_in * n_out + n_out

    def gru(n_in: int, n_hidden: int) -> int:
        return 3 * (n_in * n_hidden + n_hidden * n_hidden + 2 * n_hidden)

    context_in = h + SOCIAL_CHANNELS * _POOLED_ROWS + 1
    return (linear(f, h) + gru(h, h) + linear(cfg.attribute_features, h)
            + h * h * 9 + h + h * SOCIAL_CHANNELS * 3 + SOCIAL_CHANNELS
            + linear(context_in, d) + linear(d, k) + linear(d + k, d) + gru(d + k + 2, d) + linear(d, 5))


class MFPGeneral(nn.Module):
    """forward(batch) -> GMMPrediction of the targets (or of every agent, each as the target
    of its own instance); forward_scene(scene) -> each instance's target, own frame."""

    def __init__(self, cfg: DiPAConfig):
        super().__init__()
        self.cfg = cfg
        h, k, d = cfg.hidden, cfg.modes, 2 * cfg.hidden
        self.step_in = nn.Sequential(nn.Linear(cfg.history_features + 1, h), nn.LeakyReLU(0.1))
        self.history = nn.GRU(h, h, batch_first=True)
        self.size = nn.Linear(cfg.attribute_features, h)
        self.social = nn.Sequential(
            nn.Conv2d(h, h, (3, 3)), nn.LeakyReLU(0.1),
            nn.Conv2d(h, SOCIAL_CHANNELS, (3, 1)), nn.LeakyReLU(0.1),
            nn.MaxPool2d((2, 1), padding=(1, 0)))
        self.context = nn.Sequential(nn.Linear(h + SOCIAL_CHANNELS * _POOLED_ROWS + 1, d), nn.LeakyReLU(0.1))
        self.prior = nn.Linear(d, k)
        self.decoder_start = nn.Linear(d + k, d)
        self.decoder = nn.GRUCell(d + k + 2, d)
        self.out = nn.Linear(d, 5)
        self.register_buffer("feature_scale", HISTORY_SCALE.clone(), persistent=False)
        sizes = torch.tensor([1 / SIZE_SCALE] * 2 + [1.0] * (cfg.attribute_features - 2))
        self.register_buffer("attribute_scale", sizes, persistent=False)

    def encode(self, history: torch.Tensor, mask: torch.Tensor, attributes: torch.Tensor) -> torch.Tensor:
        """[N, A, H] each agent's encoding from its history [N, A, Th, F] in the target frame."""
        n, a, th, _ = history.shape
        x = torch.cat([history * self.feature_scale, mask[..., None].to(history.dtype)], -1)
        _, last = self.history(self.step_in(x.reshape(n * a, th, -1)))
        return last[0].reshape(n, a, -1) + self.size(attributes * self.attribute_scale)

    def predict_targets(self, inputs: TargetInputs) -> GMMPrediction:
        """[N, 1, K, Tf, ...]: each target's mixture in its own frame; prior weights as W_o,
        W_s and W_n (MFP has one set)."""
        cfg = self.cfg
        e = self.encode(inputs.history, inputs.history_mask, inputs.attributes)     # [N, A, H]
        n, a, h = e.shape
        positions = inputs.history[:, :, -1, _X:_Y + 1]
        # a map-free network (--map none) builds MFP's highway grid whatever lanes the data has
        lane_mask = inputs.lane_mask if cfg.lanes else torch.zeros_like(inputs.lane_mask)
        cells, has_lane = neighbour_cells(positions, inputs.agent_mask, inputs.lane_points, inputs.lane_widths,
                                          lane_mask)
        grid = e.new_zeros(n, GRID_ROWS * GRID_COLUMNS + 1, h)
        # agents off the grid write into a spare last cell, dropped below
        slot = torch.where(cells >= 0, cells, GRID_ROWS * GRID_COLUMNS)
        grid = grid.scatter(1, slot[..., None].expand(n, a, h), e)[:, :-1]
        pooled = self.social(grid.reshape(n, GRID_ROWS, GRID_COLUMNS, h).permute(0, 3, 1, 2)).flatten(1)
        ctx = self.context(torch.cat([e[:, 0], pooled, has_lane[:, None].to(e.dtype)], -1))      # [N, D]
        log_prior = torch.log_softmax(self.prior(ctx), -1)                                       # [N, K]
        k, tf = cfg.modes, cfg.future_frames
        modes = torch.eye(k, dtype=ctx.dtype, device=ctx.device).expand(n, k, k).reshape(n * k, k)
        ctx_k = ctx[:, None].expand(n, k, -1).reshape(n * k, -1)
        state = torch.tanh(self.decoder_start(torch.cat([ctx_k, modes], -1)))
        velocity = inputs.history[:, 0, -1, _VX:_VY + 1][:, None].expand(n, k, 2).reshape(n * k, 2)
        position = ctx_k.new_zeros(n * k, 2)
        means, raw = [], []
        for _ in range(tf):
            state = self.decoder(torch.cat([ctx_k, modes, position / POS_SCALE], -1), state)
            step = self.out(state)
            # each step the last velocity plus a learned change: a rollout that starts where
            # constant velocity would go
            position = position + (velocity + VEL_SCALE * step[:, :2]) * FRAME_DT_S
            means.append(position)
            raw.append(step[:, 2:])
        mu = torch.stack(means, 1).reshape(n, 1, k, tf, 2)
        raw = torch.stack(raw, 1).reshape(n, 1, k, tf, 3)
        scales = cfg.sigma_min_m + nn.functional.softplus(raw[..., :2])
        rho = 0.95 * torch.tanh(raw[..., 2])
        w = log_prior.exp()[:, None]
        return GMMPrediction(mu, scales, rho, w, w, w, log_prior[:, None])

    def forward(self, batch: AgentBatch, targets_only: bool = False, own_frames: bool = False) -> GMMPrediction:
        """Predict the targets (agent 0), or every agent as the target of its own instance,
        in the batch frame or, with `own_frames`, each in its own frame."""
        if targets_only:
            return self.predict_targets(targets_of_batch(batch))     # the target's frame is the batch frame
        b, a = batch.agent_mask.shape
        inputs, position, heading = every_agent_as_target(batch)
        pred = self.predict_targets(inputs)
        pred = GMMPrediction(*(None if v is None else v.reshape(b, a, *v.shape[2:]) for v in
                               (pred.means, pred.scales, pred.rho, pred.weights, pred.weights_s, pred.weights_n,
                                pred.log_weights_n)))
        if own_frames:
            return pred
        means, scales, rho = agent_frame_to_batch(pred.means, pred.scales, pred.rho, position, heading)
        return GMMPrediction(means, scales, rho, pred.weights, pred.weights_s, pred.weights_n, pred.log_weights_n)

    def forward_scene(self, scene: SceneBatch) -> GMMPrediction:
        """Each instance's target [N, 1, ...] in its own frame (the instance frame)."""
        return self.predict_targets(targets_of_scene(scene))
