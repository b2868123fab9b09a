"""Lanes from lanelet2 maps and SUMO networks, the drivable area, and the off-road rates."""


import numpy as np
import pytest
import shapely

from dipa.data.lanelet2_maps import read_lanelet2_map
from dipa.data.lanes import DrivableArea, Lanes, lanelet2_lanes, resample
from dipa.eval.evaluation import offroad_scores

STRAIGHT = Lanes(("a",), (resample(np.array([[0.0, 0.0], [100.0, 0.0]]), 101),), np.array([4.0]))


def test_a_lanes_area_is_its_width_plus_the_margin():
    area = DrivableArea.of_lanes(STRAIGHT)
    on = area.contains(np.array([[50.0, 0.0], [50.0, 2.4], [50.0, -2.4], [50.0, 2.6], [100.4, 0.0], [-0.6, 0.0]]))
    assert on.tolist() == [True, True, True, False, True, False]


def test_off_road_mass_and_realised_rate_by_hand():
    area = DrivableArea.of_lanes(STRAIGHT)
    t = np.arange(1, 31) * 0.1                                         # 3 s at 10 Hz
    straight = np.stack([5.0 * t, 0.0 * t], -1)                        # 5 m/s along the frame's x
    veering = np.stack([5.0 * t, 1.5 * t], -1)                         # 4.5 m to the left by 3 s
    # instance 0 at (10, 0) facing +x: its veering mode (weight 0.3) leaves the 2.5 m half-width;
    # instance 1 at (50, 0) facing +y: every mode leaves, and so does its realised future
    mu = np.stack([np.stack([straight, veering]), np.stack([straight, straight])])
    weights = np.array([[0.7, 0.3], [0.5, 0.5]])
    future = np.stack([straight, straight])
    mask = np.ones((2, 30), bool)
    mask[1, 6:] = False                                                # observed 0.6 s: 3 m along +y
    mass, left = offroad_scores(mu, weights, future, mask, np.array([[10.0, 0.0], [50.0, 0.0]]),
                                np.array([0.0, np.pi / 2]), area.contains)
    np.testing.assert_allclose(mass, [0.3, 1.0])
    assert left.tolist() == [False, True]


def test_lanelet_centre_lines_are_lanelet2s_own(interaction_dir):
    lanelet2 = pytest.importorskip("lanelet2", reason="lanelet2 is in the test extra")
    path = interaction_dir / "maps" / "DR_DEU_Roundabout_OF.osm"
    ours = lanelet2_lanes(read_lanelet2_map(path))
    theirs = lanelet2.io.load(str(path), lanelet2.projection.UtmProjector(lanelet2.io.Origin(0.0, 0.0)))
    reference = {str(ll.id): np.array([[p.x, p.y] for p in ll.centerline]) for ll in theirs.laneletLayer}
    assert len(ours) == 48
    medians = []
    for lane_id, centre, width in zip(ours.ids, ours.centres, ours.widths_m):
        ref = reference[lane_id.removeprefix("ll")]
        # lanelet2 pairs the bounds' points by nearness, this project by arc length: the two
        # centre lines part where a lanelet's bounds differ in length (the ring's inner and
        # outer edges), by up to a tenth of the lane's width, and run the same way end to end
        gaps = shapely.distance(shapely.LineString(ref), shapely.points(centre))
        assert gaps.max() < 0.1 * width, (lane_id, gaps.max())
        assert np.hypot(*(centre[0] - ref[0])) < 0.1 * width and np.hypot(*(centre[-1] - ref[-1])) < 0.1 * width
        medians.append(np.median(gaps))
    assert np.median(medians) < 0.01                                  # the same line almost everywhere


def test_a_runs_network_and_its_exported_map_give_the_same_road(tmp_path):
    """online = offline for the map: the lanes a simulation reads from its network and those
    read from the `map.osm` it exports cover the same area, point for point."""
    from cosim.lanelet2_export import write_lanelet2_map
    from cosim.network_lanes import network_lanes
    from sumo_scenarios.build import build_network
    from sumo_scenarios.catalog import get_scenario

    net = build_network(get_scenario("roundabout_1lane"))
    write_lanelet2_map(net, tmp_path / "map.osm")
    online = network_lanes(net)
    offline = lanelet2_lanes(read_lanelet2_map(tmp_path / "map.osm"))
    assert len(online) == len(offline)
    rng = np.random.default_rng(0)
    xy = rng.uniform(440.0, 560.0, size=(20000, 2))
    a, b = DrivableArea.of_lanes(online).contains(xy), DrivableArea.of_lanes(offline).contains(xy)
    assert (a != b).mean() < 0.002
    widths = dict(zip(online.ids, online.widths_m))
    assert np.allclose(sorted(widths.values()), sorted(offline.widths_m), atol=0.05)
