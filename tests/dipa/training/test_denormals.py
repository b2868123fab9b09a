import pytest
import torch

from dipa.training.denormals import denormals_flushed

TINY = torch.finfo(torch.float32).tiny      # the smallest normal float32, 1.2e-38


def product_of_two_small_numbers() -> float:
    # 1e-20 * 1e-20 = 1e-40: a denormal float32, which a flushing CPU writes as zero
    return float(torch.tensor([1e-20]) * torch.tensor([1e-20]))


def test_denormal_results_are_zero_inside_and_kept_again_after():
    assert 0.0 < product_of_two_small_numbers() < TINY
    with denormals_flushed() as supported:
        if not supported:
            pytest.skip("this CPU cannot flush denormal numbers")
        assert product_of_two_small_numbers() == 0.0
    assert 0.0 < product_of_two_small_numbers() < TINY


def test_the_mode_is_turned_off_when_training_fails():
    with pytest.raises(RuntimeError), denormals_flushed():
        raise RuntimeError("a failed epoch")
    assert product_of_two_small_numbers() > 0.0
