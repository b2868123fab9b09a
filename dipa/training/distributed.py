"""Data-parallel training with torch.distributed, started by `torchrun` (gloo on CPU, NCCL
on GPU).

Every process draws the same global batches (the sampler is seeded alike), trains on its
slice of each, and scales its loss so that the averaged gradient is exactly the gradient
of the global batch's loss: N processes therefore follow the one-process run up to float
rounding, whatever the batch split. Only rank 0 validates and writes files.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist

from dipa.data.instances import InstanceSet
from dipa.errors import UserInputError
from dipa.training.sampling import loss_agents


@dataclass(frozen=True)
class ProcessGroup:
    rank: int
    world: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def share(self, part: InstanceSet) -> tuple[InstanceSet, float]:
        """This process's slice of a global batch, and the factor on its loss: its share of
        the batch's predicted agents times the number of processes (DDP averages)."""
        slices = np.array_split(np.arange(len(part)), self.world)
        mine = slices[self.rank]
        total = int(loss_agents(part).sum())
        if len(mine) == 0:     # fewer instances than processes: a weightless stand-in keeps the collective step
            return part.subset(np.array([0])), 0.0
        return part.subset(mine), self.world * int(loss_agents(part.subset(mine)).sum()) / max(total, 1)

    def mean(self, values: torch.Tensor) -> torch.Tensor:
        """Mean over processes of per-process values (a copy, on the CPU)."""
        out = values.detach().to(self.device, torch.float64).clone()
        dist.all_reduce(out)
        return (out / self.world).cpu()

    def barrier(self) -> None:
        dist.barrier()


def process_group(device: torch.device) -> ProcessGroup | None:
    """The torchrun process group this process belongs to, initialised on first call; None
    when not started by torchrun (or with one process). Each process takes the GPU of its
    LOCAL_RANK when `device` is cuda."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return None
    rank, local = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    if device.type == "cuda":
        if local >= torch.cuda.device_count():
            raise UserInputError(f"process {rank} wants GPU {local} but this node has {torch.cuda.device_count()}; "
                                 "start at most one process per GPU (torchrun --nproc-per-node)")
        device = torch.device("cuda", local)
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return ProcessGroup(rank, world, device)
