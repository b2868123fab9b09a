"""Conflict risk from predicted mixtures, hand-made cases; realised footprint distance; scores."""

import numpy as np
import pytest

from dipa.eval.conflicts import (
    AgentMixture,
    brier,
    conflict_probabilities,
    conflict_probability,
    conflict_type,
    expected_calibration_error,
    mode_headings,
    realised_min_distance,
    roc_auc,
    sample_footprints,
)

T = 30


def straight(x0: float, y0: float, vx: float, vy: float, sigma: float = 0.05, k: int = 1) -> AgentMixture:
    """K identical modes along a constant-velocity path, isotropic sigma (m)."""
    t = np.arange(1, T + 1) * 0.1
    means = np.stack([x0 + vx * t, y0 + vy * t], -1)
    return AgentMixture(np.full(k, 1.0 / k), np.repeat(means[None], k, 0), np.full((k, T, 2), sigma),
                        np.zeros((k, T)), float(np.arctan2(vy, vx)), 4.5, 1.8)


def test_mode_headings_hold_through_still_steps():
    # mode 0 drives east 1 m, stands (a 7 mm step north-west), then north; mode 1 stands from
    # the start, so it keeps the heading now (0.3 rad) until it drives west
    means = np.array([[[1.0, 0.0], [0.995, 0.005], [0.995, 1.005]],
                      [[0.0, 0.01], [0.0, 0.0], [-1.0, 0.0]]])
    mixture = AgentMixture(np.array([0.5, 0.5]), means, np.ones((2, 3, 2)), np.zeros((2, 3)), 0.3, 4.5, 1.8)
    np.testing.assert_allclose(mode_headings(mixture, np.zeros(2)), [[0.0, 0.0, np.pi / 2], [0.3, 0.3, np.pi]])


def test_collision_course_is_near_certain_parallel_lanes_and_far_apart_near_zero():
    # two cars meeting at the origin in 2 s, one from the west, one from the south
    p, _ = conflict_probability(straight(-20, 0, 10, 0), np.array([-20.0, 0]),
                                straight(0, -20, 0, 10), np.array([0.0, -20]))
    assert p > 0.99
    # the same cars in parallel lanes 3.5 m apart (1.7 m between footprints)
    p, _ = conflict_probability(straight(-20, 0, 10, 0), np.array([-20.0, 0]),
                                straight(-20, 3.5, 10, 0), np.array([-20.0, 3.5]))
    assert p < 0.01
    # far apart: 200 m between them, driving away from each other
    p, _ = conflict_probability(straight(-100, 0, -10, 0), np.array([-100.0, 0]),
                                straight(100, 0, 10, 0), np.array([100.0, 0]))
    assert p == 0.0


def test_a_two_mode_agent_conflicts_with_its_mode_weight():
    """b turns into a's path with weight 0.3 and keeps clear with 0.7: P(conflict) ~ 0.3."""
    a = straight(-20, 0, 10, 0)
    t = np.arange(1, T + 1) * 0.1
    crossing = np.stack([np.zeros(T), -20 + 10 * t], -1)
    away = np.stack([np.zeros(T), -20 - 10 * t], -1)
    b = AgentMixture(np.array([0.3, 0.7]), np.stack([crossing, away]), np.full((2, T, 2), 0.05),
                     np.zeros((2, T)), np.pi / 2, 4.5, 1.8)
    p, se = conflict_probability(a, np.array([-20.0, 0]), b, np.array([0.0, -20]), samples=4000,
                                 rng=np.random.default_rng(1))
    assert abs(p - 0.3) < 3 * se and se < 0.01


def test_monte_carlo_error_against_a_large_sample_reference():
    """Uncertain near-miss (b crosses 6 m behind a's path, both 1 m uncertain): the default
    256 samples stay within 3 standard errors of a 20 000-sample reference."""
    a, b = straight(-20, 0, 10, 0, sigma=1.0), straight(6.0, -20, 0, 10, sigma=1.0)
    ref, ref_se = conflict_probability(a, np.array([-20.0, 0]), b, np.array([6.0, -20]), samples=20_000,
                                       rng=np.random.default_rng(7))
    p, se = conflict_probability(a, np.array([-20.0, 0]), b, np.array([6.0, -20]), rng=np.random.default_rng(3))
    assert 0.2 < ref < 0.8 and ref_se < 0.005 and abs(p - ref) < 3 * se


def test_seeded_estimates_repeat():
    args = (straight(-20, 0, 10, 0, 1.0), np.array([-20.0, 0]), straight(2, -20, 0, 10, 1.0), np.array([2.0, -20]))
    assert conflict_probability(*args, rng=np.random.default_rng(5)) == conflict_probability(
        *args, rng=np.random.default_rng(5))


def test_probabilities_without_the_least_distance_are_the_same_estimates():
    """least=False decides most samples by discs and skips pairs that cannot meet: the same
    probabilities and errors, to the last bit, for pairs decided every way."""
    rng = np.random.default_rng(11)
    agents = [straight(-20, 0, 10, 0), straight(-20, 1.0, 10, 0),               # overlapping all along
              straight(0, -20, 0, 10, 1.0), straight(-20, 3.5, 10, 0, 0.3),     # crossing; the next lane
              straight(150, 150, 10, 0, 1.0),                                    # far from all
              # corner to corner 0.42 m apart, centres 0.40 m beyond their discs: close to skipped
              straight(-20, 40, 10, 0, 0.01), straight(-15.2, 42.1, 10, 0, 0.01)]
    agents += [straight(*rng.uniform(-30, 30, 2), *rng.uniform(-10, 10, 2), sigma=1.5, k=2) for _ in range(8)]
    now = np.array([m.means[0, 0] - np.array([np.cos(m.yaw0), np.sin(m.yaw0)]) for m in agents])
    pairs = np.stack(np.triu_indices(len(agents), 1), 1)
    p, se, least = conflict_probabilities(agents, now, pairs, rng=np.random.default_rng(2))
    p_only, se_only, no_least = conflict_probabilities(agents, now, pairs, rng=np.random.default_rng(2), least=False)
    np.testing.assert_array_equal(p_only, p)
    np.testing.assert_array_equal(se_only, se)
    assert np.isnan(no_least).all() and not np.isnan(least).any()
    pair = {tuple(ab): k for k, ab in enumerate(pairs)}
    assert p[pair[0, 1]] == 1.0 and p[pair[5, 6]] == 1.0 and p[pairs[:, 1] == 4].max() == 0.0
    assert ((p > 0) & (p < 1)).sum() >= 5


def _mixed_agents() -> tuple[list[AgentMixture], np.ndarray]:
    """Agents with 1 to 6 modes of unequal weights, correlated spreads, some meeting."""
    rng = np.random.default_rng(4)
    agents = []
    for k in (1, 6, 2, 3, 1, 6, 4):
        base = straight(*rng.uniform(-15, 15, 2), *rng.uniform(-8, 8, 2), sigma=1.0, k=k)
        agents.append(AgentMixture(rng.dirichlet(np.ones(k)), base.means + rng.normal(0, 1.0, base.means.shape),
                                   base.scales, np.full((k, T), 0.4), base.yaw0, 4.5, 1.8))
    return agents, np.array([m.means[0, 0] for m in agents])


def test_sampling_all_agents_at_once_draws_what_one_agent_at_a_time_draws():
    agents, now = _mixed_agents()
    together = sample_footprints(agents, now, 64, np.random.default_rng(9))
    rng = np.random.default_rng(9)
    for i, m in enumerate(agents):
        alone = sample_footprints([m], now[i:i + 1], 64, rng)
        np.testing.assert_array_equal(together.paths[i], alone.paths[0])
        np.testing.assert_array_equal(together.yaws[i], alone.yaws[0])


def test_samples_take_each_mode_with_its_weight():
    # weights 0.1 / 0.9 on two modes 100 m apart: the share of samples on each is its weight
    a = straight(0, 0, 10, 0, k=2)
    a = AgentMixture(np.array([0.1, 0.9]), a.means + np.array([[0.0, 0.0], [0.0, 100.0]])[:, None, :],
                     a.scales, a.rho, a.yaw0, 4.5, 1.8)
    paths = sample_footprints([a], np.zeros((1, 2)), 4000, np.random.default_rng(0)).paths[0]
    assert (paths[:, 0, 1] > 50).mean() == pytest.approx(0.9, abs=0.015)


@pytest.mark.parametrize("least", [True, False], ids=["with-least-distance", "probabilities-only"])
def test_pairs_scored_together_equal_pairs_scored_one_at_a_time(least):
    agents, now = _mixed_agents()
    pairs = np.stack(np.triu_indices(len(agents), 1), 1)
    together = conflict_probabilities(agents, now, pairs, rng=np.random.default_rng(3), least=least)
    one_by_one = conflict_probabilities(agents, now, pairs, rng=np.random.default_rng(3), least=least, chunk=1)
    for x, y in zip(together, one_by_one):
        np.testing.assert_array_equal(x, y)
    assert ((together[0] > 0) & (together[0] < 1)).any()


def test_realised_distance_of_two_paths():
    t = np.arange(T) * 0.1
    a = np.stack([-20 + 10 * t, np.zeros(T)], -1)
    b = np.stack([-20 + 10 * t, np.full(T, 5.0)], -1)
    assert realised_min_distance(a, np.zeros(T), (4.5, 1.8), b, np.zeros(T), (4.5, 1.8)) == pytest.approx(3.2)


@pytest.mark.parametrize("yaw_b, kind", [
    pytest.param(0.2, "following", id="same-direction"), pytest.param(np.pi / 2, "crossing", id="right-angle"),
    pytest.param(0.8, "merging", id="45-degrees"), pytest.param(np.pi, "oncoming", id="opposite"),
])
def test_conflict_types(yaw_b, kind):
    assert conflict_type(0.0, yaw_b) == kind


def test_scores_by_hand():
    p, y = np.array([0.9, 0.8, 0.3, 0.1]), np.array([1, 0, 1, 0])
    assert brier(p, y) == pytest.approx((0.01 + 0.64 + 0.49 + 0.01) / 4)
    assert roc_auc(p, y) == pytest.approx(0.75)           # 3 of the 4 positive-negative pairs ranked right
    # a tie counts half: the positive 0.5 against the negatives 0.5 (tie) and 0.2 (right)
    assert roc_auc(np.array([0.5, 0.5, 0.2]), np.array([1, 0, 0])) == pytest.approx(0.75)
    assert roc_auc(np.array([0.4, 0.4, 0.4, 0.4]), np.array([1, 0, 1, 0])) == pytest.approx(0.5)
    # bins: [0.9] -> |0.9 - 1|, [0.8] -> |0.8 - 0|, [0.3] -> |0.3 - 1|, [0.1] -> |0.1 - 0|, each a quarter
    assert expected_calibration_error(p, y) == pytest.approx((0.1 + 0.8 + 0.7 + 0.1) / 4)


@pytest.mark.parametrize("p, y, expected", [
    # ranked 0.9 (hit), 0.8 (miss), 0.7 (hit): precision 1 at recall 1/2, 2/3 at recall 1
    pytest.param([0.9, 0.8, 0.7], [1, 0, 1], 0.5 * 1.0 + 0.5 * 2 / 3, id="hit-miss-hit"),
    pytest.param([0.1, 0.2, 0.9], [0, 0, 1], 1.0, id="the-one-hit-ranked-first"),
    # one threshold for all three: precision 1/3 at recall 1
    pytest.param([0.5, 0.5, 0.5], [1, 0, 0], 1 / 3, id="ties-are-one-threshold"),
])
def test_average_precision_by_hand(p, y, expected):
    from dipa.eval.conflicts import average_precision

    assert average_precision(np.array(p), np.array(y, bool)) == pytest.approx(expected)
