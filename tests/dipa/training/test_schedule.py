import pytest
import torch

from dipa.training.schedule import WeightAverage, learning_rate_factor


@pytest.mark.parametrize("step, expected", [
    pytest.param(0, 0.1, id="first-warm-up-step"),
    pytest.param(9, 1.0, id="end-of-warm-up"),
    pytest.param(10, 1.0, id="decay-starts-at-peak"),
    pytest.param(55, 0.05 + 0.95 * 0.5, id="half-way-through-decay"),
    pytest.param(100, 0.05, id="end-of-decay"),
    pytest.param(500, 0.05, id="past-the-end-stays-at-the-floor"),
])
def test_learning_rate_factor_by_hand(step, expected):
    # 100 steps, 10 % warm-up (10 steps), cosine to 5 % over the remaining 90
    assert learning_rate_factor(step, 100, 0.1, 0.05) == pytest.approx(expected)


def test_weight_average_ramps_up_then_follows_slowly():
    model = torch.nn.Linear(1, 1, bias=False)
    torch.nn.init.zeros_(model.weight)
    average = WeightAverage(model, decay=0.9)
    model.weight.data.fill_(1.0)
    average.update(model)          # decay min(0.9, 2/11): the average moves 9/11 of the way
    assert average.model.weight.item() == pytest.approx(9 / 11)
    for _ in range(100):
        average.update(model)
    assert average.model.weight.item() == pytest.approx(1.0, abs=1e-4)
    restored = WeightAverage(model, decay=0.9)
    restored.load_state_dict(average.state_dict())
    assert restored.updates == 101 and restored.model.weight.item() == average.model.weight.item()


def test_weight_average_refuses_a_decay_of_one():
    with pytest.raises(ValueError, match="decay"):
        WeightAverage(torch.nn.Linear(1, 1), decay=1.0)
