"""Ego-conditioned DiPA: the plan as an input, the masked path, the ego out of the loss, and
that training learns to read the plan."""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch

from dipa.data.batch import collate
from dipa.data.instances import WindowConfig, make_instances
from dipa.data.tracks import FRAME_DT_S
from dipa.model.config import DiPAConfig
from dipa.model.losses import batch_loss
from dipa.model.network import PLAN_PARAMETERS, DiPA, parameter_count, plan_given
from tests.dipa.model.helpers import random_batch


def planned(seed: int = 0) -> DiPA:
    torch.manual_seed(seed)
    return DiPA(DiPAConfig(hidden=16, modes=3, plan=True))


def with_ego(batch, slot: int):
    ego = torch.zeros_like(batch.ego)
    ego[:, slot] = True
    return replace(batch, ego=ego)


def test_the_parameter_count_counts_the_plans_layers():
    cfg = DiPAConfig(plan=True)
    assert parameter_count(cfg) == sum(p.numel() for p in DiPA(cfg).parameters())
    assert parameter_count(cfg) > parameter_count(DiPAConfig())


@pytest.mark.parametrize("ego_slot", [None, 0], ids=["no-ego", "the-target-is-the-ego"])
def test_without_a_plan_the_network_predicts_as_one_built_without_plans(ego_slot):
    model = planned()
    plain = DiPA(DiPAConfig(hidden=16, modes=3))
    plain.load_state_dict({k: v for k, v in model.state_dict().items() if not k.startswith(PLAN_PARAMETERS)})
    batch = random_batch(a=4)
    if ego_slot is not None:
        batch = with_ego(batch, ego_slot)
    assert not plan_given(batch).any()
    for name in ("means", "scales", "weights"):
        torch.testing.assert_close(getattr(model(batch), name), getattr(plain(batch), name), rtol=0, atol=0)


def test_the_egos_future_moves_the_others_only_when_it_is_the_plan():
    model = planned()
    batch = random_batch(a=4)
    moved = replace(batch, future=batch.future + torch.tensor([0.0, 0.0, 4.0, 0.0])[None, :, None, None])  # agent 2's
    # no ego: futures are never inputs
    torch.testing.assert_close(model(moved).means, model(batch).means, rtol=0, atol=0)
    # agent 2 the ego: its planned future reaches the target
    a, b = model(with_ego(batch, 2)).means, model(with_ego(moved, 2)).means
    assert (a[:, 0] - b[:, 0]).abs().max() > 1e-3


def test_a_plan_is_read_in_each_agents_own_frame():
    # rotate and shift every input, the plan included: the batch-frame outputs rotate and shift alike
    model = planned(1)
    batch = with_ego(random_batch(a=4), 2)
    angle = torch.tensor(-1.1)
    c, s = torch.cos(angle), torch.sin(angle)
    rot = torch.tensor([[c, -s], [s, c]])
    shift = torch.tensor([3.0, 7.0])
    h = batch.history.clone()
    h[..., 0:2] = h[..., 0:2] @ rot.T + shift
    h[..., 2:4] = h[..., 2:4] @ rot.T
    h[..., 4:6] = h[..., 4:6] @ rot.T
    lanes = batch.lane_points @ rot.T + shift
    moved = replace(batch, history=h, future=batch.future @ rot.T + shift, lane_points=lanes)
    torch.testing.assert_close(model(moved).means, model(batch).means @ rot.T + shift, atol=1e-4, rtol=1e-4)


def test_the_egos_future_is_never_a_loss_target():
    cfg = DiPAConfig(hidden=16, modes=3)
    torch.manual_seed(0)
    net = DiPA(cfg)
    batch = random_batch(a=4)
    marked = with_ego(batch, 2)
    unmarked_and_unknown = replace(batch, future_mask=batch.future_mask & (torch.arange(4) != 2)[None, :, None])
    torch.testing.assert_close(batch_loss(net, marked, cfg).total, batch_loss(net, unmarked_and_unknown, cfg).total)
    assert not torch.equal(batch_loss(net, batch, cfg).total, batch_loss(net, marked, cfg).total)


def test_mfp_general_takes_no_plan():
    from dipa.errors import UserInputError

    with pytest.raises(UserInputError, match="MFP-general takes no plan"):
        DiPAConfig(variant="mfp-general", plan=True)


def follower_tracks(n: int, seed: int) -> pd.DataFrame:
    """One scene per pair: the ego 15 m ahead of the target in one lane, both at 8 m/s for
    the 1 s history; then the ego brakes to a stop at 4 m/s^2 or drives on (even odds),
    and the target does as the ego does. Their histories do not tell which."""
    rng = np.random.default_rng(seed)
    frames = np.arange(40)
    t = np.clip((frames - 9) * FRAME_DT_S, 0.0, None)
    rows = []
    for i in range(n):
        brakes = rng.random() < 0.5
        v0 = 8.0 + rng.normal(0.0, 0.2)
        speed = np.maximum(v0 - 4.0 * t, 0.0) if brakes else np.full_like(t, v0)
        x = np.cumsum(np.r_[0.0, speed[1:]]) * FRAME_DT_S
        for track, x0 in (("1", 0.0), ("2", 15.0)):
            rows.append(pd.DataFrame({"scene": f"pair{i}", "track_id": track, "frame": frames, "x": x0 + x,
                                      "y": 0.0, "vx": speed, "vy": 0.0, "yaw": 0.0, "length": 4.5, "width": 1.8,
                                      "agent_type": "car"}))
    return pd.concat(rows, ignore_index=True)


def test_training_with_plans_learns_how_the_others_react_to_the_ego(tmp_path):
    from dipa.model.checkpoint import load_model
    from dipa.training.trainer import TrainConfig, train

    cfg = WindowConfig(history_frames=10, future_frames=30)

    def instances(n, seed):
        tracks = follower_tracks(n, seed)
        return make_instances(tracks, cfg, egos=dict.fromkeys(tracks["scene"].unique(), "2"))

    train_set, val = instances(256, 0), instances(64, 1)
    assert val.ego[:, 1].sum() == 64 and val.ego[:, 0].sum() == 64     # the follower's and the ego's own
    # one mode: without the plan its best guess lies between the two outcomes, with the plan
    # it can follow the one the ego takes
    train(tmp_path, DiPAConfig(hidden=16, modes=1, plan=True),
          TrainConfig(epochs=4, steps_per_epoch=250, batch_size=32, seed=0), [train_set], val, progress=False)
    model = load_model(tmp_path / "last.pt").eval()
    batch = collate(val.subset(np.flatnonzero(val.ego[:, 1])))

    def fde(b) -> float:
        with torch.no_grad():
            end = model(b, targets_only=True).means[:, 0, 0, -1]
        return float(torch.linalg.vector_norm(end - b.future[:, 0, -1], dim=-1).mean())

    conditioned, masked = fde(batch), fde(replace(batch, ego=torch.zeros_like(batch.ego)))
    assert masked > 6.0 and conditioned < 0.75 * masked      # the outcomes end 16 m apart
