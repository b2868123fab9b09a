"""Which instances each training batch holds: one shuffled pass, or a mix of sources by share."""

from __future__ import annotations

import numpy as np

from dipa.data.instances import InstanceSet


class BatchSampler:
    """Yields the instance sets of one epoch's batches, reproducibly from (seed, epoch).

    Without shares, an epoch is one shuffled pass over all sources together. With shares
    (one per source, summing to 1) each batch draws that share of its instances from each
    source, sampled with replacement, so a small source is not drowned by a large one;
    an epoch then has as many batches as one pass over all instances would, unless
    `steps_per_epoch` fixes the number of batches (a training budget).
    """

    def __init__(self, sources: list[InstanceSet], batch_size: int, shares: list[float] | None = None,
                 steps_per_epoch: int | None = None):
        self.sources = sources
        self.batch_size = batch_size
        self.shares = shares
        self.steps_per_epoch = steps_per_epoch
        self.total = sum(len(s) for s in sources)
        self.joined = InstanceSet.concat(sources) if shares is None else None

    def __len__(self) -> int:
        return self.steps_per_epoch or max(1, -(-self.total // self.batch_size))

    def epoch(self, seed: int, epoch: int):
        rng = np.random.default_rng([seed, epoch])
        if self.joined is not None:
            order = rng.permutation(self.total)
            if self.steps_per_epoch:  # a fixed budget: keep drawing fresh permutations
                order = np.concatenate([order] + [rng.permutation(self.total) for _ in range(
                    -(-self.steps_per_epoch * self.batch_size // self.total))])
            for step, start in enumerate(range(0, len(order), self.batch_size)):
                if step == len(self):
                    return
                yield self.joined.subset(order[start:start + self.batch_size])
            return
        for _ in range(len(self)):
            counts = rng.multinomial(self.batch_size, self.shares)
            parts = [src.subset(rng.integers(0, len(src), n)) for src, n in zip(self.sources, counts) if n]
            yield InstanceSet.concat(parts)
