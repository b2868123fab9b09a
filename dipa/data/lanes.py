"""Lanes as centre-line polylines with widths, from a lanelet2 map or a SUMO network, and
the drivable area they cover.

A lanelet's centre line is the mean of its left and right bounds; a SUMO lane's shape is
its centre line, with its width in the network. Both are resampled every STEP_M metres
along their length, in driving direction, so that a simulated run's lanes and those of
its exported `map.osm` agree (the export's lanelets are the SUMO lanes' bounds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from dipa.data.lanelet2_maps import Lanelet2Map

STEP_M = 1.0                 # centre-line resampling
OFFROAD_MARGIN_M = 0.5       # a point this close to a lane still counts as on the road


def resample(line: np.ndarray, n: int) -> np.ndarray:
    """`n` points [n, 2] evenly spaced by arc length along the polyline `line` [P, 2]."""
    seg = np.hypot(*np.diff(line, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    t = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(t, s, line[:, 0]), np.interp(t, s, line[:, 1])], 1)


def points_for(*lines: np.ndarray) -> int:
    """How many points resample() needs for the longest of `lines` at STEP_M spacing."""
    return max(2, int(np.ceil(max(shapely.LineString(line).length for line in lines) / STEP_M)) + 1)


def lane_bounds(shape: np.ndarray, width_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre line [P, 2] (m) -> left and right bounds [P, 2] (m), both in driving direction.

    Each vertex moves half the width along its normal (the mean of the adjoining segments'
    directions). shapely's offset curve is not used: on the tight curves of wide junction
    lanes it splits a bound into pieces, and lanelet2 wants one way per bound.
    """
    tangent = np.gradient(shape, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1)
    return shape + 0.5 * width_m * normal, shape - 0.5 * width_m * normal


@dataclass(frozen=True)
class LaneletGeometry:
    """A road lanelet in its driving direction: left and right bounds resampled to the same
    points [P, 2] (m), and their mean, the centre line."""

    id: str
    left: np.ndarray
    right: np.ndarray

    @property
    def centre(self) -> np.ndarray:
        return 0.5 * (self.left + self.right)

    @property
    def width_m(self) -> float:
        return float(np.hypot(*(self.left - self.right).T).mean())


def road_lanelets(lanelet_map: Lanelet2Map) -> list[LaneletGeometry]:
    """The map's road lanelets, bounds resampled every STEP_M and turned to driving direction.

    A lanelet's bounds may be stored against its direction; the right bound is turned to
    run with the left one, and both are turned if the left bound then lies on the right
    (summed along the lanelet, so curves and short wide lanelets are judged right).
    """
    out = []
    for lanelet_id, left_id, right_id, tags in lanelet_map.lanelets:
        if tags.get("subtype", "road") not in ("road", "highway"):
            continue
        left, right = lanelet_map.ways[left_id], lanelet_map.ways[right_id]
        if np.dot(left[-1] - left[0], right[-1] - right[0]) < 0:
            right = right[::-1]
        n = points_for(left, right)
        lp, rp = resample(left, n), resample(right, n)
        centre = 0.5 * (lp + rp)
        tangent, across = np.gradient(centre, axis=0), lp - rp
        if (tangent[:, 0] * across[:, 1] - tangent[:, 1] * across[:, 0]).sum() < 0:   # "left" is on the right
            lp, rp = lp[::-1], rp[::-1]
        out.append(LaneletGeometry(lanelet_id, lp, rp))
    return out


@dataclass(frozen=True)
class Lanes:
    """L lanes: ids, centre lines (each [P_l, 2] m, driving direction, STEP_M apart) and
    widths [L] (m)."""

    ids: tuple[str, ...]
    centres: tuple[np.ndarray, ...]
    widths_m: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    def polygons(self) -> list[shapely.Geometry]:
        """Each lane's area: its centre line widened by half its width to each side."""
        out = []
        for centre, width in zip(self.centres, self.widths_m):
            left, right = lane_bounds(centre, float(width))
            out.append(shapely.make_valid(shapely.Polygon(np.vstack([left, right[::-1]]))))
        return out


def lanelet2_lanes(lanelet_map: Lanelet2Map) -> Lanes:
    """A lanelet2 map's road lanelets as lanes, each centre line resampled every STEP_M
    along its own length (on a curve the outer bound is longer than the centre line, and a
    SUMO lane's shape is resampled along the centre line too)."""
    lanelets = road_lanelets(lanelet_map)
    return Lanes(tuple(f"ll{g.id}" for g in lanelets),
                 tuple(resample(g.centre, points_for(g.centre)) for g in lanelets),
                 np.array([g.width_m for g in lanelets]))


class DrivableArea:
    """The union of a map's lanes, grown by OFFROAD_MARGIN_M: where a road user may be."""

    def __init__(self, parts: list[shapely.Geometry], margin_m: float = OFFROAD_MARGIN_M):
        if not parts:
            raise ValueError("a drivable area needs at least one lane")
        self.area = shapely.union_all(parts).buffer(margin_m)
        shapely.prepare(self.area)

    @classmethod
    def of_lanes(cls, lanes: Lanes, margin_m: float = OFFROAD_MARGIN_M) -> DrivableArea:
        return cls(lanes.polygons(), margin_m)

    @classmethod
    def of_lanelet2(cls, lanelet_map: Lanelet2Map, margin_m: float = OFFROAD_MARGIN_M) -> DrivableArea:
        """The map's lanelets (every subtype: a crossing or a parking lane is drivable too)."""
        return cls(lanelet_map.lanelet_polygons(), margin_m)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """[...] bool: whether each point of `xy` [..., 2] (m) lies in the area."""
        xy = np.asarray(xy, dtype=float)
        flat = xy.reshape(-1, 2)
        return shapely.contains_xy(self.area, flat[:, 0], flat[:, 1]).reshape(xy.shape[:-1])
