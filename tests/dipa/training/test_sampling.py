import numpy as np
import pytest

from dipa.errors import UserInputError
from dipa.experiments.toy_fork import fork_instances
from dipa.training.sampling import BatchSampler, mix_shares


@pytest.mark.parametrize("mix, schemes, expected", [
    pytest.param([], ["interaction", "sumo"], None, id="no-mix-one-pass"),
    pytest.param(["sumo=0.5"], ["interaction", "sumo"], [0.5, 0.5], id="named-and-rest"),
    pytest.param(["sumo=0.6"], ["interaction", "sumo", "sumo"], [0.4, 0.3, 0.3], id="split-among-a-schemes-sources"),
    pytest.param(["sumo=0.2", "interaction=0.8"], ["interaction", "sumo"], [0.8, 0.2], id="all-named"),
])
def test_mix_shares(mix, schemes, expected):
    shares = mix_shares(mix, schemes)
    assert shares == (None if expected is None else pytest.approx(expected))


@pytest.mark.parametrize("mix, message", [
    pytest.param(["sumo=1.5"], "SHARE in [0, 1]", id="share-above-one"),
    pytest.param(["sumo=nan"], "SHARE in [0, 1]", id="share-nan"),
    pytest.param(["ngsim=0.5"], "no --data source uses scheme 'ngsim'", id="unknown-scheme"),
    pytest.param(["sumo=0.3", "interaction=0.3"], "sum to 0.6", id="named-shares-short-of-one"),
])
def test_mix_shares_rejects(mix, message):
    with pytest.raises(UserInputError, match=message.replace("[", r"\[").replace("]", r"\]")):
        mix_shares(mix, ["interaction", "sumo"])


def test_bucketing_groups_similar_widths_and_keeps_the_epochs_instances():
    data = fork_instances(256, seed=0).pad_agents(8)     # 1 to 8 agents per instance
    widths = np.random.default_rng(0).integers(1, data.agent_mask.shape[1] + 1, len(data))
    data.agent_mask[:] = np.arange(data.agent_mask.shape[1])[None] < widths[:, None]
    data.frame[:] = np.arange(len(data))            # an id per instance
    plain = list(BatchSampler([data], 16).epoch(0, 0))
    bucketed = list(BatchSampler([data], 16, bucket=True).epoch(0, 0))
    assert sorted(np.concatenate([b.frame for b in bucketed])) == sorted(np.concatenate([b.frame for b in plain]))

    def padding(batches):   # agents a batch pads beyond its instances' own, summed
        return sum(int((b.agent_mask.sum(1).max() - b.agent_mask.sum(1)).sum()) for b in batches)

    assert padding(bucketed) < padding(plain) / 3


def test_bucketing_a_mix_of_sources_keeps_the_draws_and_sorts_each_batch_by_width():
    sources = []
    for k, n in enumerate((120, 40)):
        data = fork_instances(n, seed=k).pad_agents(6)
        widths = np.random.default_rng(k).integers(1, 7, n)
        data.agent_mask[:] = np.arange(6)[None] < widths[:, None]
        data.frame[:] = 1000 * k + np.arange(n)          # source and index in one id
        sources.append(data)
    plain = list(BatchSampler(sources, 16, shares=[0.75, 0.25], steps_per_epoch=12).epoch(3, 0))
    bucketed = list(BatchSampler(sources, 16, shares=[0.75, 0.25], steps_per_epoch=12, bucket=True).epoch(3, 0))
    assert sorted(np.concatenate([b.frame for b in bucketed])) == sorted(np.concatenate([b.frame for b in plain]))
    for b in bucketed:      # a pool sorted by agent count, cut into batches
        assert (np.diff(b.agent_mask.sum(1)) >= 0).all()


def _with_loss_agents(counts: list[int], width: int = 4):
    """Instances whose first counts[n] agents have a known future (the agents a loss averages over)."""
    data = fork_instances(len(counts), seed=0).pad_agents(width)
    data.agent_mask[:] = True
    data.future_mask[:] = (np.arange(width)[None] < np.asarray(counts)[:, None])[..., None]
    return data


@pytest.mark.parametrize("rows, scale", [
    pytest.param([0, 1], 0.5, id="two-lone-agents-half"),            # 2 agents / (2 instances x 2 on average)
    pytest.param([2, 3], 1.5, id="two-crowded-instances-one-and-a-half"),   # 6 / (2 x 2)
    pytest.param([0, 3], 1.0, id="a-mixed-pair-as-random"),
])
def test_a_bucketed_batch_weighs_its_agents_as_a_random_batch_would(rows, scale):
    data = _with_loss_agents([1, 1, 3, 3])      # 2 loss agents per instance on average
    sampler = BatchSampler([data], 2, bucket=True)
    assert sampler.loss_agents_per_instance == 2.0
    assert sampler.loss_scale(data.subset(np.array(rows))) == pytest.approx(scale)
    assert BatchSampler([data], 2).loss_scale(data.subset(np.array(rows))) == 1.0    # random batches: as before


def test_a_mix_weighs_each_sources_agents_by_its_share():
    lone, crowded = _with_loss_agents([1, 1]), _with_loss_agents([3, 3])
    sampler = BatchSampler([lone, crowded], 4, shares=[0.75, 0.25], steps_per_epoch=2, bucket=True)
    assert sampler.loss_agents_per_instance == pytest.approx(0.75 * 1 + 0.25 * 3)
    assert sampler.loss_scale(lone) == pytest.approx(1 / 1.5)
