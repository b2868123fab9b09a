"""Lanelet2 maps in INTERACTION's convention: projection and point-in-lane share."""

import numpy as np
import pytest

from dipa.data.interaction import load_interaction
from dipa.data.lanelet2_maps import latlon_to_metres, metres_to_latlon, read_lanelet2_map


def test_projection_round_trips_and_puts_the_origin_at_zero():
    x, y = latlon_to_metres(np.array([0.0]), np.array([0.0]))
    assert (x[0], y[0]) == pytest.approx((0.0, 0.0), abs=1e-9)
    lat, lon = metres_to_latlon(np.array([1016.97, -250.0]), np.array([988.595, 40.0]))
    back = latlon_to_metres(lat, lon)
    np.testing.assert_allclose(np.stack(back, 1), [[1016.97, 988.595], [-250.0, 40.0]], atol=1e-6)
    # about 111 km per degree near the equator, in both directions
    assert 1 / lon[0] * 1016.97 == pytest.approx(111_320, rel=2e-3)


def test_real_tracks_lie_on_the_real_map(interaction_dir):
    """0.90 of DR_DEU_Roundabout_OF's track points lie inside a lanelet (0.3 m margin), as
    the map's own measure (docs/results.md, "The real map in SUMO")."""
    lanelet_map = read_lanelet2_map(interaction_dir / "maps" / "DR_DEU_Roundabout_OF.osm")
    recording = interaction_dir / "recorded_trackfiles" / "DR_DEU_Roundabout_OF"
    tracks = load_interaction(recording / "vehicle_tracks_000.csv")
    assert len(lanelet_map.lanelets) == 48
    assert lanelet_map.share_inside(tracks[["x", "y"]].to_numpy()) == pytest.approx(0.90, abs=0.01)


def test_a_broken_map_is_one_clear_error(tmp_path):
    from dipa.errors import UserInputError

    bad = tmp_path / "m.osm"
    bad.write_text("<osm><node id='1'")
    with pytest.raises(UserInputError, match=r"not a lanelet2 \.osm map"):
        read_lanelet2_map(bad)


NODES = "<node id='1' lat='0.0' lon='0.0'/><node id='2' lat='0.0' lon='0.0001'/>"
WAYS = "<way id='10'><nd ref='1'/><nd ref='2'/></way>"


@pytest.mark.parametrize("body, message", [
    pytest.param(NODES + WAYS + "<relation id='30'><member type='way' ref='10' role='left'/>"
                 "<tag k='type' v='lanelet'/></relation>", "lanelet '30' has no right bound", id="missing-bound"),
    pytest.param(NODES + WAYS + "<relation id='30'><member type='way' ref='10' role='left'/><member type='way' "
                 "ref='99' role='right'/><tag k='type' v='lanelet'/></relation>",
                 "lanelet '30' has way '99' (not a polyline of the map) as its right bound", id="bound-not-a-way"),
    pytest.param(NODES + "<way id='10'><nd ref='1'/><nd ref='7'/></way>", "way '10' refers to node '7'",
                 id="way-to-missing-node"),
    pytest.param("<node id='1' lat='north' lon='0'/>", "node '1' has no usable position", id="text-latitude"),
    pytest.param("<node id='1' lat='400' lon='0'/>", "node '1' has no usable position", id="latitude-past-90"),
    pytest.param("<node id='1' lon='0'/>", "node '1' has no usable position", id="no-latitude"),
])
def test_a_map_with_broken_parts_is_refused_naming_them(tmp_path, body, message):
    from dipa.errors import UserInputError

    path = tmp_path / "m.osm"
    path.write_text(f"<osm>{body}</osm>")
    with pytest.raises(UserInputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_lanelet2_map(path)


def test_a_lanelet_without_area_is_read_without_a_warning(tmp_path, recwarn):
    path = tmp_path / "m.osm"
    path.write_text("<osm>" + NODES + WAYS + "<way id='11'><nd ref='2'/><nd ref='1'/></way><relation id='30'>"
                    "<member type='way' ref='10' role='left'/><member type='way' ref='11' role='right'/>"
                    "<tag k='type' v='lanelet'/></relation></osm>")
    lanelet_map = read_lanelet2_map(path)
    assert lanelet_map.share_inside(np.zeros((2, 2))) in (0.0, 1.0)
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
