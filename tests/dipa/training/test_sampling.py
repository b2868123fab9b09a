import itertools

import numpy as np
import pytest

from dipa.errors import UserInputError
from dipa.experiments.toy_fork import fork_instances
from dipa.training.sampling import mix_shares, width_groups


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


def _with_widths(widths: list[int]):
    """Instances whose first widths[n] agents are real (and have a known future)."""
    width = max(widths)
    data = fork_instances(len(widths), seed=0).pad_agents(width)
    data.agent_mask[:] = np.arange(width)[None] < np.asarray(widths)[:, None]
    data.future_mask[:] = data.agent_mask[..., None]
    return data


@pytest.mark.parametrize("widths, max_groups, expected", [
    # three groups: 4 x 1^2 + 2 x 2^2 + 2 x 9^2 = 174 pairs, against 8 x 81 = 648 in one batch
    pytest.param([9, 1, 2, 1, 9, 1, 2, 1], 3, [[1, 3, 5, 7], [2, 6], [0, 4]], id="three-widths-three-groups"),
    # two: the 1s and 2s together (6 x 4 + 2 x 81 = 186) beat the 2s with the 9s (4 + 4 x 81 = 328)
    pytest.param([9, 1, 2, 1, 9, 1, 2, 1], 2, [[1, 3, 5, 7, 2, 6], [0, 4]], id="two-groups-keep-the-wide-apart"),
    pytest.param([3, 3, 3], 3, [[0, 1, 2]], id="one-width-one-group"),
    pytest.param([5, 1], 1, [[1, 0]], id="one-group-asked"),
])
def test_width_groups_by_hand(widths, max_groups, expected):
    groups = width_groups(_with_widths(widths), max_groups)
    assert [g.tolist() for g in groups] == expected


def test_width_groups_cover_a_batch_once_at_the_least_padding_of_any_three_cuts():
    widths = np.random.default_rng(0).integers(1, 22, 24)
    groups = width_groups(_with_widths(widths.tolist()))
    assert sorted(np.concatenate(groups).tolist()) == list(range(24))
    ordered = np.sort(widths)

    def pairs(cuts):       # groups of the sorted widths between cuts, each padded to its widest
        bounds = [0, *cuts, len(ordered)]
        return sum((b - a) * int(ordered[b - 1]) ** 2 for a, b in itertools.pairwise(bounds) if b > a)

    least = min(pairs(c) for c in itertools.combinations_with_replacement(range(1, len(ordered)), 2))
    assert sum(len(g) * int(widths[g].max()) ** 2 for g in groups) == least


@pytest.mark.parametrize("shares", [None, [0.5, 0.5]], ids=["one-pass", "mixed"])
def test_a_stores_batches_read_ahead_are_the_in_memory_batches_in_order(tmp_path, shares):
    from dipa.data.instance_store import write_store
    from dipa.training.sampling import BatchSampler

    parts = [fork_instances(40, seed=0), fork_instances(30, seed=1)]
    stores = [write_store(tmp_path / f"s{i}", [p]) for i, p in enumerate(parts)]
    in_memory = list(BatchSampler(parts, 16, shares).epoch(3, 1))
    from_store = list(BatchSampler(stores, 16, shares).epoch(3, 1))
    assert len(from_store) == len(in_memory) == 5
    for a, b in zip(from_store, in_memory):
        np.testing.assert_array_equal(a.history[:, :b.history.shape[1]], b.history)
        np.testing.assert_array_equal(a.track_ids[:, 0], b.track_ids[:, 0])
    # a consumer that stops early leaves no reader thread behind
    import threading

    batches = BatchSampler(stores, 16, shares).epoch(3, 1)
    np.testing.assert_array_equal(next(batches).track_ids[:, 0], in_memory[0].track_ids[:, 0])
    assert any(t.name.startswith("dipa-batch-reader") for t in threading.enumerate())
    batches.close()
    assert not any(t.name.startswith("dipa-batch-reader") for t in threading.enumerate())
