import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch

from dipa.data.batch import collate
from dipa.data.instances import WindowConfig, make_instances
from dipa.data.lane_context import LanePieces
from dipa.data.lanes import Lanes
from dipa.data.scenes import make_scene
from dipa.data.track_columns import Anchors, TrackColumns
from dipa.model.build import build_network, parameter_count
from dipa.model.config import DiPAConfig
from dipa.model.losses import batch_loss, mfp_loss
from dipa.prediction import GMMPrediction
from tests.conftest import straight_track
from tests.dipa.model.helpers import random_batch

CFG = DiPAConfig(hidden=16, modes=3, variant="mfp-general", lanes=True)


def mfp(seed: int = 0, cfg: DiPAConfig = CFG):
    torch.manual_seed(seed)
    return build_network(cfg).eval()


def road_scene(seed: int, n: int = 8):
    """Cars on three parallel lanes 3.5 m apart, their instances and the scene at frame 9."""
    rng = np.random.default_rng(seed)
    lanes_y = (-3.5, 0.0, 3.5)
    tracks = pd.concat([straight_track(f"a{i}", rng.uniform(-30, 30), lanes_y[i % 3] + rng.uniform(-0.3, 0.3),
                                       rng.uniform(5, 12), rng.uniform(-0.2, 0.2), range(40))
                        for i in range(n)], ignore_index=True)
    road = [np.stack([np.linspace(-80, 80, 161), np.full(161, y)], 1) for y in lanes_y]
    pieces = LanePieces.of_lanes(Lanes(("r", "c", "l"), tuple(road), np.full(3, 3.5)))
    cfg = WindowConfig(max_neighbours=6, neighbour_radius_m=40.0)
    scene = make_scene(TrackColumns.from_table(tracks), cfg, 9, np.ones(n, bool), pieces)
    targets = scene.target_instances()
    inst = make_instances(tracks, cfg, anchors=Anchors(targets.scene, targets.track_ids[:, 0], targets.frame),
                          require_future=False, maps={str(targets.scene[0]): pieces})
    return scene, inst


@pytest.mark.parametrize("cfg", [CFG, replace(CFG, lanes=False), replace(CFG, hidden=64, modes=6)],
                         ids=["small", "map-free", "paper-size"])
def test_the_parameter_count_from_layer_sizes_is_the_networks(cfg):
    assert parameter_count(cfg) == sum(p.numel() for p in build_network(cfg).parameters())


def test_targets_get_a_valid_mixture_with_one_set_of_weights():
    pred = mfp()(random_batch(b=2, a=4), targets_only=True)
    assert pred.means.shape == (2, 1, 3, 30, 2)
    torch.testing.assert_close(pred.weights.sum(-1), torch.ones(2, 1))
    assert (pred.scales > 0).all() and (pred.rho.abs() < 1).all()
    assert torch.equal(pred.weights, pred.weights_s) and torch.equal(pred.weights, pred.weights_n)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_scene_prediction_equals_instance_prediction(seed):
    """Online, each target's instance is rebuilt from the agents' own-frame features; it is
    the instance offline featurising gives, up to float rounding."""
    scene, inst = road_scene(seed)
    model = mfp(seed)
    with torch.no_grad():
        dense = model(collate(inst), targets_only=True)
        sparse = model.forward_scene(scene.tensors())
    torch.testing.assert_close(sparse.means, dense.means, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(sparse.scales, dense.scales, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(sparse.weights, dense.weights, atol=1e-4, rtol=1e-4)


def test_every_agent_is_predicted_as_the_target_of_its_own_instance():
    scene, inst = road_scene(4)
    batch = collate(inst)
    model = mfp()
    with torch.no_grad():
        every = model(batch)
        targets = model(batch, targets_only=True)
    torch.testing.assert_close(every.means[:, :1], targets.means, atol=1e-4, rtol=1e-4)
    # agent 1 of instance 0 is the target of its own instance in the scene's list
    members = scene.members
    other = int(members[0, 1])
    with torch.no_grad():
        own = model(collate(inst, np.array([other])), targets_only=True)
        moved = GMMPrediction(every.means[:1, 1:2], every.scales[:1, 1:2], every.rho[:1, 1:2], every.weights[:1, 1:2],
                              every.weights[:1, 1:2], every.weights[:1, 1:2])
    # instance 0's frame to the other target's: both world poses are known
    yaw0, yaw1 = float(inst.yaw[0]), float(inst.yaw[other])
    turn = yaw0 - yaw1
    c, s = math.cos(turn), math.sin(turn)
    d = inst.origin[0] - inst.origin[other]
    shift = torch.tensor([math.cos(yaw1) * d[0] + math.sin(yaw1) * d[1],
                          -math.sin(yaw1) * d[0] + math.cos(yaw1) * d[1]])
    rot = torch.tensor([[c, -s], [s, c]], dtype=torch.float32)
    torch.testing.assert_close(moved.means[0, 0] @ rot.T + shift.float(), own.means[0, 0], atol=1e-3, rtol=1e-3)
    torch.testing.assert_close(moved.weights, own.weights, atol=1e-5, rtol=1e-4)


def test_only_neighbours_on_the_grid_move_the_targets_prediction():
    """A car on the target's lane 10 m ahead is in the grid; one on a road two lanes over
    is not, and moving it changes nothing."""
    tracks = pd.concat([straight_track("t", 0, 0, 10, 0, range(10)), straight_track("ahead", 10, 0, 8, 0, range(10)),
                        straight_track("far", 5, 7.0, 8, 0, range(10))], ignore_index=True)
    road = [np.stack([np.linspace(-80, 80, 161), np.full(161, y)], 1) for y in (0.0, 7.0)]
    pieces = LanePieces.of_lanes(Lanes(("c", "far"), tuple(road), np.full(2, 3.5)))
    cfg = WindowConfig(max_neighbours=4, neighbour_radius_m=40.0)
    inst = make_instances(tracks, cfg, anchors=Anchors(np.array(["s"]), np.array(["t"]), np.array([9])),
                          require_future=False, maps={"s": pieces})
    batch = collate(inst)
    names = list(inst.track_ids[0])
    model = mfp()

    def shifted(who: str, dx: float):
        h = batch.history.clone()
        h[:, names.index(who), :, 0] += dx
        with torch.no_grad():
            return model(replace(batch, history=h), targets_only=True).means

    with torch.no_grad():
        base = model(batch, targets_only=True).means
    torch.testing.assert_close(shifted("far", 6.0), base)
    assert not torch.allclose(shifted("ahead", 6.0), base)


def test_a_map_free_mfp_builds_its_grid_without_the_lanes_it_is_given():
    _, inst = road_scene(6)
    batch = collate(inst)
    free, aware = mfp(cfg=replace(CFG, lanes=False)), mfp(cfg=CFG)
    no_lanes = replace(batch, lane_mask=torch.zeros_like(batch.lane_mask))
    with torch.no_grad():
        torch.testing.assert_close(free(batch, targets_only=True).means, free(no_lanes, targets_only=True).means)
        assert not torch.allclose(aware(batch, targets_only=True).means, aware(no_lanes, targets_only=True).means)


def test_the_em_loss_by_hand():
    """Two modes, one step: posterior q ~ prior x density, spatial = -sum q ln N, dist =
    -sum q ln prior."""
    mu = torch.tensor([0.0, 0.0, 3.0, 0.0]).reshape(1, 1, 2, 1, 2)
    sigma = torch.ones(1, 1, 2, 1, 2)
    rho = torch.zeros(1, 1, 2, 1)
    prior = torch.tensor([[[0.25, 0.75]]])
    pred = GMMPrediction(mu, sigma, rho, prior, prior, prior, prior.log())
    gt = torch.tensor([1.0, 0.0]).reshape(1, 1, 1, 2)
    terms = mfp_loss(pred, gt, torch.ones(1, 1, 1, dtype=torch.bool))
    ln_n = torch.tensor([-math.log(2 * math.pi) - 0.5, -math.log(2 * math.pi) - 2.0])   # squared distances 1 and 4
    q = torch.softmax(prior[0, 0].log() + ln_n, 0)
    torch.testing.assert_close(terms.spatial, -(q * ln_n).sum())
    torch.testing.assert_close(terms.dist, -(q * prior[0, 0].log()).sum())
    torch.testing.assert_close(terms.total, terms.spatial + terms.dist)


def test_training_steps_lower_the_loss():
    _, inst = road_scene(5, n=12)
    torch.manual_seed(0)
    model = build_network(CFG).train()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    batch = collate(inst)
    first = float(batch_loss(model, batch, CFG).total.detach())
    for _ in range(40):
        opt.zero_grad()
        batch_loss(model, batch, CFG).total.backward()
        opt.step()
    assert float(batch_loss(model, batch, CFG).total.detach()) < first - 0.5      # 3.27 -> 2.13 here
