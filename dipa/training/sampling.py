"""Which instances each training batch holds (one shuffled pass, or a mix of sources by
share), and how a batch splits into groups of similar agent counts."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from dipa.data.instance_store import InstanceStore
from dipa.data.instances import InstanceSet
from dipa.errors import UserInputError

# Groups a batch splits into by agent count: each more saves padding, and costs one more
# pass through the network, whose fixed cost on a CPU is a few milliseconds
WIDTH_GROUPS = 3


class BatchSampler:
    """Yields the instance sets of one epoch's batches, reproducibly from (seed, epoch).

    Without shares, an epoch is one shuffled pass over all sources together. With shares
    (one per source, summing to 1) each batch draws that share of its instances from each
    source, sampled with replacement, so a small source is not drowned by a large one;
    an epoch then has as many batches as one pass over all instances would, unless
    `steps_per_epoch` fixes the number of batches (a training budget).
    """

    def __init__(self, sources: list[InstanceSet | InstanceStore], batch_size: int, shares: list[float] | None = None,
                 steps_per_epoch: int | None = None):
        """`sources`: instance sets or stores (dipa.data.instance_store), read a batch at a
        time; a pass over several indexes them one after another, with no joined copy."""
        self.sources = sources
        self.batch_size = batch_size
        self.shares = shares
        self.steps_per_epoch = steps_per_epoch
        self.total = sum(len(s) for s in sources)
        self._starts = np.cumsum([0] + [len(s) for s in sources])[:-1]

    def __len__(self) -> int:
        return self.steps_per_epoch or max(1, -(-self.total // self.batch_size))

    def epoch(self, seed: int, epoch: int):
        rng = np.random.default_rng([seed, epoch])
        batches = self._batch_indices(rng)
        if not any(isinstance(s, InstanceStore) for s in self.sources):
            for source, index in batches:
                yield self._take(source, index)
            return
        # a store's batch is read from disk while the one before it trains: the reads wait
        # on the disk (and release the GIL) where torch computes on its own threads
        with ThreadPoolExecutor(1, thread_name_prefix="dipa-batch-reader") as reader:
            pending = None
            for source, index in batches:
                following = reader.submit(self._take, source, index)
                if pending is not None:
                    yield pending.result()
                pending = following
            if pending is not None:
                yield pending.result()

    def _take(self, source: np.ndarray, index: np.ndarray) -> InstanceSet:
        """The instances (source[m], index[m]), in that order."""
        keys = np.unique(source)
        if len(keys) == 1:
            return self.sources[keys[0]].subset(index)
        batch = InstanceSet.concat([self.sources[k].subset(index[source == k]) for k in keys])
        grouped = np.concatenate([np.flatnonzero(source == k) for k in keys])   # where each row came from
        return batch if (np.diff(grouped) > 0).all() else batch.subset(np.argsort(grouped))

    def _batch_indices(self, rng: np.random.Generator):
        """(source [B], index [B]) of each batch; one shuffled pass draws from all sources as
        if they were one, numbered one after another."""
        if self.shares is None:
            order = rng.permutation(self.total)
            if self.steps_per_epoch:  # a fixed budget: keep drawing fresh permutations
                order = np.concatenate([order] + [rng.permutation(self.total) for _ in range(
                    -(-self.steps_per_epoch * self.batch_size // self.total))])
            for step, start in enumerate(range(0, len(order), self.batch_size)):
                if step == len(self):
                    return
                index = order[start:start + self.batch_size]
                source = np.searchsorted(self._starts, index, side="right") - 1
                yield source, index - self._starts[source]
            return
        for _ in range(len(self)):
            counts = rng.multinomial(self.batch_size, self.shares)
            draws = [(k, rng.integers(0, len(src), n)) for k, (src, n) in enumerate(zip(self.sources, counts)) if n]
            yield (np.concatenate([np.full(len(i), k) for k, i in draws]),
                   np.concatenate([i for _, i in draws]))


def width_groups(batch: InstanceSet, max_groups: int = WIDTH_GROUPS) -> list[np.ndarray]:
    """The batch's instance indices in up to `max_groups` groups of similar agent counts,
    cut where the pairs of agents computed (each group padded to its widest instance: n_g
    instances of width w_g cost n_g w_g^2) sum least; narrowest group first.

    The groups' losses, each weighted by its share of the batch's loss agents, sum to the
    whole batch's loss: the same gradient, with padding that follows the real counts (a
    random batch of 64 pads to about 21 agents where its instances hold about 6)."""
    widths = batch.agent_mask.sum(1)
    order = np.argsort(widths, kind="stable")
    values, counts = np.unique(widths, return_counts=True)
    ends = np.cumsum(counts)
    starts = np.concatenate([[0], ends[:-1]])
    # cost[c][j]: least pairs for the first j distinct widths in c groups; cut[c][j]: where its last group starts
    m = len(values)
    cost = np.full((max_groups + 1, m + 1), np.inf)
    cost[0, 0] = 0.0
    cut = np.zeros((max_groups + 1, m + 1), np.int64)
    for c in range(1, max_groups + 1):
        for j in range(1, m + 1):
            candidates = cost[c - 1, :j] + (ends[j - 1] - starts[:j]) * float(values[j - 1]) ** 2
            cut[c, j] = int(np.argmin(candidates))
            cost[c, j] = candidates[cut[c, j]]
    c, j, bounds = int(np.argmin(cost[1:, m])) + 1, m, []
    while c > 0:
        bounds.append((starts[cut[c, j]], ends[j - 1]))
        j, c = cut[c, j], c - 1
    return [order[a:b] for a, b in reversed(bounds)]


def loss_agents(instances: InstanceSet) -> np.ndarray:
    """[N] agents of each instance that the loss averages over: those with at least one
    known future step, the ego aside (dipa.model.losses.batch_loss)."""
    return (instances.future_mask.any(-1) & ~instances.ego).sum(1)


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
