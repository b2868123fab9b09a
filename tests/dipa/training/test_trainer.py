import json

import pytest
import torch

from dipa.errors import UserInputError
from dipa.experiments.toy_fork import fork_instances
from dipa.model.checkpoint import read_checkpoint
from dipa.model.config import DiPAConfig
from dipa.training.sampling import BatchSampler
from dipa.training.trainer import TrainConfig, train

CFG = DiPAConfig(hidden=16, modes=2)


@pytest.fixture(scope="module")
def data():
    return fork_instances(96, seed=0), fork_instances(32, seed=1)


def test_writes_config_checkpoints_and_history(tmp_path, data):
    train(tmp_path, CFG, TrainConfig(epochs=2, batch_size=32), [data[0]], data[1], progress=False)
    assert {p.name for p in tmp_path.iterdir()} >= {"config.json", "last.pt", "best.pt", "history.json"}
    assert len(json.loads((tmp_path / "history.json").read_text())["epochs"]) == 2
    assert json.loads((tmp_path / "config.json").read_text())["model"]["hidden"] == 16


def test_resume_gives_the_same_weights_as_one_run(tmp_path, data):
    straight, resumed = tmp_path / "a", tmp_path / "b"
    train(straight, CFG, TrainConfig(epochs=3, batch_size=32), [data[0]], data[1], progress=False)
    train(resumed, CFG, TrainConfig(epochs=2, batch_size=32), [data[0]], data[1], progress=False)
    train(resumed, CFG, TrainConfig(epochs=3, batch_size=32), [data[0]], data[1], progress=False)
    a, b = read_checkpoint(straight / "last.pt"), read_checkpoint(resumed / "last.pt")
    assert b["epoch"] == 2
    for k in a["state_dict"]:
        torch.testing.assert_close(a["state_dict"][k], b["state_dict"][k])


def test_resume_with_another_config_is_refused(tmp_path, data):
    train(tmp_path, CFG, TrainConfig(epochs=1, batch_size=32), [data[0]], data[1], progress=False)
    with pytest.raises(UserInputError, match="another model config"):
        train(tmp_path, DiPAConfig(hidden=8, modes=2), TrainConfig(epochs=2, batch_size=32),
              [data[0]], data[1], progress=False)


def test_mixing_draws_each_source_by_share(data):
    big, small = fork_instances(200, seed=3), data[1]
    sampler = BatchSampler([big, small], batch_size=100, shares=[0.5, 0.5])
    from_small = sum(int((b.scene[:, None] == small.scene[None]).any(1).sum()) for b in sampler.epoch(0, 0))
    total = len(sampler) * 100
    assert abs(from_small / total - 0.5) < 0.1
