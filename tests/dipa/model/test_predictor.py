import pytest
import torch

from dipa.model.predictor import CPU_PAIRS_PER_CALL, DiPAPredictor
from tests.dipa.model.helpers import random_batch, small_model


# 5 instances of 5 agents hold 25 pairs each: 60 pairs take two instances per call
@pytest.mark.parametrize("pairs_per_call, calls", [(25, 5), (60, 3), (10**9, 1)],
                         ids=["an-instance-per-call", "two-per-call", "one-call"])
@pytest.mark.parametrize("targets_only", [False, True], ids=["all-agents", "targets-only"])
def test_a_batch_split_into_calls_predicts_as_one_call(pairs_per_call, calls, targets_only):
    model, batch = small_model(), random_batch(b=5, a=5)
    with torch.inference_mode():
        whole = model(batch, targets_only=targets_only).reblend(0.3)
    seen = []
    model.register_forward_hook(lambda module, args, out: seen.append(args[0].size))
    split = DiPAPredictor(model, k_n=0.3, pairs_per_call=pairs_per_call).predict(batch, targets_only=targets_only)
    assert len(seen) == calls and sum(seen) == 5
    for field in ("means", "scales", "rho", "weights", "weights_s", "weights_n", "log_weights_n"):
        torch.testing.assert_close(getattr(split, field), getattr(whole, field), rtol=1e-5, atol=1e-6)


def test_the_cpu_caps_calls_by_default_and_a_given_cap_holds():
    assert DiPAPredictor(small_model()).pairs_per_call == CPU_PAIRS_PER_CALL
    assert DiPAPredictor(small_model(), pairs_per_call=7).pairs_per_call == 7
