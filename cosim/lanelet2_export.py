"""A SUMO network as a lanelet2 .osm map in INTERACTION's convention.

Every lane that vehicles may use becomes a lanelet, junction-internal lanes included (the
roundabout ring and the turns are internal lanes, and tracks drive on them). Its left and
right bounds are the lane's centre line offset by half its width (dipa.data.lanes.lane_bounds). Bounds
between two lanes of one road are dashed lines, the outer bounds of a road curbstones,
and bounds inside a junction virtual, as in INTERACTION's maps.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from cosim.network_lanes import is_vehicle_lane, vehicle_lanes
from dipa.data.lanelet2_maps import metres_to_latlon
from dipa.data.lanes import lane_bounds
from dipa.io.atomic import atomic_output

LANELET_TAGS = {"type": "lanelet", "subtype": "road", "location": "urban", "one_way": "yes"}


def _bound_tags(internal: bool, outer: bool) -> dict[str, str]:
    if internal:
        return {"type": "virtual"}
    if outer:
        return {"type": "curbstone", "subtype": "low"}
    return {"type": "line_thin", "subtype": "dashed"}


def write_lanelet2_map(net_file: Path, out: Path) -> int:
    """Write the lanelet2 map of `net_file` to `out` (atomically); returns the lanelet count."""
    import sumolib

    net = sumolib.net.readNet(str(net_file), withInternal=True, withPedestrianConnections=False)
    nodes: list[tuple[float, float]] = []
    ways: list[tuple[list[int], dict[str, str]]] = []
    lanelets: list[tuple[int, int]] = []
    for edge, lane, shape in vehicle_lanes(net):
        internal = edge.getFunction() == "internal"
        index = lane.getIndex()
        bounds = lane_bounds(shape, lane.getWidth())
        # SUMO numbers lanes from the right: index 0 is outermost on the right
        outer = (index == len(edge.getLanes()) - 1 or not is_vehicle_lane(edge.getLanes()[index + 1]),
                 index == 0 or not is_vehicle_lane(edge.getLanes()[index - 1]))
        way_ids = []
        for pts, is_outer in zip(bounds, outer):
            ids = list(range(len(nodes), len(nodes) + len(pts)))
            nodes += [tuple(p) for p in pts]
            way_ids.append(len(ways))
            ways.append((ids, _bound_tags(internal, is_outer)))
        lanelets.append((way_ids[0], way_ids[1]))
    _write_osm(out, nodes, ways, lanelets)
    return len(lanelets)


def _write_osm(out: Path, nodes: list[tuple[float, float]], ways: list[tuple[list[int], dict[str, str]]],
               lanelets: list[tuple[int, int]]) -> None:
    """Ids as in INTERACTION's maps: nodes from 1000, ways from 10000, lanelets from 30000."""
    xy = np.asarray(nodes, dtype=float).reshape(-1, 2)
    lat, lon = metres_to_latlon(xy[:, 0], xy[:, 1])
    root = ET.Element("osm", version="0.6", generator="dipa-sumo")
    for i, (la, lo) in enumerate(zip(lat.tolist(), lon.tolist())):
        ET.SubElement(root, "node", id=str(1000 + i), visible="true", version="1", lat=repr(la), lon=repr(lo))
    for i, (refs, tags) in enumerate(ways):
        way = ET.SubElement(root, "way", id=str(10000 + i), visible="true", version="1")
        for r in refs:
            ET.SubElement(way, "nd", ref=str(1000 + r))
        for k, v in tags.items():
            ET.SubElement(way, "tag", k=k, v=v)
    for i, (left, right) in enumerate(lanelets):
        rel = ET.SubElement(root, "relation", id=str(30000 + i), visible="true", version="1")
        ET.SubElement(rel, "member", type="way", ref=str(10000 + left), role="left")
        ET.SubElement(rel, "member", type="way", ref=str(10000 + right), role="right")
        for k, v in LANELET_TAGS.items():
            ET.SubElement(rel, "tag", k=k, v=v)
    ET.indent(root, space="  ")
    with atomic_output(out) as tmp:
        ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
