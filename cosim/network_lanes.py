"""A SUMO network's lanes as the predictor reads lanes (dipa.data.lanes): every lane a road
user may drive, junction-internal lanes included (a roundabout's ring and the turns are
internal lanes, and tracks drive on them), resampled like a lanelet map's centre lines."""

from __future__ import annotations

import functools
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from dipa.data.lane_context import LanePieces
from dipa.data.lanes import Lanes, points_for, resample

# Lanes a road user of these classes may use are mapped; sidewalks and crossings are not.
VEHICLE_CLASSES = ("passenger", "bus", "truck", "motorcycle", "bicycle")


def is_vehicle_lane(lane) -> bool:
    """Whether a sumolib lane is open to a road user of VEHICLE_CLASSES."""
    return any(lane.allows(c) for c in VEHICLE_CLASSES)


def vehicle_lanes(net) -> Iterator[tuple[object, object, np.ndarray]]:
    """(edge, lane, shape [P, 2] m) of every drivable lane of a sumolib network read with
    its internal lanes: plain and internal edges only, shapes of at least 0.1 m."""
    for edge in net.getEdges():
        if edge.getFunction() not in ("", "internal"):
            continue
        for lane in edge.getLanes():
            if not is_vehicle_lane(lane):
                continue
            shape = np.asarray(lane.getShape(), dtype=float)
            if len(shape) >= 2 and np.hypot(*np.diff(shape, axis=0).T).sum() >= 0.1:
                yield edge, lane, shape


def network_lanes(net_file: Path) -> Lanes:
    """The network's drivable lanes, centre lines resampled every STEP_M metres."""
    import sumolib

    net = sumolib.net.readNet(str(net_file), withInternal=True, withPedestrianConnections=False)
    ids, centres, widths = [], [], []
    for _, lane, shape in vehicle_lanes(net):
        ids.append(lane.getID())
        centres.append(resample(shape, points_for(shape)))
        widths.append(lane.getWidth())
    return Lanes(tuple(ids), tuple(centres), np.asarray(widths, dtype=float))


@functools.lru_cache(maxsize=8)
def network_lane_pieces(net_file: Path) -> LanePieces:
    """The network's lanes cut into the predictor's lane pieces, read once per network file
    (a run asks at every prediction time; a built network's file never changes)."""
    return LanePieces.of_lanes(network_lanes(net_file))
