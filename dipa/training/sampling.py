"""Which instances each training batch holds: one shuffled pass, or a mix of sources by share;
optionally bucketed by agent count."""

from __future__ import annotations

import itertools

import numpy as np

from dipa.data.instances import InstanceSet
from dipa.errors import UserInputError

# Batches regrouped together when bucketing: enough to find similar widths, few enough that
# the order of an epoch stays random at the scale of a few percent of it.
BUCKET_POOL = 32


class BatchSampler:
    """Yields the instance sets of one epoch's batches, reproducibly from (seed, epoch).

    Without shares, an epoch is one shuffled pass over all sources together. With shares
    (one per source, summing to 1) each batch draws that share of its instances from each
    source, sampled with replacement, so a small source is not drowned by a large one;
    an epoch then has as many batches as one pass over all instances would, unless
    `steps_per_epoch` fixes the number of batches (a training budget).

    With `bucket`, each run of BUCKET_POOL consecutive batches is regrouped so that each
    batch holds instances of similar agent counts (then the pool's batches are shuffled):
    a batch is padded to its widest instance, and real instances hold 6 agents on average
    against 21 for the widest, so unbucketed batches spend most of their time on padding.
    Which instances an epoch sees is unchanged; only how they are grouped. A bucketed
    batch's loss is then weighed by `loss_scale`, so that each agent counts as much as in a
    random batch.
    """

    def __init__(self, sources: list[InstanceSet], batch_size: int, shares: list[float] | None = None,
                 steps_per_epoch: int | None = None, bucket: bool = False):
        self.sources = sources
        self.batch_size = batch_size
        self.shares = shares
        self.steps_per_epoch = steps_per_epoch
        self.bucket = bucket
        self.total = sum(len(s) for s in sources)
        self.joined = InstanceSet.concat(sources) if shares is None else None
        # agents per instance, per source (the joined set is source 0 of one pass)
        self._agents = [s.agent_mask.sum(1) for s in ([self.joined] if self.joined is not None else sources)]
        # what a batch's instances hold on average of the agents the loss averages over
        means = [float(loss_agents(s).mean()) if len(s) else 0.0 for s in sources]
        self.loss_agents_per_instance = (sum(m * len(s) for m, s in zip(means, sources)) / max(self.total, 1)
                                         if shares is None else sum(m * w for m, w in zip(means, shares)))

    def __len__(self) -> int:
        return self.steps_per_epoch or max(1, -(-self.total // self.batch_size))

    def epoch(self, seed: int, epoch: int):
        rng = np.random.default_rng([seed, epoch])
        batches = self._batch_indices(rng)
        if not self.bucket:
            for source, index in batches:
                yield self._take(source, index)
            return
        # regrouped as indices, so that a pool's instances are gathered (and padded) once
        while pool := list(itertools.islice(batches, BUCKET_POOL)):
            source = np.concatenate([s for s, _ in pool])
            index = np.concatenate([i for _, i in pool])
            order = np.argsort(self._count(source, index), kind="stable")
            groups = [order[i:i + self.batch_size] for i in range(0, len(order), self.batch_size)]
            for g in rng.permutation(len(groups)):
                yield self._take(source[groups[g]], index[groups[g]])

    def loss_scale(self, batch: InstanceSet) -> float:
        """The factor on a batch's loss, a mean over its agents (loss_agents): 1 for random
        batches; for bucketed ones, those agents over what that many random instances hold
        on average, so that each agent weighs what it would in a random batch. Without it, a
        bucket of lone agents gives each of them up to 21 times the weight of an agent in a
        bucket of 21-agent instances."""
        if not self.bucket:
            return 1.0
        return float(loss_agents(batch).sum()) / (len(batch) * max(self.loss_agents_per_instance, 1e-9))

    def _count(self, source: np.ndarray, index: np.ndarray) -> np.ndarray:
        """[M] agents of instance index[m] of source[m]."""
        counts = np.empty(len(index), np.int64)
        for k in np.unique(source):
            at = source == k
            counts[at] = self._agents[k][index[at]]
        return counts

    def _take(self, source: np.ndarray, index: np.ndarray) -> InstanceSet:
        """The instances (source[m], index[m]), in that order."""
        if self.joined is not None:
            return self.joined.subset(index)
        keys = np.unique(source)
        batch = InstanceSet.concat([self.sources[k].subset(index[source == k]) for k in keys])
        grouped = np.concatenate([np.flatnonzero(source == k) for k in keys])   # where each row came from
        return batch if (np.diff(grouped) > 0).all() else batch.subset(np.argsort(grouped))

    def _batch_indices(self, rng: np.random.Generator):
        """(source [B], index [B]) of each batch; one shuffled pass uses the joined set (source 0)."""
        if self.joined is not None:
            order = rng.permutation(self.total)
            if self.steps_per_epoch:  # a fixed budget: keep drawing fresh permutations
                order = np.concatenate([order] + [rng.permutation(self.total) for _ in range(
                    -(-self.steps_per_epoch * self.batch_size // self.total))])
            for step, start in enumerate(range(0, len(order), self.batch_size)):
                if step == len(self):
                    return
                index = order[start:start + self.batch_size]
                yield np.zeros(len(index), np.int64), index
            return
        for _ in range(len(self)):
            counts = rng.multinomial(self.batch_size, self.shares)
            draws = [(k, rng.integers(0, len(src), n)) for k, (src, n) in enumerate(zip(self.sources, counts)) if n]
            yield (np.concatenate([np.full(len(i), k) for k, i in draws]),
                   np.concatenate([i for _, i in draws]))


def loss_agents(instances: InstanceSet) -> np.ndarray:
    """[N] agents of each instance that the loss averages over: those with at least one
    known future step."""
    return instances.future_mask.any(-1).sum(1)


def mix_shares(mix: list[str], schemes: list[str]) -> list[float] | None:
    """Per-source shares of each batch from `train --mix SCHEME=SHARE` options, for sources
    of the given data schemes (one per source): a scheme's share is split evenly among its
    sources; schemes not named share what is left. None without options (one pass)."""
    if not mix:
        return None
    named: dict[str, float] = {}
    for item in mix:
        scheme, _, value = item.partition("=")
        try:
            share = float(value)
        except ValueError:
            share = -1.0
        if not 0.0 <= share <= 1.0:
            raise UserInputError(f"--mix {item!r}: expected SCHEME=SHARE with SHARE in [0, 1]")
        if scheme not in set(schemes):
            raise UserInputError(f"--mix {item!r}: no --data source uses scheme {scheme!r}")
        named[scheme] = share
    rest = [s for s in schemes if s not in named]
    left = 1.0 - sum(named.values())
    if left < -1e-9 or (not rest and abs(left) > 1e-9):
        raise UserInputError(f"--mix shares sum to {1 - left:g}; they must sum to 1 over the --data sources")
    per_scheme = {**named, **({r: left / len(set(rest)) for r in set(rest)} if rest else {})}
    counts = {sc: schemes.count(sc) for sc in per_scheme}
    return [per_scheme[s] / counts[s] for s in schemes]
