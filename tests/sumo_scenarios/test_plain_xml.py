import math

import numpy as np
import pytest

from sumo_scenarios.plain_xml import arc


def test_an_arc_has_its_points_on_the_circle_from_start_to_end_angle():
    points = np.array(arc(1.0, 2.0, 10.0, 0.0, math.pi / 2))
    assert len(points) == 9
    assert points[0] == pytest.approx([11.0, 2.0]) and points[-1] == pytest.approx([1.0, 12.0])
    assert np.hypot(points[:, 0] - 1.0, points[:, 1] - 2.0) == pytest.approx(np.full(9, 10.0))


def test_an_arc_wraps_through_zero_counter_clockwise():
    points = np.array(arc(0.0, 0.0, 1.0, 3 * math.pi / 2, 0.0, points=2))
    assert points == pytest.approx(np.array([[0.0, -1.0], [math.sqrt(0.5), -math.sqrt(0.5)], [1.0, 0.0]]))


def test_max_spacing_adds_points_only_where_needed():
    # a quarter of a 10 m circle is 15.71 m long: 16 segments of at most 1 m
    dense = np.array(arc(0.0, 0.0, 10.0, 0.0, math.pi / 2, max_spacing_m=1.0))
    assert len(dense) == 17 and np.hypot(*np.diff(dense, axis=0).T).max() <= 1.0
    assert len(arc(0.0, 0.0, 10.0, 0.0, math.pi / 2, max_spacing_m=5.0)) == 9    # 8 points are 1.96 m apart
