"""The batch-memory estimate against what a training step keeps for backward, and the
refusal it drives."""

import pytest
import torch

from dipa.errors import UserInputError
from dipa.model.config import DiPAConfig
from dipa.model.losses import batch_loss
from dipa.model.network import DiPA
from dipa.training import memory
from tests.dipa.model.helpers import random_batch


def saved_for_backward_bytes(cfg: DiPAConfig, b: int, a: int) -> int:
    """Bytes of the distinct tensors autograd keeps between a step's forward and backward:
    the bulk of its peak, counted exactly (RSS would depend on the allocator's history)."""
    model, batch = DiPA(cfg), random_batch(b=b, a=a)
    storages: dict[int, int] = {}

    def keep(t: torch.Tensor) -> torch.Tensor:
        storages[t.untyped_storage().data_ptr()] = t.untyped_storage().nbytes()
        return t

    with torch.autograd.graph.saved_tensors_hooks(keep, lambda t: t):
        loss = batch_loss(model, batch, cfg).total
    loss.backward()
    return sum(storages.values())


@pytest.mark.parametrize("cfg, b, a", [(DiPAConfig(), 128, 21), (DiPAConfig(), 256, 8),
                                       (DiPAConfig(hidden=128), 64, 21), (DiPAConfig(hidden=16), 64, 21)],
                         ids=["21-agents", "8-agents", "wide", "narrow"])
def test_the_estimate_covers_what_a_step_keeps_with_room_for_its_transients(cfg, b, a):
    saved, estimate = saved_for_backward_bytes(cfg, b, a), memory.batch_peak_bytes(cfg, b, a)
    # the step's peak adds backward's transient copies to the kept tensors (in RSS, about
    # 1.8x them here); within 3x, a refusal still means it would not have fitted
    assert 1.5 * saved <= estimate <= 3 * saved


def test_a_batch_beyond_the_available_memory_is_refused_with_a_size_that_fits(monkeypatch):
    monkeypatch.setattr(memory, "available_memory_bytes", lambda: 8 * 2**30)
    with pytest.raises(UserInputError, match=r"--batch-size 100000: one step on instances of 21 agents would take "
                                             r"about \d+ GB, and 8 GB is available; use --batch-size \d+ or less"):
        memory.check_batch_fits(DiPAConfig(), 100000, 21)
    memory.check_batch_fits(DiPAConfig(), 64, 21)
