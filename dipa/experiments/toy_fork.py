"""The paper's Fig. 3 in miniature: a fork where 70 % of agents bear left and 30 % right.

A good multi-modal predictor puts a mode on each branch and about 0.7 / 0.3 of its mode
weight on them; a collapsed one averages the branches into the middle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
import torch

from dipa.data.batch import collate
from dipa.data.instances import InstanceSet, WindowConfig, make_instances
from dipa.data.tracks import FRAME_DT_S
from dipa.model.checkpoint import load_model
from dipa.model.config import DiPAConfig
from dipa.model.predictor import DiPAPredictor
from dipa.training.trainer import TrainConfig, train

LEFT_SHARE = 0.7
TURN_RAD = 0.6
SPEED_MPS = 8.0


def fork_tracks(n_agents: int, seed: int) -> pd.DataFrame:
    """One scene per agent: 1 s straight along +x, then turning left or right by 0.6 rad within 0.5 s
    (left with probability 0.7), speeds 8 +- 0.3 m/s; t0 is frame 9 of each scene."""
    rng = np.random.default_rng(seed)
    frames = np.arange(40)
    t = np.clip((frames - 9) * FRAME_DT_S, 0.0, None)
    rows = []
    for i in range(n_agents):
        side = 1.0 if rng.random() < LEFT_SHARE else -1.0
        speed = SPEED_MPS + rng.normal(0.0, 0.3)
        yaw = side * TURN_RAD * np.minimum(t / 0.5, 1.0)
        vx, vy = speed * np.cos(yaw), speed * np.sin(yaw)
        x = np.cumsum(np.r_[0.0, vx[1:]]) * FRAME_DT_S
        y = np.cumsum(np.r_[0.0, vy[1:]]) * FRAME_DT_S + rng.normal(0.0, 0.1)
        rows.append(pd.DataFrame({"scene": f"fork{i}", "track_id": "1", "frame": frames, "x": x, "y": y,
                                  "vx": vx, "vy": vy, "yaw": yaw, "length": 4.5, "width": 1.8,
                                  "agent_type": "car"}))
    return pd.concat(rows, ignore_index=True)


def fork_instances(n_agents: int, seed: int) -> InstanceSet:
    return make_instances(fork_tracks(n_agents, seed), WindowConfig(history_frames=10, future_frames=30))


@dataclass
class ForkOutcome:
    """left_ade_m / right_ade_m: mean over test agents of the least ADE (m) of any mode to
    the agent's path on the left / right branch (its own path, or its mirror image in the
    x axis); left_mass: mean W_o of the modes whose ADE to the left path is the smaller,
    to compare with data_left_share, the share of test agents that do go left (about 0.7)."""

    variant: str
    left_ade_m: float
    right_ade_m: float
    left_mass: float
    data_left_share: float


def measure_fork(predictor: DiPAPredictor, test: InstanceSet, variant: str) -> ForkOutcome:
    batch = collate(test)
    pred = predictor.predict(batch)
    mu = pred.means[:, 0]                                                          # [N, K, T, 2]
    gt = batch.future[:, 0]                                                        # [N, T, 2]
    mirrored = gt * torch.tensor([1.0, -1.0])
    is_left = (gt[:, -1, 1] > 0)[:, None, None]
    left_path = torch.where(is_left, gt, mirrored)
    right_path = torch.where(is_left, mirrored, gt)
    ade_left = torch.linalg.vector_norm(mu - left_path[:, None], dim=-1).mean(-1)   # [N, K]
    ade_right = torch.linalg.vector_norm(mu - right_path[:, None], dim=-1).mean(-1)
    left_mass = (pred.weights[:, 0] * (ade_left < ade_right)).sum(-1).mean()
    return ForkOutcome(variant, float(ade_left.min(-1).values.mean()), float(ade_right.min(-1).values.mean()),
                       float(left_mass), float(is_left.double().mean()))


def run_fork(variant: str, run_dir, epochs: int = 40, seed: int = 0, n_train: int = 640,
             learning_rate: float = 1e-3) -> ForkOutcome:
    """Train `variant` on the fork and measure it on fresh fork agents."""
    cfg = DiPAConfig(modes=6, hidden=32, variant=variant)
    val = fork_instances(64, seed + 1)
    train(run_dir, cfg, TrainConfig(epochs=epochs, batch_size=64, learning_rate=learning_rate, seed=seed),
          [fork_instances(n_train, seed)], val, progress=False)
    model = load_model(run_dir / "last.pt")
    return measure_fork(DiPAPredictor(model), fork_instances(400, seed + 2), variant)
