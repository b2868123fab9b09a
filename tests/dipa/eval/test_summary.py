"""The typed metrics summary: hand-computed values, the INTERPRET rule on the recorded
heading, accumulation in parts, and the JSON form."""

import math

import pytest
import torch

from dipa.eval import summary as metrics_summary
from dipa.eval.evaluation import TargetPredictions
from dipa.eval.summary import MetricsAccumulator, MetricsSummary, instance_metrics, summarise


def one_mode(ends: list[tuple[float, float]], end_yaw: list[float], end_speed: list[float],
             steps: int = 10) -> TargetPredictions:
    """N instances that stand still at the origin; one mode each moving linearly to `ends`."""
    n = len(ends)
    frac = torch.arange(1, steps + 1, dtype=torch.float64) / steps
    mu = torch.tensor(ends, dtype=torch.float64)[:, None, None, :] * frac[None, None, :, None]
    return TargetPredictions(mu, torch.ones(n, 1, steps, 2, dtype=torch.float64), torch.zeros(n, 1, steps),
                             torch.ones(n, 1, dtype=torch.float64), torch.zeros(n, steps, 2, dtype=torch.float64),
                             torch.ones(n, steps, dtype=torch.bool), torch.tensor(end_yaw, dtype=torch.float64),
                             torch.tensor(end_speed, dtype=torch.float64))


def test_hand_computed_displacements():
    s = summarise(one_mode([(3.0, 4.0), (1.0, 0.0)], [0.0, 0.0], [0.0, 0.0]))
    assert s.n_instances == 2 and s.k == 1
    assert s.min_fde == pytest.approx((5.0 + 1.0) / 2)
    assert s.min_ade == pytest.approx((5.0 * 5.5 / 10 + 1.0 * 5.5 / 10) / 2)   # mean of t/10 over t = 1..10
    assert s.miss_rate == pytest.approx(0.5)                                      # only the 5 m miss is > 2 m
    assert s.pred_rms == {1.0: pytest.approx(math.sqrt((25.0 + 1.0) / 2))}


@pytest.mark.parametrize("end_yaw, end_speed, missed", [
    pytest.param(math.pi / 2, 11.0, 0.0, id="heading-north-fast: 1.8 m ahead is within 2 m"),
    pytest.param(math.pi / 2, 0.0, 1.0, id="heading-north-slow: 1.8 m ahead is beyond 1 m"),
    pytest.param(0.0, 11.0, 1.0, id="heading-east: 1.8 m to the side is beyond 1 m"),
])
def test_interpret_miss_rule_reads_the_recorded_heading(end_yaw, end_speed, missed):
    # the ground truth stands still, so its own motion says nothing about its heading
    s = summarise(one_mode([(0.0, 1.8)], [end_yaw], [end_speed]))
    assert s.miss_rate_interpret == missed


def test_adding_in_parts_gives_the_whole_summary():
    tp = one_mode([(3.0, 4.0), (1.0, 0.0), (0.0, 2.5)], [0.0, 1.0, 2.0], [1.0, 5.0, 12.0])
    acc = MetricsAccumulator()
    acc.add(tp.subset(slice(0, 1)))
    acc.add(tp.subset(slice(1, 3)))
    whole, parts = summarise(tp), acc.result()
    assert parts.n_instances == whole.n_instances == 3
    for name in ("min_ade", "min_fde", "miss_rate", "miss_rate_interpret", "brier_min_fde"):
        assert getattr(parts, name) == pytest.approx(getattr(whole, name), rel=1e-12), name
    assert parts.nll == pytest.approx(whole.nll, rel=1e-12)


def test_instance_values_do_not_depend_on_the_pass_size(monkeypatch):
    tp = one_mode([(3.0, 4.0), (1.0, 0.0), (0.0, 2.5)], [0.0, 1.0, 2.0], [1.0, 5.0, 12.0])
    whole = instance_metrics(tp)
    monkeypatch.setattr(metrics_summary, "METRIC_PASS_VALUES", 20)     # 10 steps, 1 mode: passes of 2 and 1
    passes = instance_metrics(tp)
    for name in ("full", "min_ade", "min_fde", "brier_min_fde", "missed_interpret", "sq_error", "nll", "mask"):
        torch.testing.assert_close(getattr(passes, name), getattr(whole, name), rtol=0, atol=0, equal_nan=True)


def test_json_form_uses_the_fields_names_and_reads_back():
    s = summarise(one_mode([(3.0, 4.0)], [0.0], [0.0]))
    data = s.to_json()
    assert data["minFDE"] == pytest.approx(5.0) and data["K"] == 1 and list(data["NLL"]) == ["1.0"]
    assert data["units"]["minFDE"] == "m"
    assert MetricsSummary.from_json(data | {"timeline": []}) == s


def test_no_fully_observed_instance_gives_none_not_nan():
    tp = one_mode([(3.0, 4.0)], [0.0], [0.0])
    tp.mask[:, -1] = False
    s = summarise(tp)
    assert s.min_fde is None and s.miss_rate_interpret is None and s.n_instances == 1
