import numpy as np
import pytest

from cosim.recorder import TrackRecorder, sumo_to_centre


@pytest.mark.parametrize("angle, centre, yaw", [
    pytest.param(0.0, (10.0, 18.0), np.pi / 2, id="north"),
    pytest.param(90.0, (8.0, 20.0), 0.0, id="east"),
    pytest.param(180.0, (10.0, 22.0), -np.pi / 2, id="south"),
    pytest.param(270.0, (12.0, 20.0), np.pi, id="west"),
])
def test_front_bumper_to_centre_and_yaw(angle, centre, yaw):
    # a 4 m vehicle with its front bumper at (10, 20)
    cx, cy, y = sumo_to_centre(np.array([10.0]), np.array([20.0]), np.array([angle]), np.array([4.0]))
    np.testing.assert_allclose([cx[0], cy[0]], centre, atol=1e-12)
    assert np.isclose(np.cos(y[0]), np.cos(yaw)) and np.isclose(np.sin(y[0]), np.sin(yaw))


def test_table_since_frame_and_rounding():
    rec = TrackRecorder("s")
    for f in (1, 2, 3):
        rec.add(f, ["a"], np.array([1.234567]), np.array([0.0]), np.array([0.0]), np.array([2.0]),
                np.array([0.0]), np.array([4.5]), np.array([1.8]), ["car"])
    t = rec.table(since_frame=2)
    assert list(t["frame"]) == [2, 3] and t["x"].iloc[0] == 1.235 and t["vx"].iloc[0] == 2.0
