"""Training lands on similar quality whatever the seed or the number of torch threads.

Float rounding differs between thread counts, and with the paper's raw m^2 L_MSE such
differences decided the result (20-70 % apart in val minFDE). At full scale the shipped
recipe keeps seeds within 6 % and 1 vs 2 threads within 7.5 % per epoch (assets README).
This small case (24 minutes of real SUMO traffic, 3 epochs) overfits after the first
epoch at the default learning rate (runs up to 16 % apart), so it trains at 1e-4, where
measured runs ended 0.2 % apart for 1 vs 2 threads and 10.8 % apart across seeds (seed 1
is 7 % behind from the first epoch on): the
test asks 10 % for threads and 15 % for seeds, and a training loss that falls every epoch.

The split is by track here: a time split's validation block holds only 24 s of each
shard, a few dozen vehicles, so its minFDE is itself noisy; this test is about training,
and the track split spreads validation over the whole recording.
"""

import itertools
import json

import pytest
import torch

from cosim.generation import ShardTask, generate_shard
from dipa.data.datasets import load_instances
from dipa.data.specs import parse_spec
from dipa.model.config import DiPAConfig
from dipa.training.trainer import TrainConfig, train

pytestmark = [pytest.mark.integration, pytest.mark.slow]

RUNS = {"seed-0-1-thread": (0, 1), "seed-0-2-threads": (0, 2), "seed-1": (1, 1), "seed-2": (2, 1)}


@pytest.fixture(scope="module")
def histories(tmp_path_factory):
    shards = tmp_path_factory.mktemp("shards")
    for scenario in ("roundabout_1lane", "junction_priority", "t_junction"):
        for seed in (0, 1):
            generate_shard(ShardTask(scenario, seed, 4.0, str(shards), warmup_s=60.0))
    data = load_instances(parse_spec(f"sumo:{shards}?split=train&by=track"))
    val = load_instances(parse_spec(f"sumo:{shards}?split=val&by=track&hz=10"))
    threads_before = torch.get_num_threads()
    results = {}
    try:
        for name, (seed, threads) in RUNS.items():
            torch.set_num_threads(threads)
            out = tmp_path_factory.mktemp(name)
            train(out, DiPAConfig(hidden=32), TrainConfig(epochs=3, seed=seed, learning_rate=1e-4), [data], val,
                  progress=False)
            results[name] = json.loads((out / "history.json").read_text())["epochs"]
    finally:
        torch.set_num_threads(threads_before)
    # `pytest -s` shows the figures the assertions below judge
    print({name: [round(e["val"]["minFDE"], 3) for e in epochs] for name, epochs in results.items()})
    return results


def test_final_validation_min_fde_agrees_between_one_and_two_threads(histories):
    one, two = (histories[n][-1]["val"]["minFDE"] for n in ("seed-0-1-thread", "seed-0-2-threads"))
    assert max(one, two) <= 1.1 * min(one, two), (one, two)


def test_final_validation_min_fde_agrees_across_seeds(histories):
    final = {name: histories[name][-1]["val"]["minFDE"] for name in ("seed-0-1-thread", "seed-1", "seed-2")}
    assert max(final.values()) <= 1.15 * min(final.values()), final


@pytest.mark.parametrize("name", list(RUNS))
def test_training_loss_falls_every_epoch(histories, name):
    losses = [e["train_loss"] for e in histories[name]]
    assert all(b < a for a, b in itertools.pairwise(losses)), losses
