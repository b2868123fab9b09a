"""Conflict scoring over prediction blocks and realised tracks, on hand-made traffic."""

import numpy as np
import pandas as pd
import pytest

from dipa.data.batch import collate
from dipa.data.instances import WindowConfig, make_instances
from dipa.eval.conflict_scoring import score_conflicts, summarise_conflicts
from dipa.io.prediction_file import world_block
from dipa.predictors.constant_velocity import ConstantVelocity
from tests.conftest import straight_track


def blocks_for(tracks: pd.DataFrame, frame: int) -> list[dict]:
    anchors = tracks[tracks["frame"] == frame][["scene", "track_id", "frame"]]
    inst = make_instances(tracks, WindowConfig(), anchors=anchors)
    batch = collate(inst)
    pred = ConstantVelocity(30).predict(batch, targets_only=True)
    return [world_block("cv", np.arange(len(inst)), inst, batch, pred)]


def test_collision_course_is_predicted_and_realised_parallel_lanes_are_neither():
    frames = range(60)
    tracks = pd.concat([
        straight_track("west", -30, 0, 10, 0, frames),       # reaches the origin at frame 30
        straight_track("south", 0, -30, 0, 10, frames),      # and so does this one: a crossing crash
        straight_track("lane2", -30, 6, 10, 0, frames),      # parallel to `west`, 6 m to its left
    ])
    pairs = score_conflicts(blocks_for(tracks, 9), tracks).set_index(["track_a", "track_b"])
    crash = pairs.loc[("south", "west")] if ("south", "west") in pairs.index else pairs.loc[("west", "south")]
    assert crash["probability"] > 0.9 and crash["realised"] and crash["type"] == "crossing"
    parallel = pairs.loc[("lane2", "west")] if ("lane2", "west") in pairs.index else pairs.loc[("west", "lane2")]
    assert parallel["probability"] < 0.05 and not parallel["realised"] and parallel["type"] == "following"
    assert parallel["realised_min_distance_m"] == pytest.approx(4.0)   # 6 m apart, 2 m wide


def test_blocks_that_cut_through_one_prediction_time_lose_no_pair():
    # evaluate --workers hands back one block per worker share: the same pairs, same draws
    frames = range(60)
    tracks = pd.concat([straight_track("west", -30, 0, 10, 0, frames), straight_track("south", 0, -30, 0, 10, frames),
                        straight_track("lane2", -30, 6, 10, 0, frames)])
    (whole,) = blocks_for(tracks, 9)
    split = [whole.subset(np.array([0])), whole.subset(np.array([1, 2]))]
    pd.testing.assert_frame_equal(score_conflicts(split, tracks), score_conflicts([whole], tracks))
    assert len(score_conflicts(split, tracks)) == 2     # south and lane2 lie more than 30 m apart


def _crossing_traffic() -> pd.DataFrame:
    """Twelve cars on crossing and parallel lines, some meeting, over 90 frames."""
    rng = np.random.default_rng(6)
    cars = []
    for k in range(12):
        heading = rng.choice([0.0, np.pi / 2, np.pi, -np.pi / 2]) + rng.normal(0, 0.05)
        speed = rng.uniform(5, 12)
        start = -speed * 3.0 * np.array([np.cos(heading), np.sin(heading)]) + rng.normal(0, 3, 2)
        cars.append(straight_track(f"c{k}", *start, speed * np.cos(heading), speed * np.sin(heading), range(90)))
    return pd.concat(cars)


def test_prediction_times_scored_together_equal_them_scored_one_by_one():
    tracks = _crossing_traffic()
    ticks = [blocks_for(tracks, f)[0] for f in range(9, 50, 5)]
    together = score_conflicts(ticks, tracks, seed=np.random.default_rng(4))
    rng = np.random.default_rng(4)
    one_by_one = pd.concat([score_conflicts([t], tracks, seed=rng) for t in ticks], ignore_index=True)
    pd.testing.assert_frame_equal(together, one_by_one)
    assert together["frame"].nunique() == len(ticks) and together["realised"].any()
    assert together["pet_s"].notna().any() and together["ttc_s"].notna().any()


def test_censored_pairs_are_not_scored():
    tracks = pd.concat([straight_track("a", -30, 0, 10, 0, range(60)),
                        straight_track("b", 0, -30, 0, 10, range(25))])     # b's track ends early
    assert score_conflicts(blocks_for(tracks, 9), tracks).empty


def test_summary_scores_and_nulls():
    pairs = pd.DataFrame({"predictor": "cv", "type": ["crossing", "crossing", "following"],
                          "probability": [0.9, 0.2, 0.1], "realised": [True, False, False]})
    s = summarise_conflicts(pairs)["cv"]
    assert s["n_pairs"] == 3 and s["n_realised"] == 1 and s["auc"] == 1.0
    assert s["brier"] == pytest.approx((0.01 + 0.04 + 0.01) / 3)
    assert s["by_type"]["following"]["auc"] is None                    # one outcome only


def test_scores_carry_intervals_over_clusters_of_pairs():
    # two minutes: in the first the predictor ranks its one conflict first, in the second last
    pairs = pd.DataFrame({"predictor": "cv", "type": "crossing", "frame": [0, 0, 0, 600, 600, 600],
                          "probability": [0.9, 0.2, 0.1, 0.1, 0.2, 0.3], "realised": [1, 0, 0, 1, 0, 0]})
    pairs["realised"] = pairs["realised"].astype(bool)
    s = summarise_conflicts(pairs, clusters=lambda g: (g["frame"] // 600).to_numpy())["cv"]
    assert s["n_clusters"] == 2 and s["n_realised"] == 2
    # resamples: the first minute twice (AUC 1), the second twice (AUC 0), or both: 0.9 above
    # all four non-conflicts, 0.1 tied with one of them, so (4 + 0.5) / 8
    assert s["ci95"]["auc"] == [0.0, 1.0] and s["auc"] == pytest.approx(4.5 / 8)
    lo, hi = s["ci95"]["brier"]
    assert lo < s["brier"] < hi
    assert summarise_conflicts(pairs, clusters=lambda g: np.zeros(len(g)))["cv"]["ci95"] is None


def test_times_to_collision_of_several_pairs_by_hand():
    from dipa.eval.conflict_scoring import times_to_collision

    # cars 4 x 2 m: a eastwards and b westwards at 10 m/s, 24 m apart, so their bumpers meet
    # after 20 m, in 1.0 s; c beside a, 10 m north; d 3 m ahead of a (overlapping it now),
    # 17 m from b's rear: touching once 18 m closer, after 0.9 s
    xy = np.array([[0.0, 0.0], [24.0, 0.0], [0.0, 10.0], [3.0, 0.0]])
    velocity = np.array([[10.0, 0.0], [-10.0, 0.0], [10.0, 0.0], [10.0, 0.0]])
    yaw = np.array([0.0, np.pi, 0.0, 0.0])
    pairs = np.array([[0, 1], [0, 2], [0, 3], [1, 3], [1, 0]])
    ttc = times_to_collision(xy, velocity, yaw, np.full(4, 4.0), np.full(4, 2.0), 30, pairs)
    np.testing.assert_allclose(ttc, [1.0, np.nan, np.nan, 0.9, 1.0])


def test_post_encroachment_times_of_several_pairs_by_hand():
    from dipa.eval.conflict_scoring import post_encroachment_times

    # a crosses the origin at step 10, b (northwards) at step 25; the closest moments in time
    # at which their centres are within 1 m: a at (1, 0) at step 11, b at (0, 0) at step 25.
    # c runs parallel to a, 5 m north: it never crosses a, and is within 1 m of b at best
    # 19 steps apart (c at (0, 5) at step 10, b at (0, 4) at step 29)
    t = np.arange(31)
    a = np.stack([-10.0 + t, np.zeros(31)], -1)
    b = np.stack([np.zeros(31), -25.0 + t], -1)
    pet = post_encroachment_times(np.stack([a, b, a + [0.0, 5.0]]), np.array([[0, 1], [0, 2], [2, 1], [1, 0]]))
    np.testing.assert_allclose(pet, [1.4, np.nan, 1.9, 1.4])


def test_a_weighted_resample_scores_as_the_repeated_pairs_do():
    from dipa.eval.conflict_scoring import _weighted_scores
    from dipa.eval.conflicts import average_precision, brier, expected_calibration_error, roc_auc

    rng = np.random.default_rng(0)
    p = np.sort(np.round(rng.random(60), 1))          # rounded: tied probabilities on purpose
    y = rng.random(60) < p
    w = rng.integers(0, 3, size=(5, 60)).astype(float)
    got = _weighted_scores(p, y, w)
    for r in range(5):
        rows = np.repeat(np.arange(60), w[r].astype(int))
        want = [fn(p[rows], y[rows]) for fn in (brier, roc_auc, average_precision, expected_calibration_error)]
        np.testing.assert_allclose(got[r], want, rtol=1e-12, atol=1e-12)
