import numpy as np
import pandas as pd
import pytest

from dipa.data.kinematics import (
    FOOTPRINT_SHRINK,
    footprint_overlaps,
    leader_headways,
    motion_quantities,
    overlapping_footprint_pairs,
    post_encroachment_times,
)
from dipa.eval.realism import kinematic_checks
from dipa.geometry import rectangles_overlap
from tests.conftest import straight_track


def test_constant_acceleration_by_hand():
    # x = 0.5 a t^2 with a = 2 m/s^2: speed from positions 2 t, acceleration 2, jerk 0
    t = np.arange(30) * 0.1
    track = straight_track("1", 0.0, 0.0, 0.0, 0.0, range(30)).assign(x=t**2, vx=2 * t, yaw=0.0)
    m = motion_quantities(track)
    inner = m.iloc[1:-3]
    np.testing.assert_allclose(inner["speed_mps"], 2 * t[1:-3], atol=1e-9)
    np.testing.assert_allclose(inner["lon_acc_mps2"], 2.0, atol=1e-9)
    np.testing.assert_allclose(inner["jerk_mps3"], 0.0, atol=1e-6)
    assert np.isnan(m["speed_mps"].iloc[0]) and np.isnan(m["jerk_mps3"].iloc[-1])


def test_a_gap_in_a_track_breaks_the_differences():
    track = straight_track("1", 0.0, 0.0, 10.0, 0.0, list(range(10)) + list(range(15, 25)))
    m = motion_quantities(track)
    assert m["speed_mps"].notna().sum() == 16       # 8 inner frames on each side of the gap
    np.testing.assert_allclose(m["speed_mps"].dropna(), 10.0)


def test_sideways_slide_while_standing_is_found():
    track = straight_track("1", 0.0, 0.0, 0.0, 0.0, range(20))
    track.loc[10:, "y"] = 3.0                        # a 3 m jump sideways, recorded speed 0
    checks = kinematic_checks(track)
    assert checks["standing_sliding_frames"] == 2 and checks["lateral_speed_max_mps"] == pytest.approx(15.0)


@pytest.mark.parametrize("dy, overlaps", [
    pytest.param(1.0, 10, id="side-by-side-1-m-apart-overlap"),
    pytest.param(1.9, 0, id="2-m-wide-cars-1.9-m-apart-shrunk-clear"),
    pytest.param(5.0, 0, id="far-apart"),
])
def test_footprint_overlaps(dy, overlaps):
    tracks = pd.concat([straight_track("1", 0.0, 0.0, 5.0, 0.0, range(10)),
                        straight_track("2", 0.0, dy, 5.0, 0.0, range(10))], ignore_index=True)
    assert footprint_overlaps(tracks) == overlaps


def test_leader_is_the_nearest_ahead_in_the_lane():
    tracks = pd.concat([straight_track("ego", 0.0, 0.0, 10.0, 0.0, range(10)),
                        straight_track("near", 14.0, 0.5, 10.0, 0.0, range(10)),
                        straight_track("far", 40.0, 0.0, 10.0, 0.0, range(10)),
                        straight_track("beside", 6.0, 3.5, 10.0, 0.0, range(10)),
                        straight_track("oncoming", 8.0, 0.0, -10.0, 0.0, range(10))], ignore_index=True)
    h = leader_headways(tracks, frame_stride=5)
    # ego's leader is "near": 14 m centre to centre minus one 4 m car length -> 10 m, 1 s at 10 m/s
    assert h["gap_m"].min() == pytest.approx(10.0) and h["time_headway_s"].min() == pytest.approx(1.0)


def test_post_encroachment_time_of_a_crossing_by_hand():
    # a car along +x passes (0, 0) at t = 1 s; another along +y passes it at t = 3 s: PET 2 s
    east = straight_track("east", -10.0, 0.0, 10.0, 0.0, range(40))
    north = straight_track("north", 0.0, -30.0, 10.0, 0.0, range(60)).assign(
        x=0.0, y=lambda d: -30.0 + 10.0 * 0.1 * (d["frame"] - 0), vx=0.0, vy=10.0, yaw=np.pi / 2)
    follower = straight_track("follower", -40.0, 0.0, 10.0, 0.0, range(60))   # same path, following
    pets = post_encroachment_times(pd.concat([east, north, follower], ignore_index=True), frame_stride=1)
    # north vs follower (3 s vs 4 s) and vs east (3 s vs 1 s)
    np.testing.assert_allclose(sorted(pets), [1.0, 2.0], atol=0.11)


def test_overlapping_pairs_of_a_frame_are_those_every_pair_comparison_finds():
    rng = np.random.default_rng(1)
    n = 300                                        # dense: about 2 vehicles per 10 x 10 m
    xy = rng.uniform(0, 120, (n, 2))
    yaw = rng.uniform(-np.pi, np.pi, n)
    length = rng.choice([4.5, 12.0], n, p=[0.9, 0.1])
    width = np.where(length > 10, 2.5, 1.8)
    i, j = overlapping_footprint_pairs(xy, yaw, length, width)
    a, b = np.triu_indices(n, 1)
    every = rectangles_overlap(xy[a], yaw[a], length[a] * FOOTPRINT_SHRINK, width[a] * FOOTPRINT_SHRINK,
                               xy[b], yaw[b], length[b] * FOOTPRINT_SHRINK, width[b] * FOOTPRINT_SHRINK)
    found = {(min(p, q), max(p, q)) for p, q in zip(i, j)}
    assert len(found) == len(i) > 20 and found == set(zip(a[every], b[every]))
