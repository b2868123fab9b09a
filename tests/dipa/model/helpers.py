"""A small random batch and model for network and loss tests."""

import torch

from dipa.data.batch import AgentBatch
from dipa.model.config import DiPAConfig
from dipa.model.network import DiPA


def random_batch(b: int = 3, a: int = 5, th: int = 10, tf: int = 30, seed: int = 0, lanes: int = 4) -> AgentBatch:
    """Random inputs; each agent has up to `lanes` lane pieces of 8 points (the last of
    every agent's pieces masked)."""
    g = torch.Generator().manual_seed(seed)
    history = torch.randn(b, a, th, 7, generator=g)
    yaw = torch.rand(b, a, generator=g) * 6.28
    history[..., 2], history[..., 3] = torch.cos(yaw)[..., None], torch.sin(yaw)[..., None]
    agent_mask = torch.ones(b, a, dtype=torch.bool)
    agent_mask[:, -1] = False
    return AgentBatch(
        history=history, history_mask=torch.ones(b, a, th, dtype=torch.bool),
        attributes=torch.rand(b, a, 8, generator=g), agent_mask=agent_mask,
        future=torch.randn(b, a, tf, 2, generator=g) * 3, future_mask=torch.ones(b, a, tf, dtype=torch.bool),
        target_end=torch.zeros(b, 2),
        origin=torch.zeros(b, 2, dtype=torch.float64), yaw=torch.zeros(b, dtype=torch.float64),
        lane_points=torch.randn(b, a, lanes, 1, 2, generator=g) * 10
        + torch.linspace(0, 14, 8)[:, None] * torch.tensor([1.0, 0.2]),
        lane_widths=torch.full((b, a, lanes), 3.5), lane_mask=torch.arange(lanes).expand(b, a, lanes) < lanes - 1,
        ego=torch.zeros(b, a, dtype=torch.bool),
    )


def small_model(variant: str = "dipa", seed: int = 0, lanes: bool = False) -> DiPA:
    torch.manual_seed(seed)
    return DiPA(DiPAConfig(hidden=16, modes=3, variant=variant, lanes=lanes))
