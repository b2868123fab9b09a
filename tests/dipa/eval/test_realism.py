import numpy as np
import pandas as pd
import pytest

from dipa.eval.realism import compare, wasserstein_1d
from tests.conftest import straight_track


@pytest.mark.parametrize("u, v, expected", [
    pytest.param([0.0], [1.0], 1.0, id="two-points-1-apart"),
    pytest.param([0.0, 1.0], [0.0, 1.0], 0.0, id="identical"),
    pytest.param([0.0, 2.0], [1.0, 1.0], 1.0, id="spread-vs-centre"),
    pytest.param([0.0, 0.0, 0.0, 4.0], [0.0], 1.0, id="a-quarter-moved-by-4"),
    pytest.param([1.0, 2.0, 3.0], [4.0, 5.0, 6.0], 3.0, id="shift-by-3"),
])
def test_wasserstein_by_hand(u, v, expected):
    assert wasserstein_1d(np.array(u), np.array(v)) == pytest.approx(expected)
    assert wasserstein_1d(np.array(v), np.array(u)) == pytest.approx(expected)


def test_wasserstein_refuses_an_empty_sample():
    with pytest.raises(ValueError, match="non-empty"):
        wasserstein_1d(np.array([]), np.array([1.0]))


def _traffic(speed: float) -> pd.DataFrame:
    """Two cars following each other 20 m apart along +x for 10 s."""
    return pd.concat([straight_track("1", 0.0, 0.0, speed, 0.0, range(100)),
                      straight_track("2", 20.0, 0.0, speed, 0.0, range(100))], ignore_index=True)


def test_same_traffic_scores_zero_and_faster_traffic_scores_its_speed_difference():
    same = compare(_traffic(10.0), _traffic(10.0))
    assert same["score"] == pytest.approx(0.0, abs=1e-9)
    faster = compare(_traffic(10.0), _traffic(12.0))
    assert faster["quantities"]["speed"]["wasserstein"] == pytest.approx(2.0, abs=1e-6)
    # headway falls from 16 m / 10 m/s to 16 m / 12 m/s (gap = 20 m - one car length)
    assert faster["quantities"]["time headway to leader"]["wasserstein"] == pytest.approx(1.6 - 16 / 12, abs=1e-6)
    assert faster["quantities"]["gap to leader"]["wasserstein"] == pytest.approx(0.0, abs=1e-9)
    # a real spread of zero cannot normalise: those quantities are left out of the score
    assert faster["score_quantities"] < 8
