"""Data-parallel training in two real CPU processes (gloo) against one process."""

import os
import socket
import subprocess
import sys
from dataclasses import replace

import pytest
import torch
import torch.multiprocessing as mp

from dipa.experiments.toy_fork import fork_instances
from dipa.model.checkpoint import read_checkpoint
from dipa.model.config import DiPAConfig
from dipa.training.trainer import TrainConfig, train
from tests.dipa.training.convoys import convoy_instances

pytestmark = [pytest.mark.integration, pytest.mark.slow]

CFG = DiPAConfig(hidden=16, modes=2)
# 2 epochs of 3 batches; batch 35 does not split evenly over two processes
RUN = TrainConfig(epochs=2, batch_size=35, seed=4)
# --bucket: each process's share of a batch in groups of 1 to 8 agents
CONVOYS = [1, 1, 2, 3, 7, 1, 2, 1, 4, 1, 5, 2, 1, 3, 1, 6, 1, 2, 1, 3, 2, 1, 4, 1, 2, 1, 3, 1, 8, 1, 2, 1, 1, 3, 2, 1]


def _data(bucket: bool):
    """(training, validation) instances: single cars on a fork, or convoys of several widths."""
    if bucket:
        return convoy_instances(CONVOYS), convoy_instances([1, 2, 3])
    return fork_instances(96, seed=0), fork_instances(32, seed=1)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, out: str, bucket: bool) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port))
    torch.set_num_threads(1)
    training, val = _data(bucket)
    train(__import__("pathlib").Path(out), CFG, replace(RUN, bucket_batches=bucket), [training], val, progress=False)
    torch.distributed.destroy_process_group()


@pytest.mark.parametrize("bucket", [pytest.param(False, id="whole-batches"), pytest.param(True, id="split-by-width")])
def test_two_processes_train_the_model_one_process_trains(tmp_path, bucket):
    one, two = tmp_path / "one", tmp_path / "two"
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    training, val = _data(bucket)
    try:
        train(one, CFG, replace(RUN, bucket_batches=bucket), [training], val, progress=False)
    finally:
        torch.set_num_threads(threads)
    mp.start_processes(_worker, args=(2, _free_port(), str(two), bucket), nprocs=2, start_method="spawn")
    a, b = read_checkpoint(one / "last.pt"), read_checkpoint(two / "last.pt")
    assert b["provenance"]["processes"] == 2 and a["provenance"]["processes"] == 1
    for name, weight in a["state_dict"].items():
        torch.testing.assert_close(b["state_dict"][name], weight, atol=1e-5, rtol=1e-4, msg=name)
    assert [e["train_loss"] for e in __import__("json").loads(b["history"])] == pytest.approx(
        [e["train_loss"] for e in __import__("json").loads(a["history"])], rel=1e-5)


def test_torchrun_starts_the_train_command_on_two_processes(interaction_dir, tmp_path):
    d = interaction_dir / "recorded_trackfiles" / "Roundabout_v1_0_excerpt"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
           "-m", "dipa_sumo.cli", "train", "--data", f"interaction:{d}?split=train", "--val",
           f"interaction:{d}?split=val", "--out", str(tmp_path / "run"), "--epochs", "1", "--hidden", "8",
           "--threads", "1"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert read_checkpoint(tmp_path / "run" / "last.pt")["provenance"]["processes"] == 2
    assert done.stdout.count("checkpoints in") == 1      # one process reports
