"""GMMPrediction.to_world: metrics are unchanged by the move from target frame to world."""

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dipa.data.batch import frame_to_world
from dipa.eval import metrics
from dipa.prediction import GMMPrediction


@settings(max_examples=40, deadline=None)
@given(yaw=st.floats(-np.pi, np.pi), ox=st.floats(-1e3, 1e3), oy=st.floats(-1e3, 1e3), seed=st.integers(0, 2**16))
def test_nll_and_displacements_are_the_same_in_world_frame(yaw, ox, oy, seed):
    g = torch.Generator().manual_seed(seed)
    b, k, t = 3, 4, 5
    w = torch.softmax(torch.randn(b, 1, k, generator=g, dtype=torch.float64), -1)
    pred = GMMPrediction(means=torch.randn(b, 1, k, t, 2, generator=g, dtype=torch.float64) * 5,
                         scales=torch.rand(b, 1, k, t, 2, generator=g, dtype=torch.float64) + 0.2,
                         rho=torch.rand(b, 1, k, t, generator=g, dtype=torch.float64) * 1.8 - 0.9,
                         weights=w, weights_s=w, weights_n=w)
    gt = torch.randn(b, t, 2, generator=g, dtype=torch.float64) * 5
    origin = torch.tensor([[ox, oy]] * b, dtype=torch.float64)
    yaws = torch.full((b,), yaw, dtype=torch.float64)
    world = pred.to_world(origin, yaws)
    gt_world = frame_to_world(gt, origin, yaws)
    local = metrics.nll(pred.means[:, 0], pred.scales[:, 0], pred.rho[:, 0], w[:, 0], gt, thresholded=False)
    moved = metrics.nll(world.means[:, 0], world.scales[:, 0], world.rho[:, 0], w[:, 0], gt_world, thresholded=False)
    torch.testing.assert_close(moved, local, rtol=1e-7, atol=1e-7)
    torch.testing.assert_close(metrics.min_fde(world.means[:, 0], gt_world), metrics.min_fde(pred.means[:, 0], gt),
                               rtol=1e-7, atol=1e-7)
