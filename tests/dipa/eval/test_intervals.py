"""Cluster-bootstrap intervals: the exact bootstrap distribution of small cases computed by
hand, paired differences that see a predictor made worse on purpose, and the intervals in
a summary and its JSON."""

import numpy as np
import pytest
import torch

from dipa.eval.evaluation import TargetPredictions
from dipa.eval.intervals import ClusterBootstrap, interval
from dipa.eval.summary import MetricsAccumulator, format_paired, paired_differences, summarise


@pytest.mark.parametrize("level, expected", [
    # three clusters of equal size with means 0, 1 and 2: a resample's mean is (sum of three
    # draws) / 3, whose sums 0..6 have probabilities 1, 3, 6, 7, 6, 3, 1 (/ 27). Cumulative:
    # 0.037, 0.148, 0.370, 0.630, 0.852, 0.963, 1.
    pytest.param(0.95, [0.0, 2.0], id="95%-the-all-alike-resamples-(3.7%-each-side)"),
    pytest.param(0.90, [1 / 3, 5 / 3], id="90%-sums-1-and-5"),
    pytest.param(0.50, [2 / 3, 4 / 3], id="50%-sums-2-and-4"),
])
def test_bootstrap_of_three_clusters_matches_its_distribution_by_hand(level, expected):
    boot = ClusterBootstrap(3, seed=1, replicates=40_000)
    reps = boot.ratio(np.array([0.0, 10.0, 20.0]), np.array([10.0, 10.0, 10.0]))
    np.testing.assert_allclose(interval(reps, level), expected, atol=1e-9)


def test_unequal_clusters_weigh_by_their_size():
    # clusters (sum 2, n 2) and (sum 3, n 1): resamples AA, AB/BA, BB have means 1, 5/3, 3
    reps = ClusterBootstrap(2, seed=0, replicates=20_000).ratio(np.array([2.0, 3.0]), np.array([2.0, 1.0]))
    assert set(np.round(reps, 9)) == {1.0, round(5 / 3, 9), 3.0}
    assert np.mean(np.isclose(reps, 5 / 3)) == pytest.approx(0.5, abs=0.02)


def test_strata_keep_each_strata_share():
    # stratum a holds clusters of mean 0 and 0, stratum b of mean 10 and 10: within-stratum
    # resamples always hold two of each, so the pooled mean never moves
    reps = ClusterBootstrap(4, replicates=500, strata=np.array(["a", "a", "b", "b"])).ratio(
        np.array([0.0, 0.0, 10.0, 10.0]), np.ones(4))
    np.testing.assert_allclose(reps, 5.0)


def noisy_predictions(n: int, shift_m: float, seed: int = 0) -> TargetPredictions:
    """n straight-line futures and one mode near each, `shift_m` further along x."""
    g = torch.Generator().manual_seed(seed)
    steps = 10
    gt = torch.cumsum(torch.ones(n, steps, 2, dtype=torch.float64), 1) * torch.rand(n, 1, 1, generator=g)
    mu = (gt + 0.5 * torch.randn(n, steps, 2, generator=g, dtype=torch.float64))[:, None]
    mu[..., 0] += shift_m
    return TargetPredictions(mu, torch.ones(n, 1, steps, 2, dtype=torch.float64), torch.zeros(n, 1, steps),
                             torch.ones(n, 1, dtype=torch.float64), gt, torch.ones(n, steps, dtype=torch.bool),
                             torch.zeros(n, dtype=torch.float64), torch.ones(n, dtype=torch.float64))


CLUSTERS = np.repeat([f"rec@{b}" for b in range(20)], 20)


def accumulated(tp: TargetPredictions) -> MetricsAccumulator:
    acc = MetricsAccumulator()
    acc.add(tp, CLUSTERS)
    return acc


def test_a_predictor_made_worse_on_purpose_has_a_paired_interval_above_zero():
    good = noisy_predictions(400, 0.0)
    worse = TargetPredictions(good.mu + torch.tensor([0.5, 0.0], dtype=torch.float64), *(
        getattr(good, f) for f in ("sigma", "rho", "weights", "gt", "mask", "end_yaw", "end_speed")))
    paired = paired_differences({"good": accumulated(good).sums, "worse": accumulated(worse).sums})
    fde = paired["differences"]["worse"]["minFDE"]
    assert paired["reference"] == "good" and paired["n_clusters"] == 20
    assert 0.0 < fde["ci95"][0] < fde["difference"] < fde["ci95"][1]
    assert paired["differences"]["worse"]["NLL"]["1.0"]["ci95"][0] > 0.0
    assert "minFDE +" in format_paired(paired) and "*" in format_paired(paired)


def test_the_same_predictor_twice_differs_by_exactly_nothing():
    tp = noisy_predictions(400, 0.0)
    d = paired_differences({"a": accumulated(tp).sums, "b": accumulated(tp).sums})["differences"]["b"]["minADE"]
    assert d == {"difference": 0.0, "ci95": [0.0, 0.0]}


def test_predictors_on_other_instances_are_not_paired():
    a, b = accumulated(noisy_predictions(400, 0.0)), MetricsAccumulator()
    b.add(noisy_predictions(380, 0.0), CLUSTERS[:380])
    assert "skipped" in paired_differences({"a": a.sums, "b": b.sums})["differences"]["b"]


def test_summary_carries_intervals_around_its_values_in_its_json():
    s = summarise(noisy_predictions(400, 0.3), clusters=CLUSTERS)
    assert s.n_clusters == 20
    lo, hi = s.ci95["minFDE"]
    assert lo < s.min_fde < hi
    payload = s.to_json()
    assert payload["ci95"]["NLL"]["1.0"][0] < payload["NLL"]["1.0"] < payload["ci95"]["NLL"]["1.0"][1]
    assert payload["n_clusters"] == 20


def test_one_cluster_gives_no_interval():
    assert summarise(noisy_predictions(50, 0.0)).ci95 is None


def test_intervals_are_the_same_for_the_same_seed():
    a = summarise(noisy_predictions(400, 0.0), clusters=CLUSTERS, seed=3).ci95
    assert a == summarise(noisy_predictions(400, 0.0), clusters=CLUSTERS, seed=3).ci95
    assert a != summarise(noisy_predictions(400, 0.0), clusters=CLUSTERS, seed=4).ci95

