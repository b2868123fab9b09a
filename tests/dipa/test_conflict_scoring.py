"""Conflict scoring over prediction blocks and realised tracks, on hand-made traffic."""

import numpy as np
import pandas as pd
import pytest

from dipa.conflict_scoring import score_conflicts, summarise_conflicts
from dipa.data.batch import collate
from dipa.data.instances import WindowConfig, make_instances
from dipa.prediction_file import world_block
from dipa.predictors.constant_velocity import ConstantVelocity
from tests.conftest import straight_track


def blocks_for(tracks: pd.DataFrame, frame: int) -> list[dict]:
    anchors = tracks[tracks["frame"] == frame][["scene", "track_id", "frame"]]
    inst = make_instances(tracks, WindowConfig(), anchors=anchors)
    batch = collate(inst)
    pred = ConstantVelocity(30).predict(batch, targets_only=True)
    return [world_block("cv", np.arange(len(inst)), inst, batch, pred)]


def test_collision_course_is_predicted_and_realised_parallel_lanes_are_neither():
    frames = range(0, 60)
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


def test_censored_pairs_are_not_scored():
    tracks = pd.concat([straight_track("a", -30, 0, 10, 0, range(0, 60)),
                        straight_track("b", 0, -30, 0, 10, range(0, 25))])     # b's track ends early
    assert score_conflicts(blocks_for(tracks, 9), tracks).empty


def test_summary_scores_and_nulls():
    pairs = pd.DataFrame({"predictor": "cv", "type": ["crossing", "crossing", "following"],
                          "probability": [0.9, 0.2, 0.1], "realised": [True, False, False]})
    s = summarise_conflicts(pairs)["cv"]
    assert s["n_pairs"] == 3 and s["n_realised"] == 1 and s["auc"] == 1.0
    assert s["brier"] == pytest.approx((0.01 + 0.04 + 0.01) / 3)
    assert s["by_type"]["following"]["auc"] is None                    # one outcome only
