"""The frame transforms every module uses (dipa.geometry), for numpy and torch alike."""

import numpy as np
import pytest
import shapely
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dipa.geometry import (
    from_frame,
    rectangle_corners,
    rectangles_distance,
    rectangles_overlap,
    rectangles_within,
    to_frame,
)

FINITE = st.floats(-1e4, 1e4)


@settings(max_examples=100, deadline=None)
@given(x=FINITE, y=FINITE, yaw=st.floats(-10, 10), backend=st.sampled_from(["numpy", "torch"]))
def test_to_frame_is_the_inverse_rotation_and_from_frame_undoes_it(x, y, yaw, backend):
    wrap = (lambda a: np.asarray(a, float)) if backend == "numpy" else (lambda a: torch.tensor(a, dtype=torch.float64))
    v, c, s = wrap([x, y]), wrap(np.cos(yaw)), wrap(np.sin(yaw))
    inverse_rotation = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
    np.testing.assert_allclose(np.asarray(to_frame(v, c, s)), inverse_rotation @ [x, y], atol=1e-9)
    np.testing.assert_allclose(np.asarray(from_frame(to_frame(v, c, s), c, s)), [x, y], atol=1e-8)
    assert np.hypot(*np.asarray(to_frame(v, c, s))) == pytest.approx(np.hypot(x, y), abs=1e-8)


def test_to_frame_writes_into_a_view_of_a_wider_array_what_it_returns():
    # the featuriser writes positions and velocities into columns of one feature buffer
    v = np.array([[3.0, 4.0], [1.0, 0.0]])
    c, s = np.array([[0.0], [1.0]])[:, 0], np.array([[1.0], [0.0]])[:, 0]      # headings north, east
    buffer = np.full((2, 5), -7.0, np.float32)
    out = to_frame(v, c, s, out=buffer[:, 1:3])
    assert out.base is buffer
    np.testing.assert_array_equal(buffer, [[-7, 4, -3, -7, -7], [-7, 1, 0, -7, -7]])
    np.testing.assert_array_equal(buffer[:, 1:3], to_frame(v, c, s).astype(np.float32))


@pytest.mark.parametrize("yaw, expected", [
    pytest.param(0.0, [[2, 1], [2, -1], [-2, -1], [-2, 1]], id="heading-east"),
    pytest.param(np.pi / 2, [[-1, 2], [1, 2], [1, -2], [-1, -2]], id="heading-north"),
])
def test_rectangle_corners_front_left_first(yaw, expected):
    corners = rectangle_corners(np.array([10.0, 20.0]), np.array(yaw), 4.0, 2.0)
    np.testing.assert_allclose(corners, np.array(expected, float) + [10.0, 20.0], atol=1e-12)


@pytest.mark.parametrize("b_xy, b_yaw, overlap", [
    pytest.param((3.9, 0.0), 0.0, True, id="nose-to-tail-0.1-m-overlap"),
    pytest.param((4.1, 0.0), 0.0, False, id="nose-to-tail-0.1-m-gap"),
    pytest.param((0.0, 2.1), 0.0, False, id="side-by-side-0.1-m-gap"),
    # a 4 x 2 car turned 90 deg reaches 2 m along x: its near side is at 3.5 - 1 = 2.5 m
    pytest.param((3.5, 0.0), np.pi / 2, False, id="crossing-0.5-m-clear"),
    pytest.param((2.9, 0.0), np.pi / 2, True, id="crossing-0.1-m-in"),
    # turned 45 deg, its corner reaches (4 + 2) / 2 / sqrt(2) = 2.12 m along x: clear at 4.2 m
    pytest.param((4.2, 0.0), np.pi / 4, False, id="diagonal-corner-clear"),
    pytest.param((4.0, 0.0), np.pi / 4, True, id="diagonal-corner-in"),
])
def test_rectangles_overlap_hand_computed(b_xy, b_yaw, overlap):
    # car a: 4 x 2 m at the origin heading +x
    assert bool(rectangles_overlap(np.zeros(2), np.float64(0.0), 4.0, 2.0,
                                   np.array(b_xy), np.float64(b_yaw), 4.0, 2.0)) == overlap


def test_rectangles_overlap_agrees_with_shapely_on_random_pairs():
    rng = np.random.default_rng(0)
    n = 2000
    xy = rng.uniform(-6, 6, (n, 2))
    yaw_a, yaw_b = rng.uniform(-np.pi, np.pi, (2, n))
    la, lb = rng.uniform(1, 12, (2, n))
    wa, wb = rng.uniform(0.5, 2.6, (2, n))
    got = rectangles_overlap(np.zeros((n, 2)), yaw_a, la, wa, xy, yaw_b, lb, wb)
    boxes_a = shapely.polygons(rectangle_corners(np.zeros((n, 2)), yaw_a, la, wa))
    boxes_b = shapely.polygons(rectangle_corners(xy, yaw_b, lb, wb))
    want = shapely.intersects(boxes_a, boxes_b)
    assert 0.2 < want.mean() < 0.8 and (got == want).all()


@pytest.mark.parametrize("a, b, expected", [
    pytest.param(((0, 0), 0.0, 4, 2), ((10, 0), 0.0, 4, 2), 6.0, id="in-line-6m-gap"),
    pytest.param(((0, 0), 0.0, 4, 2), ((0, 5), 0.0, 4, 2), 3.0, id="side-by-side-3m"),
    pytest.param(((0, 0), 0.0, 4, 2), ((1, 0.5), 0.3, 4, 2), 0.0, id="overlapping"),
    # a cross: no corner of either lies inside the other, yet they overlap
    pytest.param(((0, 0), 0.0, 6, 1), ((0, 0), np.pi / 2, 6, 1), 0.0, id="crossed-no-corner-inside"),
    pytest.param(((0, 0), 0.0, 2, 2), ((3, 3), 0.0, 2, 2), np.sqrt(2), id="corner-to-corner"),
    # turned 45 degrees, the second square's near edge is the line x + y = 6 - sqrt(2)
    pytest.param(((0, 0), 0.0, 2, 2), ((3, 3), np.pi / 4, 2, 2), (4 - np.sqrt(2)) / np.sqrt(2), id="corner-to-edge"),
    # the first square's corner (1, 1) is nearest the second's edge: a corner of a to an edge of b
    pytest.param(((3, 3), np.pi / 4, 2, 2), ((0, 0), 0.0, 2, 2), (4 - np.sqrt(2)) / np.sqrt(2), id="edge-to-corner"),
])
def test_rectangles_distance_by_hand(a, b, expected):
    (xy_a, yaw_a, la, wa), (xy_b, yaw_b, lb, wb) = a, b
    got = rectangles_distance(np.array(xy_a, float), np.float64(yaw_a), la, wa,
                              np.array(xy_b, float), np.float64(yaw_b), lb, wb)
    assert float(got) == pytest.approx(expected, abs=1e-9)


def test_rectangles_distance_matches_shapely_on_random_pairs():
    rng = np.random.default_rng(0)
    n = 2000
    xy = rng.uniform(-8, 8, (n, 2, 2))
    yaw = rng.uniform(-np.pi, np.pi, (n, 2))
    size = rng.uniform(1, 6, (n, 2, 2))
    corners = rectangle_corners(xy, yaw, size[..., 0], size[..., 1])
    want = shapely.distance(shapely.polygons(corners[:, 0]), shapely.polygons(corners[:, 1]))
    assert 0.1 < (want == 0).mean() < 0.5        # both overlapping and separate pairs
    got = rectangles_distance(xy[:, 0], yaw[:, 0], size[:, 0, 0], size[:, 0, 1],
                              xy[:, 1], yaw[:, 1], size[:, 1, 0], size[:, 1, 1])
    np.testing.assert_allclose(got, want, atol=1e-9)


@pytest.mark.parametrize("margin", [0.0, 0.5, 2.0])
def test_rectangles_within_is_the_distance_within_the_margin(margin):
    rng = np.random.default_rng(1)
    n = 4000
    xy = rng.uniform(-8, 8, (n, 2, 2))
    yaw = rng.uniform(-np.pi, np.pi, (n, 2))
    size = rng.uniform(1, 6, (n, 2, 2))
    a = (xy[:, 0], yaw[:, 0], size[:, 0, 0], size[:, 0, 1])
    b = (xy[:, 1], yaw[:, 1], size[:, 1, 0], size[:, 1, 1])
    want = rectangles_distance(*a, *b) <= margin
    assert 0.1 < want.mean() < 0.8          # both outcomes
    np.testing.assert_array_equal(rectangles_within(*a, *b, margin), want)
    # one rectangle against many, sizes as scalars, in a [2, n / 2] layout
    one = rectangles_within(np.zeros(2), np.float64(0.3), 4.5, 1.8, xy[:, 1].reshape(2, -1, 2),
                            yaw[:, 1].reshape(2, -1), 4.5, 1.8, margin)
    want = rectangles_distance(np.zeros(2), np.float64(0.3), 4.5, 1.8, xy[:, 1], yaw[:, 1], 4.5, 1.8) <= margin
    np.testing.assert_array_equal(one, want.reshape(2, -1))
