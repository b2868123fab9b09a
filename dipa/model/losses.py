"""The paper's training regime (eqs. 1-6): training mode weights W_r = (1 - k_r) W_c + k_r W_p,
L_spatial for mu and Sigma, L_MSE for W_s (normalised per instance unless
`cfg.normalise_mse` is off), L_DIST (+ KL(W_r || W_n)) for W_n; and the
`standard-nll` ablation. Each loss sees only what it may train: the others are detached.
MFP-general trains by EM over its modes instead (mfp_loss). A map-aware network may add an
off-road term (offroad_loss) on W_n, an auxiliary loss outside the paper's regime.

Shapes: mu, sigma [B, A, K, T, 2], rho [B, A, K, T], weights [B, A, K], gt [B, A, T, 2],
mask [B, A, T]. Losses are averaged over agents with at least one known future step.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dipa.data.batch import AgentBatch
from dipa.data.lane_context import LANE_LOOKAHEAD_S, LANE_RADIUS_M, LANES_PER_AGENT
from dipa.data.lanes import OFFROAD_MARGIN_M
from dipa.eval.metrics import component_log_density, squared_norm
from dipa.model.config import MFP_VARIANT, DiPAConfig
from dipa.model.network import futures_in_own_frames, own_frame_lanes, own_frame_velocity
from dipa.prediction import GMMPrediction

# Below (10 cm)^2 of mean squared error an instance is already fitted; the floor keeps
# the normalised L_MSE from amplifying rounding noise there.
MSE_SCALE_FLOOR_M2 = 0.01
# The off-road term checks every OFFROAD_STRIDE-th future step, the last included: mean
# paths are smooth over 0.5 s, and the distances from every point to every lane segment
# are the term's whole cost.
OFFROAD_STRIDE = 5


@dataclass
class LossTerms:
    total: torch.Tensor
    spatial: torch.Tensor
    mse: torch.Tensor
    dist: torch.Tensor
    offroad: torch.Tensor

    NAMES = ("total", "spatial", "mse", "dist", "offroad")


def closest_mode_weights(mu: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """W_c [B, A, K]: one-hot on the mode with the least mean displacement over known steps."""
    m = mask.to(mu.dtype)[..., None, :]
    disp = squared_norm(mu - gt[..., None, :, :]).sqrt()
    mean_disp = (disp * m).sum(-1) / m.sum(-1).clamp_min(1.0)
    return torch.nn.functional.one_hot(mean_disp.argmin(-1), mu.shape[-3]).to(mu.dtype)


def posterior_mode_weights(log_n: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """W_p [B, A, K]: the per-step posterior N_m / sum_i N_i averaged over known steps."""
    post = torch.softmax(log_n, dim=-2)
    m = mask.to(post.dtype)[..., None, :]
    return (post * m).sum(-1) / m.sum(-1).clamp_min(1.0)


def _mixture_nll(log_n: torch.Tensor, log_weights: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """[B, A] -1/T sum_t ln sum_m W_m N_mt over known steps, from ln W [B, A, K] (-inf allowed
    for modes of weight 0)."""
    log_mix = torch.logsumexp(log_n + log_weights[..., None], dim=-2)
    m = mask.to(log_mix.dtype)
    return -(log_mix * m).sum(-1) / m.sum(-1).clamp_min(1.0)


def batch_loss(net: torch.nn.Module, batch: AgentBatch, cfg: DiPAConfig, offroad_weight: float = 0.0) -> LossTerms:
    """`dipa_loss` of the DiPA network `net` (or its distributed wrapper) on a batch, in
    each agent's own frame, plus for a map-aware network `offroad_loss` times
    `offroad_weight`. The loss is the same in every frame, since densities and distances do
    not change under a rotation and shift, but the move of each mixture into the batch
    frame is a sizeable share of a training step, and its clamps are not needed.
    MFP-general trains on each instance's target, in its frame (the batch frame)."""
    # the ego's future is never a target: it is the plan an ego-conditioned network reads,
    # and in an intervention branch a plan the ego was held to, not how it drives
    mask = batch.future_mask & ~batch.ego[..., None]
    if cfg.variant == MFP_VARIANT:
        return mfp_loss(net(batch, targets_only=True), batch.future[:, :1], mask[:, :1])
    pred, gt = net(batch, own_frames=True), futures_in_own_frames(batch)
    terms = dipa_loss(pred, gt, mask, cfg)
    if not (offroad_weight and cfg.lanes):
        return terms
    off = offroad_loss(pred, gt, mask, own_frame_velocity(batch), *own_frame_lanes(batch))
    return LossTerms(total=terms.total + offroad_weight * off, spatial=terms.spatial, mse=terms.mse,
                     dist=terms.dist, offroad=off)


@torch.no_grad()
def offroad_excess(points: torch.Tensor, anchor: torch.Tensor, lane_points: torch.Tensor, lane_widths: torch.Tensor,
                   lane_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """How far points lie beyond the edges of their agent's lanes, and how far inside the
    region where every lane is known.

    points [M, N, 2], the agent's lane_anchor [M, 2] and lane_points [M, L, P, 2] in agent
    m's own frame (m), lane_widths and lane_mask [M, L]. Returns beyond [M, N] (m): the
    distance beyond half its width to the nearest lane, 0 on a lane; and slack [M, N] (m):
    a point is off the road by more than a margin m where beyond > m and slack > m. The
    pieces are the nearest to the anchor, so any piece nearer to it than the farthest one
    held, r, is held (r = LANE_RADIUS_M when fewer than LANES_PER_AGENT were found): a
    lane within half the widest held width h plus m of a point q passes within
    |q - anchor| + h + m of the anchor, and is held if that is less than r. slack =
    r - |q - anchor| - h; farther points are unknown, not off the road (slack -inf for an
    agent without lanes)."""
    a = lane_points[:, :, :-1]
    ab = lane_points[:, :, 1:] - a                                                   # [M, L, S, 2]
    inv_len2 = 1.0 / (ab * ab).sum(-1).clamp_min(1e-12)

    def distances(q: torch.Tensor) -> torch.Tensor:
        """[M, Q, L] distance from q [M, Q, 2] to each piece's polyline, inf for padded pieces."""
        ap = q[:, :, None, None] - a[:, None]                                        # [M, Q, L, S, 2]
        t = ((ap * ab[:, None]).sum(-1) * inv_len2[:, None]).clamp(0.0, 1.0)
        gap = ap - t[..., None] * ab[:, None]
        return (gap * gap).sum(-1).amin(-1).sqrt().masked_fill(~lane_mask[:, None], torch.inf)

    half = lane_widths.masked_fill(~lane_mask, 0.0).amax(-1) / 2                                  # [M]
    held = distances(anchor[:, None])[:, 0].masked_fill(~lane_mask, 0.0).amax(-1)
    radius = torch.where(lane_mask.sum(-1) >= LANES_PER_AGENT, held, torch.full_like(held, LANE_RADIUS_M))
    radius = radius.masked_fill(~lane_mask.any(-1), -torch.inf)
    beyond = (distances(points) - lane_widths[:, None] / 2).amin(-1).clamp_min(0.0)
    slack = radius[:, None] - (points - anchor[:, None]).norm(dim=-1) - half[:, None]
    return beyond.nan_to_num(0.0, posinf=0.0), slack


def offroad_loss(pred: GMMPrediction, gt: torch.Tensor, mask: torch.Tensor, velocity: torch.Tensor,
                 lane_points: torch.Tensor, lane_widths: torch.Tensor, lane_mask: torch.Tensor) -> torch.Tensor:
    """The off-road term: the mean over the instances' targets of the weight W_n a target
    gives the modes whose mean path leaves its lanes by more than the off-road rate's
    OFFROAD_MARGIN_M at a point where those lanes are known (offroad_excess), checked every
    OFFROAD_STRIDE-th step. Only W_n learns from it (the paths are held constant): the
    off-road rate counts W_o = k_n W_n + (1 - k_n) W_s, and W_s stays L_MSE's nearest-mode
    weight. A term on the means themselves (their distance beyond the lanes) made every
    mode stand still on SUMO's narrow lanes, where a path that does not move is always on
    the road. Only targets whose own recorded future stays within the lanes plus that
    margin count: where the recording leaves the mapped road, the map misses a lane or the
    driver cut across, and the term would fight the data. Every agent is the target of an
    instance of its own, so the targets alone reach them all, at a tenth of the cost of
    every agent of every instance.

    pred in each agent's own frame (means [B, A, K, T, 2], weights_n [B, A, K]); gt [B, A, T,
    2], velocity at t0 [B, A, 2] (m/s) and the lanes ([B, A, L, P, 2], [B, A, L]) in the same
    frames, mask [B, A, T]."""
    mu = pred.means[:, 0].detach()
    steps = torch.arange(mu.shape[-2] - 1, -1, -OFFROAD_STRIDE, device=mu.device).flip(0)
    lanes = LANE_LOOKAHEAD_S * velocity[:, 0], lane_points[:, 0], lane_widths[:, 0], lane_mask[:, 0]
    seen = mask[:, 0, steps]
    real, real_slack = offroad_excess(gt[:, 0, steps], *lanes)
    stays = seen.any(-1) & lane_mask[:, 0].any(-1) & ~((real > OFFROAD_MARGIN_M) & (real_slack > OFFROAD_MARGIN_M)
                                                         & seen).any(-1)                                     # [B]
    b, k, s = mu.shape[0], mu.shape[1], len(steps)
    beyond, slack = offroad_excess(mu[:, :, steps].reshape(b, k * s, 2), *lanes)                            # [B, K * S]
    leaves = ((beyond > OFFROAD_MARGIN_M) & (slack > OFFROAD_MARGIN_M)).reshape(b, k, s).any(-1)
    return (pred.weights_n[:, 0] * (leaves & stays[:, None])).sum() / stays.sum().clamp_min(1)


def dipa_loss(pred: GMMPrediction, gt: torch.Tensor, mask: torch.Tensor, cfg: DiPAConfig) -> LossTerms:
    """The loss of `cfg.variant` for a batch; see the module docstring."""
    agents = mask.any(-1)
    n_agents = agents.sum().clamp_min(1)
    mu, sigma, rho = pred.means, pred.scales, pred.rho
    log_n = component_log_density(mu, sigma, rho, gt)                             # [B, A, K, T]
    log_n_fixed = log_n.detach()     # the density of the detached parameters, without computing it twice
    m = mask.to(mu.dtype)
    # ln W_n exact from the network's log_softmax; other predictors give only W_n
    log_w_n = pred.log_weights_n if pred.log_weights_n is not None else torch.log(pred.weights_n)

    # L_MSE: W_s learns which mode is nearest; mu is held constant.
    sq = squared_norm(mu.detach() - gt[..., None, :, :])
    mse_per_mode = (sq * m[..., None, :]).sum(-1) / m.sum(-1).clamp_min(1.0)[..., None]
    if cfg.normalise_mse:
        # In m^2 the term's gradient grows with the square of the error and, through the
        # shared trunk, drowned the other losses: training then hinged on float rounding.
        # Dividing by the instance's mean over modes keeps its minimiser (all weight on
        # the nearest mode) and makes it scale-free.
        mse_per_mode = mse_per_mode / mse_per_mode.mean(-1, keepdim=True).clamp_min(MSE_SCALE_FLOOR_M2)
    l_mse = (pred.weights_s * mse_per_mode).sum(-1)

    if cfg.variant == "standard-nll":
        l_spatial = _mixture_nll(log_n, log_w_n, mask)    # trains mu, Sigma and W_n together
        l_dist = torch.zeros_like(l_spatial)
    else:
        k_r = cfg.training_k_r
        w_c = closest_mode_weights(mu.detach(), gt, mask)
        w_p = posterior_mode_weights(log_n_fixed, mask)
        w_r = ((1.0 - k_r) * w_c + k_r * w_p).detach()
        l_spatial = _mixture_nll(log_n, torch.log(w_r), mask)
        kl = (torch.xlogy(w_r, w_r) - w_r * log_w_n).sum(-1)    # xlogy: 0 ln 0 = 0 for modes W_r leaves out
        l_dist = _mixture_nll(log_n_fixed, log_w_n, mask) + kl

    def mean(v: torch.Tensor) -> torch.Tensor:
        return (v * agents).sum() / n_agents

    spatial, mse, dist = mean(l_spatial), mean(l_mse), mean(l_dist)
    return LossTerms(total=spatial + mse + dist, spatial=spatial, mse=mse, dist=dist, offroad=torch.zeros_like(dist))


def mfp_loss(pred: GMMPrediction, gt: torch.Tensor, mask: torch.Tensor) -> LossTerms:
    """MFP's EM over its K modes. E-step: the posterior over modes q(z) proportional to
    p(z | x) prod_t N(y_t | z), held constant; M-step: minimise -sum_z q(z) ln N(y | z) per
    known step (`spatial`) and the prior's cross-entropy to q, -sum_z q(z) ln p(z | x)
    (`dist`); `mse` is zero. Shapes as dipa_loss's."""
    agents = mask.any(-1)
    n_agents = agents.sum().clamp_min(1)
    m = mask.to(pred.means.dtype)
    log_n = component_log_density(pred.means, pred.scales, pred.rho, gt)                # [B, A, K, T]
    path_log_n = (log_n * m[..., None, :]).sum(-1)                                      # [B, A, K]
    log_prior = pred.log_weights_n if pred.log_weights_n is not None else torch.log(pred.weights_n)
    posterior = torch.softmax(log_prior.detach() + path_log_n.detach(), -1)
    steps = m.sum(-1).clamp_min(1.0)
    spatial = -(posterior * path_log_n).sum(-1) / steps
    dist = -(posterior * log_prior).sum(-1)

    def mean(v: torch.Tensor) -> torch.Tensor:
        return (v * agents).sum() / n_agents

    zero = spatial.new_zeros(())
    return LossTerms(total=mean(spatial) + mean(dist), spatial=mean(spatial), mse=zero, dist=mean(dist), offroad=zero)
