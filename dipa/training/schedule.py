"""What keeps training well conditioned beyond the losses: the learning-rate schedule and
the exponential moving average of the weights that checkpoints hold."""

from __future__ import annotations

import copy
import math

import torch
from torch import nn


def learning_rate_factor(step: int, total_steps: int, warmup_fraction: float, final_fraction: float) -> float:
    """Multiplier of the base learning rate at optimiser step `step` (0-based): a linear
    warm-up over the first `warmup_fraction` of `total_steps`, then a cosine decay to
    `final_fraction` at the last step. Stateless, so a resumed run follows the same curve."""
    warmup = max(1, round(warmup_fraction * total_steps))
    if step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total_steps - warmup))
    return final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + math.cos(math.pi * progress))


class WeightAverage:
    """Exponential moving average of a model's parameters (buffers are copied).

    The decay ramps up as min(decay, (1 + n) / (10 + n)) after n updates, so that a short
    run is not dominated by its random initialisation."""

    def __init__(self, model: nn.Module, decay: float):
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"EMA decay {decay}: expected 0 <= decay < 1")
        self.decay = decay
        self.updates = 0
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = min(self.decay, (1.0 + self.updates) / (10.0 + self.updates))
        for avg, cur in zip(self.model.parameters(), model.parameters()):
            avg.lerp_(cur, 1.0 - d)
        for avg, cur in zip(self.model.buffers(), model.buffers()):
            avg.copy_(cur)

    def state_dict(self) -> dict:
        return {"updates": self.updates, "weights": self.model.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.updates = int(state["updates"])
        self.model.load_state_dict(state["weights"])
