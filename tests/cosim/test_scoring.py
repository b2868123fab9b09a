import numpy as np
import pandas as pd
import pytest
import torch

from cosim.scoring import OnlineScorer
from dipa.data.instances import WindowConfig, make_instances
from dipa.prediction import GMMPrediction
from tests.conftest import straight_track


def one_instance(t0: int):
    anchors = pd.DataFrame({"scene": ["s"], "track_id": ["a"], "frame": [t0]})
    return make_instances(straight_track("a", 0, 0, 1, 0, range(40)), WindowConfig(max_neighbours=0),
                          anchors=anchors, require_future=False)


def prediction_ending_at(x_m: float) -> GMMPrediction:
    """One mode, two steps, ending at (x, 0) in the target frame."""
    means = torch.tensor([[[[[0.0, 0.0], [x_m, 0.0]]]]])
    w = torch.ones(1, 1, 1)
    return GMMPrediction(means, torch.ones(1, 1, 1, 2, 2), torch.zeros(1, 1, 1, 2), w, w, w)


def test_timeline_is_the_rolling_mean_over_the_window_at_each_resolve_time():
    scorer = OnlineScorer(future_frames=2, window_s=1.0)
    for t0, error in ((10, 1.0), (20, 2.0), (30, 3.0)):
        scorer.add(one_instance(t0), {"p": prediction_ending_at(error)})
    future, mask = np.zeros((1, 2, 2), np.float32), np.ones((1, 2), bool)   # the target stood still
    end = np.zeros((1, 2), np.float32)
    for block, now in zip(list(scorer.pending), (12, 22, 32)):
        scorer.resolve(block, future, mask, end, now)
        if now == 22:
            scorer.drain()      # draining in parts must not change the timeline
    scorer.drain()
    timeline = scorer.summary()["p"]["timeline"]
    assert [p["time_s"] for p in timeline] == pytest.approx([1.2, 2.2, 3.2])
    # window 1 s = 10 frames: at 22 the block resolved at 12 still counts, at 32 it does not
    assert [p["rolling_minFDE"] for p in timeline] == pytest.approx([1.0, 1.5, 2.5])
    assert [p["n_scored"] for p in timeline] == [1, 2, 3]
    assert scorer.rolling("p") == pytest.approx(2.5)


def test_without_a_progress_bar_the_scores_are_the_same_and_no_rolling_figure_is_kept():
    summaries = {}
    for track in (True, False):
        scorer = OnlineScorer(future_frames=2, window_s=1.0, track_rolling=track)
        for t0, error in ((10, 1.0), (20, 2.0)):
            scorer.add(one_instance(t0), {"p": prediction_ending_at(error)})
        for block, now in zip(list(scorer.pending), (12, 22)):
            scorer.resolve(block, np.zeros((1, 2, 2), np.float32), np.ones((1, 2), bool),
                           np.zeros((1, 2), np.float32), now)
        scorer.drain()
        summaries[track] = scorer.summary()
        assert (scorer.rolling("p") is None) == (not track)
    assert summaries[True] == summaries[False]
