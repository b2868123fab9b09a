"""The frame transforms every module uses (dipa.geometry), for numpy and torch alike."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dipa.geometry import from_frame, rectangle_corners, to_frame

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


@pytest.mark.parametrize("yaw, expected", [
    pytest.param(0.0, [[2, 1], [2, -1], [-2, -1], [-2, 1]], id="heading-east"),
    pytest.param(np.pi / 2, [[-1, 2], [1, 2], [1, -2], [-1, -2]], id="heading-north"),
])
def test_rectangle_corners_front_left_first(yaw, expected):
    corners = rectangle_corners(np.array([10.0, 20.0]), np.array(yaw), 4.0, 2.0)
    np.testing.assert_allclose(corners, np.array(expected, float) + [10.0, 20.0], atol=1e-12)
