import math
from dataclasses import replace

import pytest
import torch

from dipa.data.lane_context import LANES_PER_AGENT
from dipa.eval.metrics import component_log_density
from dipa.model.config import DiPAConfig
from dipa.model.losses import (
    batch_loss,
    closest_mode_weights,
    dipa_loss,
    offroad_excess,
    offroad_loss,
    posterior_mode_weights,
)
from dipa.prediction import GMMPrediction
from tests.dipa.model.helpers import random_batch, small_model

HEADS = ("head_means", "head_scales", "head_rho", "head_w_s", "head_w_n")


def head_grads(model, term: str) -> dict[str, bool]:
    batch = random_batch()
    model.zero_grad()
    getattr(batch_loss(model, batch, model.cfg), term).backward()
    return {h: getattr(model, h).weight.grad is not None and bool(getattr(model, h).weight.grad.abs().sum() > 0)
            for h in HEADS}


@pytest.mark.parametrize("term, trained", [
    pytest.param("spatial", {"head_means", "head_scales", "head_rho"}, id="L_spatial-trains-mu-sigma"),
    pytest.param("mse", {"head_w_s"}, id="L_MSE-trains-W_s-only"),
    pytest.param("dist", {"head_w_n"}, id="L_DIST-trains-W_n-only"),
])
def test_gradients_reach_only_what_each_loss_may_train(term, trained):
    grads = head_grads(small_model(), term)
    assert {h for h, g in grads.items() if g} == trained


@pytest.mark.parametrize("variant", ["dipa", "standard-nll"])
def test_the_training_loss_in_own_frames_is_the_loss_in_the_batch_frame(variant):
    # agents heading every way (random_batch): a wrong rotation of the futures, or of the
    # mixtures, changes every term
    model = small_model(variant)
    batch = random_batch(a=6)
    own = batch_loss(model, batch, model.cfg)
    in_batch_frame = dipa_loss(model(batch), batch.future, batch.future_mask, model.cfg)
    for term in ("total", "spatial", "mse", "dist"):
        torch.testing.assert_close(getattr(own, term), getattr(in_batch_frame, term), atol=1e-4, rtol=1e-5)


def test_standard_nll_trains_weights_through_the_spatial_loss():
    grads = head_grads(small_model("standard-nll"), "spatial")
    assert {h for h, g in grads.items() if g} == {"head_means", "head_scales", "head_rho", "head_w_n"}


def test_closest_mode_is_one_hot_on_least_mean_displacement():
    gt = torch.zeros(1, 1, 2, 2)
    mu = torch.tensor([[[[[3.0, 0.0], [3.0, 0.0]],        # mean displacement 3
                         [[1.0, 0.0], [4.0, 0.0]],        # 2.5
                         [[0.0, 0.0], [10.0, 0.0]]]]])    # 5, though exact at step 1
    mask = torch.ones(1, 1, 2, dtype=torch.bool)
    torch.testing.assert_close(closest_mode_weights(mu, gt, mask), torch.tensor([[[0.0, 1.0, 0.0]]]))


def test_posterior_weights_average_per_step_posteriors():
    # two unit-variance modes; x at 0; mode 0 at 0 for both steps, mode 1 at 0 then at 2
    mu = torch.tensor([[[[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [2.0, 0.0]]]]])
    sigma = torch.ones_like(mu)
    log_n = component_log_density(mu, sigma, torch.zeros(1, 1, 2, 2), torch.zeros(1, 1, 2, 2))
    w_p = posterior_mode_weights(log_n, torch.ones(1, 1, 2, dtype=torch.bool))
    p_step2 = 1.0 / (1.0 + math.exp(-2.0))                 # N(0)/(N(0)+N(2)) for unit variance
    torch.testing.assert_close(w_p, torch.tensor([[[(0.5 + p_step2) / 2, (0.5 + 1 - p_step2) / 2]]]))


@pytest.mark.parametrize("variant, k_r", [("dipa", 0.5), ("closest-mode", 0.0), ("posterior", 1.0)],
                         ids=["dipa-0.5", "closest-mode-0", "posterior-1"])
def test_variants_fix_k_r(variant, k_r):
    assert DiPAConfig(variant=variant).training_k_r == k_r


def test_masked_future_steps_do_not_count():
    model = small_model()
    batch = random_batch()
    pred = model(batch)
    mask = batch.future_mask.clone()
    mask[..., 15:] = False
    noisy = batch.future.clone()
    noisy[..., 15:, :] += 1000.0
    a = dipa_loss(pred, batch.future, mask, model.cfg).total
    b = dipa_loss(pred, noisy, mask, model.cfg).total
    torch.testing.assert_close(a, b)


def _one_agent_prediction(mu: torch.Tensor, w_s: torch.Tensor):
    from dipa.prediction import GMMPrediction

    sigma, rho = torch.ones_like(mu), torch.zeros(mu.shape[:-1])
    return GMMPrediction(mu, sigma, rho, w_s, w_s, w_s)


@pytest.mark.parametrize("normalise, expected", [
    # modes at mean squared errors 1 and 9 m^2 (distances 1 and 3 m at both steps), W_s = (0.25, 0.75)
    pytest.param(False, 0.25 * 1 + 0.75 * 9, id="raw-m2"),
    pytest.param(True, (0.25 * 1 + 0.75 * 9) / 5, id="divided-by-mean-over-modes"),
])
def test_l_mse_by_hand(normalise, expected):
    mu = torch.tensor([[[[[1.0, 0.0], [1.0, 0.0]], [[3.0, 0.0], [3.0, 0.0]]]]])      # [1, 1, 2, 2, 2]
    w_s = torch.tensor([[[0.25, 0.75]]], requires_grad=True)
    gt, mask = torch.zeros(1, 1, 2, 2), torch.ones(1, 1, 2, dtype=torch.bool)
    terms = dipa_loss(_one_agent_prediction(mu, w_s), gt, mask, DiPAConfig(modes=2, normalise_mse=normalise))
    assert terms.mse.item() == pytest.approx(expected)


def test_normalised_l_mse_gradient_does_not_grow_with_the_error_scale():
    """The same mode ranking at 10x the distances gives the same weight gradient."""
    gt, mask = torch.zeros(1, 1, 2, 2), torch.ones(1, 1, 2, dtype=torch.bool)
    grads = []
    for scale in (1.0, 10.0):
        mu = scale * torch.tensor([[[[[1.0, 0.0], [1.0, 0.0]], [[3.0, 0.0], [3.0, 0.0]]]]])
        w_s = torch.tensor([[[0.25, 0.75]]], requires_grad=True)
        dipa_loss(_one_agent_prediction(mu, w_s), gt, mask, DiPAConfig(modes=2)).mse.backward()
        grads.append(w_s.grad)
    torch.testing.assert_close(grads[0], grads[1])


def test_l_dist_stays_exact_and_trains_a_mode_whose_weight_underflows():
    """W_n = softmax(0, -120): in float32 the second weight is exactly 0. The ground truth
    sits on that mode, so W_r puts all weight on it: KL(W_r || W_n) is 120 nats, and the
    logits must get a gradient that raises it (a clamped ln W_n gave 27.6 and none)."""
    from dipa.prediction import GMMPrediction

    mu = torch.tensor([[[[[5.0, 0.0], [5.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]]]]])        # mode 1 on the truth
    logits = torch.tensor([[[0.0, -120.0]]], requires_grad=True)
    log_w_n = torch.log_softmax(logits, -1)
    w_n = log_w_n.exp()
    assert w_n[0, 0, 1].item() == 0.0
    w_s = torch.tensor([[[0.5, 0.5]]])
    pred = GMMPrediction(mu, torch.ones_like(mu), torch.zeros(mu.shape[:-1]), w_n, w_s, w_n, log_w_n)
    gt, mask = torch.zeros(1, 1, 2, 2), torch.ones(1, 1, 2, dtype=torch.bool)
    cfg = DiPAConfig(modes=2, variant="closest-mode")  # W_r = W_c: one-hot on the closest mode
    dist = dipa_loss(pred, gt, mask, cfg).dist
    assert math.isfinite(dist.item()) and dist.item() > 120.0
    dist.backward()
    assert logits.grad[0, 0, 1].item() < -0.99          # descending the loss raises the suppressed mode


def straight_lane(pieces: int = 2, width: float = 4.0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One agent's lane pieces along +x from the origin, 8 points 2 m apart each: [1, L, 8, 2],
    widths and mask [1, L]."""
    points = torch.zeros(1, pieces, 8, 2, dtype=torch.float64)
    for i in range(pieces):
        points[0, i, :, 0] = 14.0 * i + 2.0 * torch.arange(8)
    return points, torch.full((1, pieces), width, dtype=torch.float64), torch.ones(1, pieces, dtype=torch.bool)


NO_ANCHOR = torch.zeros(1, 2, dtype=torch.float64)


@pytest.mark.parametrize("point, excess, known", [
    pytest.param((5.0, 1.0), 0.0, True, id="inside-the-lane"),
    pytest.param((5.0, 2.4), 0.4, True, id="0.4-m-beyond-the-lane's-edge"),
    pytest.param((5.0, 3.5), 1.5, True, id="1.5-m-beyond-the-lane's-edge"),
    pytest.param((-3.0, 0.0), 1.0, True, id="behind-the-lane's-start"),
    pytest.param((38.0, 0.0), 8.0, False, id="10-m-past-the-end-beyond-40-m-less-the-reach-unknown"),
])
def test_offroad_excess_by_hand_with_fewer_pieces_than_held(point, excess, known):
    # two pieces, fewer than LANES_PER_AGENT: every piece within 40 m of the anchor is
    # held, so a point is known while |q| + 2 < 40
    got, slack = offroad_excess(torch.tensor([[point]], dtype=torch.float64), NO_ANCHOR, *straight_lane())
    assert float(got[0, 0]) == pytest.approx(excess)
    assert bool(slack[0, 0] > 0) is known


@pytest.mark.parametrize("anchor, known", [
    # the farthest held piece starts at 154 m: known while |q| + 2 < 154
    pytest.param((0.0, 0.0), [True, False, True, False], id="anchor-at-the-agent"),
    # the farthest held piece from (100, 0) is the first, 86 m away: known while |q - c| + 2 < 86
    pytest.param((100.0, 0.0), [True, True, False, True], id="anchor-100-m-ahead"),
])
def test_offroad_excess_knows_only_what_the_farthest_held_piece_covers(anchor, known):
    points, widths, mask = straight_lane(LANES_PER_AGENT)
    q = torch.tensor([[[100.0, 10.0], [152.0, 10.0], [-10.0, 10.0], [180.0, 10.0]]], dtype=torch.float64)
    excess, slack = offroad_excess(q, torch.tensor([anchor], dtype=torch.float64), points, widths, mask)
    # 10 m beside the lane, 10 m beside and behind its start, 10 m beside and 12 m past its end
    expected = [10.0 - 2.0, 10.0 - 2.0, 200 ** 0.5 - 2.0, 244 ** 0.5 - 2.0]
    torch.testing.assert_close(excess, torch.tensor([expected], dtype=torch.float64))
    assert (slack > 0).tolist() == [known]


def offroad_case(mode_y: tuple[float, ...], future_y: float) -> tuple:
    """One instance, its target on the straight lane (two pieces, 4 m wide): three modes of
    weights 0.5, 0.3 and 0.2 driving along x at the given lateral offsets, the recorded
    future at future_y; 30 steps of 0.5 m."""
    x = 0.5 * torch.arange(1, 31, dtype=torch.float64)
    mu = torch.stack([torch.stack([x, torch.full_like(x, y)], -1) for y in mode_y])[None, None]   # [1, 1, K, 30, 2]
    weights = torch.tensor([[[0.5, 0.3, 0.2]]], dtype=torch.float64)
    pred = GMMPrediction(mu, torch.ones_like(mu), torch.zeros_like(mu[..., 0]), weights, weights, weights)
    gt = torch.stack([x, torch.full_like(x, future_y)], -1)[None, None]
    points, widths, mask = straight_lane()
    return (pred, gt, torch.ones(1, 1, 30, dtype=torch.bool), torch.zeros(1, 1, 2, dtype=torch.float64),
            points[:, None], widths[:, None], mask[:, None])


@pytest.mark.parametrize("mode_y, future_y, loss", [
    pytest.param((0.0, 0.0, 0.0), 0.0, 0.0, id="every-mode-on-the-road"),
    # the second mode 1 m beyond the lane's edge, beyond the metric's 0.5 m margin: its weight
    pytest.param((0.0, 3.0, 0.0), 0.0, 0.3, id="one-mode-1-m-off-counts-its-weight"),
    pytest.param((0.0, 3.0, 3.0), 0.0, 0.5, id="two-modes-off"),
    pytest.param((0.0, 2.4, 0.0), 0.0, 0.0, id="0.4-m-beyond-the-edge-within-the-margin"),
    pytest.param((0.0, 3.0, 0.0), 3.0, 0.0, id="a-future-beyond-the-margin-is-left-out"),
    pytest.param((0.0, 3.0, 0.0), 2.4, 0.3, id="a-future-within-the-margin-counts"),
    # 30 m aside: every lane within 40 m of the anchor is held, so none passes there
    pytest.param((0.0, 0.0, 30.0), 0.0, 0.2, id="a-mode-30-m-aside-is-off-the-road"),
    pytest.param((0.0, 0.0, 45.0), 0.0, 0.0, id="a-mode-beyond-the-40-m-radius-is-unknown-not-off"),
])
def test_offroad_loss_by_hand(mode_y, future_y, loss):
    assert float(offroad_loss(*offroad_case(mode_y, future_y))) == pytest.approx(loss)


def standing_on_a_line(batch):
    """The batch with each target standing still at its last position, its only lane piece a
    lane 1 m wide through it along its heading: an untrained network's means, metres away,
    leave that road where the recorded future does not."""
    last = batch.history[:, 0, -1]
    pos, heading = last[:, :2], last[:, 2:4]
    future, lane_points = batch.future.clone(), batch.lane_points.clone()
    future[:, 0] = pos[:, None]
    lane_points[:, 0, 0] = pos[:, None] + torch.linspace(-7.0, 7.0, 8)[:, None] * heading[:, None]
    lane_mask = batch.lane_mask.clone()
    lane_mask[:, 0] = torch.arange(lane_mask.shape[-1]) == 0
    widths = batch.lane_widths.clone()
    widths[:, 0] = 1.0
    return replace(batch, future=future, lane_points=lane_points, lane_mask=lane_mask, lane_widths=widths)


def test_the_offroad_term_trains_w_n_of_a_map_aware_network_only():
    batch = standing_on_a_line(random_batch(lanes=4))
    model = small_model(lanes=True)
    terms = batch_loss(model, batch, model.cfg, offroad_weight=2.0)
    assert float(terms.offroad.detach()) > 0
    torch.testing.assert_close(terms.total, terms.spatial + terms.mse + terms.dist + 2.0 * terms.offroad)
    model.zero_grad()
    terms.offroad.backward()
    trained = {h for h in HEADS if getattr(model, h).weight.grad is not None
               and bool(getattr(model, h).weight.grad.abs().sum() > 0)}
    assert trained == {"head_w_n"}
    free = small_model()
    assert float(batch_loss(free, batch, free.cfg, offroad_weight=2.0).offroad) == 0.0
