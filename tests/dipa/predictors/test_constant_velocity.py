import numpy as np
import pandas as pd
import torch

from dipa.data.batch import collate
from dipa.data.instances import WindowConfig, make_instances
from dipa.predictors.constant_velocity import ConstantVelocity
from tests.conftest import straight_track

CFG = WindowConfig(history_frames=10, future_frames=30)


def test_straight_tracks_are_predicted_exactly_for_every_agent():
    tracks = pd.concat([straight_track("a", 0, 0, 3.0, 4.0, range(40)),
                        straight_track("b", 5, 5, -2.0, 1.0, range(40))])
    batch = collate(make_instances(tracks, CFG))
    pred = ConstantVelocity(30).predict(batch)
    assert pred.means.shape == (2, 2, 1, 30, 2)
    torch.testing.assert_close(pred.means[:, :, 0], batch.future, atol=1e-4, rtol=0)


def test_fit_recovers_known_along_track_spread():
    # Targets drive +x at 10 m/s then change speed by +-1 m/s: along-track error at step t
    # is exactly 1 m/s * t; across-track error is zero.
    parts = []
    for i, dv in enumerate([1.0, -1.0] * 4):
        hist = straight_track(f"t{i}", 0.0, 100.0 * i, 10.0, 0.0, range(0, 10))
        fut = straight_track(f"t{i}", 9.0, 100.0 * i, 10.0 + dv, 0.0, range(9, 40)).iloc[1:]
        fut = fut.assign(x=9.0 + (10.0 + dv) * 0.1 * (fut["frame"] - 9))
        parts += [hist, fut]
    batch = collate(make_instances(pd.concat(parts), CFG))
    cv = ConstantVelocity(30).fit(batch)
    t = np.arange(1, 31) * 0.1
    np.testing.assert_allclose(cv.sigma_lon.numpy(), t, rtol=1e-4)
    np.testing.assert_allclose(cv.sigma_lat.numpy(), 1e-3, atol=1e-6)   # floor


def test_scales_follow_agent_heading():
    # a neighbour heading north in a target frame facing east: its along-track spread is on y
    tracks = pd.concat([straight_track("a", 0, 0, 1.0, 0.0, range(40)),
                        straight_track("b", 5, 0, 0.0, 1.0, range(40))])
    inst = make_instances(tracks, CFG)
    batch = collate(inst.subset(inst.track_ids[:, 0] == "a"))
    cv = ConstantVelocity(30, sigma_lon=torch.full((30,), 2.0), sigma_lat=torch.full((30,), 0.5))
    pred = cv.predict(batch)
    torch.testing.assert_close(pred.scales[0, 1, 0, 0], torch.tensor([0.5, 2.0]), atol=1e-4, rtol=0)
    torch.testing.assert_close(pred.scales[0, 0, 0, 0], torch.tensor([2.0, 0.5]), atol=1e-4, rtol=0)
