import numpy as np
import pandas as pd
import pytest
import torch

from dipa.data.batch import collate
from dipa.data.instances import WindowConfig, make_instances
from dipa.data.scenes import make_scene
from dipa.data.track_columns import Anchors, TrackColumns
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
        hist = straight_track(f"t{i}", 0.0, 100.0 * i, 10.0, 0.0, range(10))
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


def test_scene_prediction_equals_target_prediction_on_instances():
    # targets heading every way: the scene form skips the move into the target frame, which
    # for a target at its own origin facing +x must change nothing
    rng = np.random.default_rng(0)
    tracks = pd.concat([straight_track(f"a{i}", *rng.uniform(-30, 30, 2), *rng.uniform(-8, 8, 2), range(10))
                        for i in range(8)], ignore_index=True)
    scene = make_scene(TrackColumns.from_table(tracks), CFG, 9)
    targets = scene.target_instances()
    inst = make_instances(tracks, CFG, anchors=Anchors(targets.scene, targets.track_ids[:, 0], targets.frame),
                          require_future=False)
    cv = ConstantVelocity(30, sigma_lon=torch.linspace(0.2, 3.0, 30), sigma_lat=torch.linspace(0.1, 1.0, 30))
    dense, sparse = cv.predict(collate(inst), targets_only=True), cv.predict_scene(scene.tensors())
    for field in ("means", "scales", "rho", "weights"):
        torch.testing.assert_close(getattr(sparse, field), getattr(dense, field), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("change, message", [
    pytest.param(lambda d: d.update(sigma_lon_m=[float("nan")] * 30), "sigma_lon_m must hold 30 positive finite",
                 id="nan-sigmas"),
    pytest.param(lambda d: d.update(sigma_lat_m=[0.0] * 30), "sigma_lat_m must hold 30 positive", id="zero-sigmas"),
    pytest.param(lambda d: d.update(sigma_lat_m=[1.0] * 3), "sigma_lat_m must hold 30", id="too-few-steps"),
    pytest.param(lambda d: d.update(future_frames=1e9), "future_frames 1000000000.0 is not a whole number",
                 id="absurd-horizon"),
    pytest.param(lambda d: d.update(future_frames="30"), "future_frames '30'", id="text-horizon"),
])
def test_cv_parameters_that_are_not_spreads_are_one_clear_error(tmp_path, change, message):
    import json

    from dipa.errors import UserInputError
    from dipa.predictors.registry import load_cv_params

    params = ConstantVelocity(30).to_json()
    change(params)
    (tmp_path / "cv.json").write_text(json.dumps(params))
    with pytest.raises(UserInputError, match=message):
        load_cv_params(tmp_path / "cv.json")
