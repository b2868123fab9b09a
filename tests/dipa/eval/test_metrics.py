import math

import numpy as np
import pytest
import torch

from dipa.eval import metrics

# Two modes, three steps. gt runs along x at 1 m per step.
GT = np.array([[[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]])
MU = np.array([[
    [[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]],      # 1 m off at every step
    [[1.0, 0.0], [2.0, 0.0], [6.0, 4.0]],      # exact, then 5 m off at the end
]])
W = np.array([[0.25, 0.75]])


@pytest.mark.parametrize("fn, expected", [
    pytest.param(metrics.min_ade, [min(1.0, 5.0 / 3)], id="minADE-mode0-1m"),
    pytest.param(metrics.min_fde, [1.0], id="minFDE-mode0-1m"),
])
def test_displacement_metrics(fn, expected):
    np.testing.assert_allclose(fn(MU, GT), expected)


def test_displacement_metrics_keep_torch_type():
    out = metrics.min_ade(torch.tensor(MU), torch.tensor(GT))
    assert isinstance(out, torch.Tensor)
    assert float(out) == pytest.approx(1.0)


@pytest.mark.parametrize("threshold, expected", [
    pytest.param(2.0, 0.0, id="1m-error-is-a-hit-at-2m"),
    pytest.param(0.5, 1.0, id="1m-error-is-a-miss-at-0.5m"),
])
def test_miss_rate(threshold, expected):
    assert metrics.miss_rate(MU, GT, threshold=threshold) == expected


def test_pred_rms_uses_most_probable_mode():
    # argmax W is mode 1: errors 0, 0, 5 m
    np.testing.assert_allclose(metrics.pred_rms(MU, W, GT), [0.0, 0.0, 5.0])


def test_pred_rms_is_rms_over_instances():
    gt = np.zeros((2, 1, 2))
    mu = np.array([[[[3.0, 0.0]]], [[[0.0, 4.0]]]])
    w = np.ones((2, 1))
    np.testing.assert_allclose(metrics.pred_rms(mu, w, gt), [math.sqrt((9 + 16) / 2)])


def test_brier_min_fde_adds_squared_complement_of_best_mode_weight():
    # endpoint-best is mode 0 (1 m) with weight 0.25: 1 + 0.75^2
    np.testing.assert_allclose(metrics.brier_min_fde(MU, W, GT), [1.0 + 0.75**2])


def test_nll_single_isotropic_normal_by_hand():
    # N(x; mu, sigma=1) at 1 m off-centre: density exp(-0.5) / (2 pi)
    mu = np.zeros((1, 1, 1, 2))
    sigma = np.ones((1, 1, 1, 2))
    rho = np.zeros((1, 1, 1))
    gt = np.array([[[1.0, 0.0]]])
    expected = math.log(2 * math.pi) + 0.5
    np.testing.assert_allclose(metrics.nll(mu, sigma, rho, np.ones((1, 1)), gt), [expected])


@pytest.mark.parametrize("thresholded, expected", [
    pytest.param(True, metrics.NLL_MIN, id="capped-at-sigma-0.1m"),
    pytest.param(False, math.log(2 * math.pi * 1e-6), id="raw-sigma-1mm"),
])
def test_nll_threshold_caps_density(thresholded, expected):
    mu = np.zeros((1, 1, 1, 2))
    sigma = np.full((1, 1, 1, 2), 1e-3)
    gt = np.zeros((1, 1, 2))
    out = metrics.nll(mu, sigma, np.zeros((1, 1, 1)), np.ones((1, 1)), gt, thresholded=thresholded)
    np.testing.assert_allclose(out, [expected], rtol=1e-9)
    assert pytest.approx(-2.767, abs=1e-3) == metrics.NLL_MIN


def test_nll_matches_torch_distributions_oracle():
    g = torch.Generator().manual_seed(0)
    n, k, t = 7, 3, 5
    mu = torch.randn(n, k, t, 2, generator=g, dtype=torch.float64)
    sigma = torch.rand(n, k, t, 2, generator=g, dtype=torch.float64) + 0.3
    rho = torch.rand(n, k, t, generator=g, dtype=torch.float64) * 1.6 - 0.8
    w = torch.softmax(torch.randn(n, k, generator=g, dtype=torch.float64), -1)
    gt = torch.randn(n, t, 2, generator=g, dtype=torch.float64)
    sx, sy = sigma[..., 0], sigma[..., 1]
    cov = torch.stack([torch.stack([sx**2, rho * sx * sy], -1), torch.stack([rho * sx * sy, sy**2], -1)], -2)
    comp = torch.distributions.MultivariateNormal(mu.permute(0, 2, 1, 3), cov.permute(0, 2, 1, 3, 4))
    mix = torch.distributions.MixtureSameFamily(
        torch.distributions.Categorical(w[:, None].expand(n, t, k)), comp)
    oracle = -mix.log_prob(gt).mean(0)
    torch.testing.assert_close(metrics.nll(mu, sigma, rho, w, gt, thresholded=False), oracle)


def test_nll_mask_averages_only_known_steps():
    mu = np.zeros((2, 1, 2, 2))
    sigma = np.ones((2, 1, 2, 2))
    gt = np.array([[[0.0, 0.0], [0.0, 0.0]], [[1.0, 0.0], [9.0, 9.0]]])
    mask = np.array([[True, True], [True, False]])
    out = metrics.nll(mu, sigma, np.zeros((2, 1, 2)), np.ones((2, 1)), gt, mask=mask)
    base = math.log(2 * math.pi)
    np.testing.assert_allclose(out, [base + 0.25, base])


@pytest.mark.parametrize("err, speed, missed", [
    pytest.param([0.9, 0.0], 1.0, 0.0, id="0.9m-long-slow-hit"),
    pytest.param([1.5, 0.0], 1.0, 1.0, id="1.5m-long-slow-miss"),
    pytest.param([1.5, 0.0], 20.0, 0.0, id="1.5m-long-fast-hit"),
    pytest.param([0.0, 1.2], 20.0, 1.0, id="1.2m-lateral-miss"),
])
def test_interpret_miss_rule(err, speed, missed):
    gt = np.zeros((1, 1, 2))
    mu = np.array(err, dtype=float).reshape(1, 1, 1, 2)
    assert metrics.miss_rate_interpret(mu, gt, np.zeros(1), np.array([speed])) == missed


def test_a_nan_prediction_is_a_miss_never_a_hit():
    import torch

    from dipa.eval.metrics import miss_rate, missed_interpret

    gt = torch.zeros(2, 3, 2)
    mu = torch.zeros(2, 1, 3, 2)
    mu[1] = float("nan")                        # instance 1 predicted NaN, instance 0 exactly right
    assert miss_rate(mu, gt) == 0.5
    assert missed_interpret(mu, gt, torch.zeros(2), torch.zeros(2)).tolist() == [False, True]
