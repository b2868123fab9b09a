"""The batch-memory estimate against a measured training step, and the refusal it drives."""

import subprocess
import sys
from pathlib import Path

import pytest

from dipa.errors import UserInputError
from dipa.model.config import DiPAConfig
from dipa.training import memory

STEP = """
import resource, sys, torch
from dipa.model.config import DiPAConfig
from dipa.model.losses import batch_loss
from dipa.model.network import DiPA
from tests.dipa.model.helpers import random_batch
torch.set_num_threads(1)
b, a = int(sys.argv[1]), int(sys.argv[2])
cfg = DiPAConfig()
model = DiPA(cfg)
batch = random_batch(b=b, a=a)
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
batch_loss(model, batch, cfg).total.backward()
print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024)
"""


@pytest.mark.parametrize("b, a", [(256, 21), (512, 8)], ids=["21-agents", "8-agents"])
def test_the_estimate_covers_a_measured_step_without_being_far_above_it(b, a):
    out = subprocess.run([sys.executable, "-c", STEP, str(b), str(a)], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[3])
    measured = int(out.stdout.split()[-1])
    estimate = memory.batch_peak_bytes(DiPAConfig(), b, a)
    # above the step's own growth, and within 2x of it: a refusal must mean it would not fit
    assert measured <= estimate <= 2 * measured


def test_a_batch_beyond_the_available_memory_is_refused_with_a_size_that_fits(monkeypatch):
    monkeypatch.setattr(memory, "available_memory_bytes", lambda: 8 * 2**30)
    with pytest.raises(UserInputError, match=r"--batch-size 100000: one step on instances of 21 agents would take "
                                             r"about \d+ GB, and 8 GB is available; use --batch-size \d+ or less"):
        memory.check_batch_fits(DiPAConfig(), 100000, 21)
    memory.check_batch_fits(DiPAConfig(), 64, 21)
