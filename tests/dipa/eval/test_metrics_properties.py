"""Property tests of the metrics on arbitrary finite predictions and ground truth."""

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dipa.eval import metrics


def sample(seed: int, n: int = 4, k: int = 3, t: int = 6, scale: float = 10.0):
    g = torch.Generator().manual_seed(seed)
    mu = torch.randn(n, k, t, 2, generator=g, dtype=torch.float64) * scale
    sigma = torch.rand(n, k, t, 2, generator=g, dtype=torch.float64) * 3 + 1e-3
    rho = torch.rand(n, k, t, generator=g, dtype=torch.float64) * 1.98 - 0.99
    w = torch.softmax(torch.randn(n, k, generator=g, dtype=torch.float64) * 3, -1)
    gt = torch.randn(n, t, 2, generator=g, dtype=torch.float64) * scale
    return mu, sigma, rho, w, gt


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**20), scale=st.sampled_from([1e-3, 1.0, 1e3]))
def test_displacement_metrics_are_bounded_by_each_mode(seed, scale):
    mu, _, _, _, gt = sample(seed, scale=scale)
    fde = metrics.min_fde(mu, gt)
    ade = metrics.min_ade(mu, gt)
    per_mode_fde = torch.linalg.vector_norm(mu[:, :, -1] - gt[:, None, -1], dim=-1)
    per_mode_ade = torch.linalg.vector_norm(mu - gt[:, None], dim=-1).mean(-1)
    assert (fde >= 0).all() and (ade >= 0).all()
    torch.testing.assert_close(fde, per_mode_fde.min(-1).values)
    torch.testing.assert_close(ade, per_mode_ade.min(-1).values)
    assert 0.0 <= metrics.miss_rate(mu, gt) <= 1.0


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**20), shift=st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4)))
def test_nll_is_finite_capped_and_unchanged_by_shifting_and_reordering_modes(seed, shift):
    mu, sigma, rho, w, gt = sample(seed)
    value = metrics.nll_per_instance(mu, sigma, rho, w, gt)
    assert torch.isfinite(value).all() and (value >= metrics.NLL_MIN - 1e-9).all()
    d = torch.tensor(shift, dtype=torch.float64)
    torch.testing.assert_close(metrics.nll_per_instance(mu + d, sigma, rho, w, gt + d), value, rtol=1e-6, atol=1e-6)
    perm = torch.from_numpy(np.random.default_rng(seed).permutation(mu.shape[1]))
    torch.testing.assert_close(metrics.nll_per_instance(mu[:, perm], sigma[:, perm], rho[:, perm], w[:, perm], gt),
                               value)
