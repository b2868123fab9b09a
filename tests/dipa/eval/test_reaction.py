"""Who cannot react to the ego's plan, by hand."""

import numpy as np
import pytest

from dipa.eval.reaction import cannot_react


@pytest.mark.parametrize("xy, yaw, speed, expected", [
    pytest.param((20.0, 0.5), 0.0, 10.0, True, id="ahead-in-the-egos-lane"),
    pytest.param((200.0, 100.0), 3.0, 5.0, True, id="beyond-reach"),
    pytest.param((25.0, -15.0), np.pi / 2, 8.0, False, id="crossing-in-reach"),
    pytest.param((-15.0, 0.0), 0.0, 10.0, False, id="following-the-ego"),
    pytest.param((20.0, 0.5), np.pi, 10.0, False, id="oncoming-in-the-lane-ahead"),
])
def test_who_cannot_react_to_the_ego_by_hand(xy, yaw, speed, expected):
    path = np.stack([np.arange(1, 31) * 1.0, np.zeros(30)], 1)         # the ego: 10 m/s along +x for 3 s
    got = cannot_react(path, np.zeros(2), 0.0, np.array([xy]), np.array([yaw]), np.array([speed]))
    assert got.tolist() == [expected]
