"""The DiPA network: temporal-convolution agent encoder, edge-based interaction with max
reduction, scene context, and a decoder to K trajectory modes with 2D Gaussians and two
mode-weight heads (W_s, W_n). A map-aware network (`DiPAConfig.lanes`) adds each agent's
nearby lane pieces to its encoding: every point through a small shared MLP, max-pooled
per piece and then over pieces, as VectorNet-style polyline encoders do. An
ego-conditioned network (`DiPAConfig.plan`) adds the ego's planned future, in each other
agent's frame, to that agent's encoder and decoder inputs, and a flag to the ego's, as
conditional predictors (PiP, Tolstaya et al.'s conditional behaviour prediction) condition
on the ego's plan; an instance without a plan is computed exactly as without the option.

Every agent is encoded and decoded in its own frame (origin at its last observed centre,
x along its heading); pair features carry where the other agent is in that frame. The
network is therefore independent of which agent defines the batch frame, and a set
function of the agents: permuting agents permutes the outputs.
"""

from __future__ import annotations

from itertools import islice

import torch
from torch import nn

from dipa.data.batch import AgentBatch
from dipa.data.features import HISTORY_FEATURES
from dipa.data.scenes import SceneBatch
from dipa.data.tracks import FRAME_DT_S
from dipa.geometry import from_frame, to_frame
from dipa.model.config import DiPAConfig
from dipa.prediction import GMMPrediction, agent_frame_to_batch

_X, _Y, _COS, _SIN, _VX, _VY, _SPEED = range(len(HISTORY_FEATURES))
# Fixed input scales so that features are O(1): positions /10 m, speeds /10 m/s, sizes /5 m.
POS_SCALE, VEL_SCALE, SIZE_SCALE = 10.0, 10.0, 5.0
# the history features' scales, in HISTORY_FEATURES order
HISTORY_SCALE = torch.tensor([1 / POS_SCALE] * 2 + [1.0, 1.0] + [1 / VEL_SCALE] * 3)
PAIR_FEATURES = 8
LANE_POINT_FEATURES = 5      # x, y, direction cos, sin (own frame), lane width
PLAN_STEP_FEATURES = 3       # x, y (own frame), whether the step is known
PLAN_PARAMETERS = ("plan_input.", "plan_decoder.")     # the names of the parameters only plans use
_CONTEXT_CHUNK = 8      # instances per gather of their pair blocks (forward_scene)


def _own_frames(batch: AgentBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Each agent's frame in the batch frame: the position [B, A, 2] (m) and heading cosine and
    sine [B, A, 1] of its last observed state."""
    last = batch.history[:, :, -1]
    return last[..., [_X, _Y]], last[..., _COS][..., None], last[..., _SIN][..., None]


def local_history(batch: AgentBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Each agent's history in its own frame.

    Returns history [B, A, Th, F] (same features, own frame), position [B, A, 2] and
    heading [B, A, 2] (cos, sin) of each agent's last observed state in the batch frame.
    """
    h = batch.history
    pos, c, s = _own_frames(batch)
    local = torch.cat([
        to_frame(h[..., [_X, _Y]] - pos[:, :, None], c, s),
        to_frame(h[..., [_COS, _SIN]], c, s),
        to_frame(h[..., [_VX, _VY]], c, s),
        h[..., _SPEED:_SPEED + 1],
    ], -1) * batch.history_mask[..., None]
    return local, pos, torch.cat([c, s], -1)


def own_frame_lanes(batch: AgentBatch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Each agent's lane pieces in its own frame: points [B, A, L, P, 2] (m), widths and mask
    [B, A, L], from the batch-frame pieces."""
    pos, c, s = _own_frames(batch)
    points = to_frame(batch.lane_points - pos[:, :, None, None], c[..., None], s[..., None])
    return points, batch.lane_widths, batch.lane_mask


def own_frame_velocity(batch: AgentBatch) -> torch.Tensor:
    """[B, A, 2] each agent's velocity at t0 (m/s) in its own frame."""
    _, c, s = _own_frames(batch)
    return to_frame(batch.history[:, :, -1][..., [_VX, _VY]], c[..., 0], s[..., 0])


def futures_in_own_frames(batch: AgentBatch) -> torch.Tensor:
    """[B, A, Tf, 2] each agent's recorded future in its own frame (m), where
    `forward(batch, own_frames=True)` leaves its mixture; masked steps hold no meaning."""
    pos, c, s = _own_frames(batch)
    return to_frame(batch.future - pos[:, :, None], c, s)


def plan_given(batch: AgentBatch) -> torch.Tensor:
    """[B] whether an instance gives its agents a plan: an agent other than the target is
    its ego. A target that is the ego gives none: the others' encodings would hand it its
    own future through the interaction."""
    ego = batch.ego & batch.agent_mask
    return ego[:, 1:].any(1) & ~ego[:, 0]


def pair_state(position: torch.Tensor, velocity: torch.Tensor, heading: torch.Tensor) -> torch.Tensor:
    """[..., 6] what pair_features needs of an agent: position / POS_SCALE, velocity /
    VEL_SCALE and heading (cos, sin), from position [..., 2] (m), velocity [..., 2] (m/s)
    and heading [..., 2] in one common frame. Scaling each agent once, not each pair."""
    return torch.cat([position / POS_SCALE, velocity / VEL_SCALE, heading], -1)


def pair_features(state_i: torch.Tensor, state_j: torch.Tensor) -> torch.Tensor:
    """[..., PAIR_FEATURES]: agent j as seen from agent i's frame, from their pair_state
    [..., 6] (broadcasting over the leading axes): relative position, distance, relative
    velocity, relative heading (cos, sin), closing speed, each over its input scale. The
    features do not depend on which common frame the states are in."""
    rel = state_j[..., :4] - state_i[..., :4]
    seen = torch.cat([rel, state_j[..., 4:].expand(*rel.shape[:-1], 2)], -1).unflatten(-1, (3, 2))
    # the three vectors (position, velocity, heading of j) turned into i's frame at once
    local = to_frame(seen, state_i[..., 4:5], state_i[..., 5:6]).flatten(-2)         # [..., 6]
    dx, dy, dvx, dvy = local[..., 0], local[..., 1], local[..., 2], local[..., 3]
    # both scaled already: dist / POS_SCALE from scaled offsets, and closing / VEL_SCALE
    # = -(d . dv) / |d| whatever the two scales are
    dist = torch.sqrt(dx * dx + dy * dy + 1e-6 / POS_SCALE**2)
    closing = (dx * dvx + dy * dvy).div_(dist).neg_()
    return torch.cat([local[..., :2], dist[..., None], local[..., 2:], closing[..., None]], -1)


def parameter_count(cfg: DiPAConfig) -> int:
    """The number of parameters DiPA(cfg) has, from its layer sizes, without building it
    (tests hold it to the built network's count)."""
    h, f, k, tf = cfg.hidden, cfg.history_features + 1, cfg.modes, cfg.future_frames

    def linear(n_in: int, n_out: int, bias: bool = True) -> int:
        return n_in * n_out + (n_out if bias else 0)

    return (3 * f * h + h + 3 * h * h + h                                     # temporal convolutions
            + linear(h * cfg.history_frames + cfg.attribute_features, h) + linear(h, h)
            + linear(h, h) + linear(h, h, False) + linear(PAIR_FEATURES, h, False) + linear(h, h)
            + linear(3 * h, 2 * h) + linear(2 * h, 2 * h)
            + 2 * linear(2 * h, k * tf * 2) + linear(2 * h, k * tf) + 2 * linear(2 * h, k)
            + (linear(LANE_POINT_FEATURES, h // 2) + linear(h // 2, h) + linear(h + 1, h) if cfg.lanes else 0)
            + (linear(PLAN_STEP_FEATURES * tf + 1, 3 * h, False) if cfg.plan else 0))


class DiPA(nn.Module):
    """forward(batch) -> GMMPrediction in the batch frame, for every agent of the batch;
    forward_scene(scene) -> the same for each instance's target, from a SceneBatch.

    Both run the same three stages: `encode` (each agent's history and size, in its own
    frame), `edges` (each ordered pair of agents) with max reductions to each agent's
    summary and the instance's context, and `decode` (mixtures in each agent's frame)."""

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
        if cfg.lanes:
            self.lane_point = nn.Sequential(nn.Linear(LANE_POINT_FEATURES, h // 2), nn.ReLU(),
                                            nn.Linear(h // 2, h), nn.ReLU())
            # + 1: whether the agent has any lane, so that a masked map reads as "no map"
            self.lane_merge = nn.Sequential(nn.Linear(h + 1, h), nn.ReLU())
        if cfg.plan:
            # the plan's columns of the agent MLP's first layer and of the decoder's (+ 1: the
            # ego's flag), kept apart so that an agent without a plan is computed as without
            # them. Through the encoder the plan reaches the interaction; the decoder's own
            # columns let the mode weights read it directly: with the encoder's alone, a toy
            # where only the plan tells the outcome (the one
            # tests/dipa/model/test_plan_conditioning.py trains on) learnt far more slowly
            n_plan = PLAN_STEP_FEATURES * cfg.future_frames + 1
            self.plan_input = nn.Linear(n_plan, h, bias=False)
            self.plan_decoder = nn.Linear(n_plan, 2 * h, bias=False)
        # First edge layer on concat(e_i, e_j, pair_ij) split into three linear maps: the
        # same function, without materialising the [..., 2H + P] concatenation.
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
        self.register_buffer("feature_scale", HISTORY_SCALE.clone(), persistent=False)
        sizes = torch.tensor([1 / SIZE_SCALE] * 2 + [1.0] * (cfg.attribute_features - 2))  # length, width, types
        self.register_buffer("attribute_scale", sizes, persistent=False)

    def encode(self, local: torch.Tensor, history_mask: torch.Tensor, attributes: torch.Tensor,
               lanes: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
               plan_terms: torch.Tensor | None = None) -> torch.Tensor:
        """Agent encodings [..., H] from own-frame histories [..., Th, F], their masks
        [..., Th] and attributes [..., C] (sizes in m); a map-aware network also reads
        `lanes`: own-frame lane points [..., L, P, 2] (m), widths [..., L] (m), mask [..., L];
        an ego-conditioned one adds `plan_terms` [..., H] (its plan_input of plan_features) to
        the agent MLP's first layer."""
        lead, (th, _) = local.shape[:-2], local.shape[-2:]
        x = torch.cat([local * self.feature_scale, history_mask[..., None].to(local.dtype)], -1)
        x = x.reshape(-1, th, x.shape[-1])                                            # [M, Th, F + 1]
        for layer in self.temporal:
            x = _conv_over_time(x, layer) if isinstance(layer, nn.Conv1d) else layer(x)
        enc = x.transpose(1, 2).reshape(*lead, -1)          # channel-major, as Conv1d's output flattens
        x = self.agent[0](torch.cat([enc, attributes * self.attribute_scale], -1))
        if plan_terms is not None:
            x = x + plan_terms
        for layer in islice(self.agent, 1, None):
            x = layer(x)
        return x + self.encode_lanes(*lanes) if self.cfg.lanes else x

    def encode_lanes(self, points: torch.Tensor, widths: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """[..., H] lane context from own-frame lane pieces: points [..., L, P, 2] (m), widths
        [..., L] (m), mask [..., L]. Directions come from the points (central differences,
        one-sided at the ends); masked pieces change nothing, and an agent with none gets
        the encoding of "no lane"."""
        # only the pieces that exist go through the point MLP: most of a padded batch's are
        # padding (agents or pieces), which would triple its cost; where every piece exists
        # (a busy scene online), the gather and scatter back are skipped
        dense = bool(mask.all())
        seen = None if dense else mask.nonzero(as_tuple=True)
        kept = points if dense else points[seen]                                          # [M, P, 2]
        step = kept.diff(dim=-2)
        direction = torch.cat([step[..., :1, :], step], -2) + torch.cat([step, step[..., -1:, :]], -2)
        direction = direction / torch.linalg.vector_norm(direction, dim=-1, keepdim=True).clamp_min(1e-6)
        width = ((widths if dense else widths[seen]) / SIZE_SCALE)[..., None, None].expand(*kept.shape[:-1], 1)
        x = torch.cat([kept / POS_SCALE, direction, width], -1)                         # [M, P, 5]
        encoded = self.lane_point(x).amax(-2)
        if dense:
            piece = encoded                                                              # [..., L, H]
        else:
            # ReLU outputs are >= 0: zeros for the pieces left out change no maximum over pieces
            piece = points.new_zeros(*mask.shape, self.cfg.hidden).index_put(seen, encoded)
        pooled = piece.amax(-2) if piece.shape[-2] else piece.sum(-2)
        has = mask.any(-1, keepdim=True).to(pooled.dtype)
        return self.lane_merge(torch.cat([pooled, has], -1))

    def plan_features(self, batch: AgentBatch, position: torch.Tensor, heading: torch.Tensor
                      ) -> torch.Tensor | None:
        """[B, A, PLAN_STEP_FEATURES * Tf + 1] the ego's plan as each agent reads it: for every
        other agent the plan (the ego's `future` [B, Tf, 2] and which of its steps are known)
        in that agent's frame, then the ego's flag (1 for the ego); exactly zero in instances
        without a plan (plan_given) and for padding; None where no instance has one. Each
        agent stands at position [B, A, 2] (m) with heading [B, A, 2] (cos, sin) in the batch
        frame."""
        given = plan_given(batch)
        if not bool(given.any()):
            return None
        ego = batch.ego & batch.agent_mask & given[:, None]                               # [B, A]
        plan = (batch.future * ego[..., None, None]).sum(1)                              # [B, Tf, 2]
        known = (batch.future_mask & ego[..., None]).any(1).to(plan.dtype)               # [B, Tf]
        local = to_frame(plan[:, None] - position[:, :, None], heading[..., :1], heading[..., 1:])  # [B, A, Tf, 2]
        others = (given[:, None] & ~ego & batch.agent_mask).to(plan.dtype)[..., None, None]
        steps = known[:, None, :, None] * others                                        # [B, A, Tf, 1]
        return torch.cat([torch.cat([local / POS_SCALE * steps, steps], -1).flatten(-2),
                          ego.to(plan.dtype)[..., None]], -1)

    def edges(self, agent_terms: torch.Tensor, pairs: torch.Tensor) -> torch.Tensor:
        """Edge encodings [..., H] of pairs (i, j) from their agent terms edge_i(e_i) +
        edge_j(e_j) [..., H], a fresh tensor that this call overwrites, and the pair features
        [..., PAIR_FEATURES]. The agent terms come in projected so that each agent is
        projected once, not once per pair."""
        # in place where autograd allows: at a busy junction these are megabytes per call
        x = agent_terms
        x.view(-1, x.shape[-1]).addmm_(pairs.reshape(-1, pairs.shape[-1]), self.edge_pair.weight.t())
        x = torch.relu_(x)
        return torch.relu_(self.edge_out(x))

    def decode(self, e: torch.Tensor, summary: torch.Tensor, context: torch.Tensor, local: torch.Tensor,
               position: torch.Tensor | None, heading: torch.Tensor | None,
               plan: torch.Tensor | None = None) -> GMMPrediction:
        """Mixtures for agents with encodings e and summaries [B, A, H] in instances with
        context [B, H], own-frame histories local [B, A, Th, F], moved into the frame where
        they stand at position [B, A, 2] (m) with heading [B, A, 2] (cos, sin); None for
        both: left in each agent's own frame. An ego-conditioned network's plan features
        [B, A, ...] (plan_features) add to the decoder's first layer."""
        cfg = self.cfg
        b, a, h = e.shape
        # the first layer on concat(e, summary, context) as three maps, the context's once
        # per instance rather than once per agent
        first, w = self.decoder[0], self.decoder[0].weight
        z = (nn.functional.linear(e, w[:, :h], first.bias) + nn.functional.linear(summary, w[:, h:2 * h])
             + nn.functional.linear(context, w[:, 2 * h:])[:, None])
        if plan is not None:
            z = z + self.plan_decoder(plan)
        for layer in islice(self.decoder, 1, None):   # slicing a Sequential builds a module per call
            z = layer(z)
        k, tf = cfg.modes, cfg.future_frames
        cv = local[:, :, -1, None, None, _VX:_VY + 1] * self.horizon_s[:, None]      # [B, A, 1, Tf, 2]
        # Means integrate a residual velocity on top of constant velocity, and standard
        # deviations integrate a non-negative growth rate: paths stay smooth, spreads never
        # shrink with horizon, and one step cannot wander off on its own.
        # the residual velocity comes over VEL_SCALE; its scale and the step's length apply
        # once, to the sum
        residual_v = self.head_means(z).reshape(b, a, k, tf, 2)
        means = torch.add(cv, torch.cumsum(residual_v, -2), alpha=VEL_SCALE * FRAME_DT_S)
        growth = nn.functional.softplus(self.head_scales(z).reshape(b, a, k, tf, 2))
        scales = cfg.sigma_min_m + torch.cumsum(growth, -2) * FRAME_DT_S
        rho = 0.95 * torch.tanh(self.head_rho(z).reshape(b, a, k, tf))
        if position is not None:
            means, scales, rho = agent_frame_to_batch(means, scales, rho, position, heading)
        w_s = torch.softmax(self.head_w_s(z), -1)
        log_w_n = torch.log_softmax(self.head_w_n(z), -1)
        w_n = log_w_n.exp()
        w_o = (1.0 - cfg.k_n) * w_s + cfg.k_n * w_n
        return GMMPrediction(means, scales, rho, w_o, w_s, w_n, log_w_n)

    def forward(self, batch: AgentBatch, targets_only: bool = False, own_frames: bool = False) -> GMMPrediction:
        """Predict every agent, or only agent 0 of each instance (`targets_only`: the
        interaction still sees every agent; decoding the rest is skipped), in the batch frame
        or, with `own_frames`, each agent's mixture in its own frame (see
        `futures_in_own_frames`)."""
        mask = batch.agent_mask
        local, pos, heading = local_history(batch)
        plan = self.plan_features(batch, pos, heading) if self.cfg.plan else None
        e = self.encode(local, batch.history_mask, batch.attributes, own_frame_lanes(batch) if self.cfg.lanes else None,
                        None if plan is None else self.plan_input(plan))
        state = pair_state(pos, batch.history[:, :, -1, _VX:_VY + 1], heading)            # [B, A, 6]
        # padding seen as the other agent of a pair stands for the target (agent 0), as in
        # forward_scene: pair (i, pad) repeats pair (i, 0), which changes no maximum, so the
        # [B, A, A, H] edges need no mask
        real = mask[..., None]
        e_j, state_j = self.edge_j(e), torch.where(real, state, state[:, :1])
        pairs = pair_features(state[:, :, None], state_j[:, None])                       # [B, A, A, P]
        terms = self.edge_i(e)[:, :, None] + torch.where(real, e_j, e_j[:, :1])[:, None]
        edges = self.edges(terms, pairs)                                                 # [B, A, A, H]
        summary, context = _reduce(edges, mask)
        if targets_only:
            e, summary, local, pos, heading = e[:, :1], summary[:, :1], local[:, :1], pos[:, :1], heading[:, :1]
            plan = None if plan is None else plan[:, :1]
        if own_frames:
            return self.decode(e, summary, context, local, None, None, plan)
        return self.decode(e, summary, context, local, pos, heading, plan)

    def forward_scene(self, scene: SceneBatch) -> GMMPrediction:
        """Each instance's target [N, 1, ...] in its own frame (the instance frame), from a
        scene: every agent encoded once, every pair that shares an instance encoded once.
        A scene gives no plan: an ego-conditioned network predicts here as without one."""
        agents, members = scene.agents, scene.members
        # a scene's agents are featurised in their own frames (SceneSet), at the origin and
        # heading along +x: their histories are already what local_history would return,
        # and each target's mixture is already in its instance's frame
        local = agents.history[:, 0]                                                      # [S, Th, F]
        lanes = (agents.lane_points[:, 0], agents.lane_widths[:, 0], agents.lane_mask[:, 0]) if self.cfg.lanes else None
        e = self.encode(local, agents.history_mask[:, 0], agents.attributes[:, 0], lanes)        # [S, H]
        n_agents = e.shape[0]
        # padding stands for the target: it adds only pairs the instance holds anyway (the
        # target with a member, or with itself), which change neither maximum below, so
        # nothing needs masking
        t = members[:, 0]
        filled = torch.where(members >= 0, members, t[:, None])                                 # [N, A]
        code = filled[:, :, None] * n_agents + filled[:, None, :]                              # [N, A, A]
        needed = torch.zeros(n_agents * n_agents, dtype=torch.bool, device=e.device)
        needed[code] = True
        pair = needed.nonzero()[:, 0]
        i, j = pair // n_agents, pair % n_agents
        # world pose and velocity of every agent, gathered once per side of the pairs;
        # positions relative to the scene's first agent, so that float32 keeps centimetres
        # however far the map's origin is
        yaw = agents.yaw.double()
        world_heading = torch.stack([torch.cos(yaw), torch.sin(yaw)], -1)
        vel = from_frame(agents.history[:, 0, -1, _VX:_VY + 1].double(), *world_heading.unbind(-1))  # world m/s
        state = pair_state(agents.origin - agents.origin[:1], vel, world_heading).to(e.dtype)     # [S, 6]
        pairs = pair_features(state.index_select(0, i), state.index_select(0, j))
        # both agent terms of every pair gathered and summed by one kernel (a sum over bags
        # of two rows), without two [U, H] gathers in fresh memory
        projected = torch.cat([self.edge_i(e), self.edge_j(e)])                                  # [2S, H]
        terms = nn.functional.embedding_bag(torch.stack([i, j + n_agents], 1), projected, mode="sum")
        edge = self.edges(terms, pairs)                                                        # [U, H]
        # each instance's pairs gathered from the unique ones: the target's summary is the
        # max over its row, the context the max over the block
        slot = torch.empty(n_agents * n_agents, dtype=torch.long, device=e.device)
        slot[pair] = torch.arange(len(pair), device=e.device)
        block = slot[code]                                                                      # [N, A, A]
        n, a = block.shape[:2]
        # in chunks of instances: a few small blocks stay in cache, one large one is written
        # to fresh memory and read back, which costs 2-3x more
        context = torch.cat([edge.index_select(0, b.reshape(-1)).view(len(b), a * a, -1).amax(1)
                             for b in block.split(_CONTEXT_CHUNK)])                            # [N, H]
        summary = edge.index_select(0, block[:, 0].reshape(-1)).view(n, a, -1).amax(1)        # [N, H]
        return self.decode(e.index_select(0, t)[:, None], summary[:, None], context,
                           local.index_select(0, t)[:, None], None, None)


def _reduce(edges: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Max reductions of edges [B, A, A, H] (non-negative: they leave a ReLU; where j is
    padding, a repeat of j = 0): each agent's summary [B, A, H] (over j; 0 for padding
    agents) and the instance's context [B, H] (over agents)."""
    # amax, not max: no argmax indices to build (3x faster here); the gradients are the
    # same, since a tie for the maximum is a ReLU's zero, whose gradient is zero either way,
    # or a padding repeat of j = 0, whose share of the gradient flows back to j = 0
    summary = edges.amax(2).masked_fill(~mask[..., None], 0.0)
    # summaries are >= 0, so the zeros of padding agents change no instance's maximum (an
    # instance whose summaries are all zero has context zero either way)
    return summary, summary.amax(1)


def _conv_over_time(x: torch.Tensor, conv: nn.Conv1d) -> torch.Tensor:
    """conv applied along time to x [M, T, C] -> [M, T, H]: the same sums as the Conv1d
    (kernel 3, padding 1), as one matrix product over stacked shifts, which on CPU is 3-7x
    faster than the convolution kernel for these short sequences, forward and backward."""
    xp = nn.functional.pad(x, (0, 0, 1, 1))
    shifted = torch.cat([xp[:, :-2], xp[:, 1:-1], xp[:, 2:]], -1)                     # [M, T, 3C]
    weight = conv.weight.permute(0, 2, 1).reshape(conv.out_channels, -1)             # [H, 3C], shift-major
    return nn.functional.linear(shifted, weight, conv.bias)
