"""Lanelet2 .osm maps in INTERACTION's convention: reading, projecting, point-in-lane tests.

INTERACTION maps hold lat/lon near (0, 0). lanelet2's `UtmProjector(Origin(0, 0))` turns
them into the tracks' metres; the same numbers come from UTM zone 31 (EPSG:32631) minus
the projection of (0, 0), which is what this module does with pyproj, so no lanelet2
install is needed to read or write a map.
"""

from __future__ import annotations

import functools
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from dipa.errors import UserInputError

UTM_CRS = "EPSG:32631"


@functools.lru_cache(maxsize=1)
def _transformers():
    from pyproj import Transformer

    forward = Transformer.from_crs("EPSG:4326", UTM_CRS, always_xy=True)
    origin = forward.transform(0.0, 0.0)
    return forward, Transformer.from_crs(UTM_CRS, "EPSG:4326", always_xy=True), origin


def latlon_to_metres(lat: np.ndarray, lon: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[N] degrees -> [N] x, y (m) in the tracks' frame."""
    forward, _, (e0, n0) = _transformers()
    e, n = forward.transform(np.asarray(lon, dtype=float), np.asarray(lat, dtype=float))
    return np.asarray(e) - e0, np.asarray(n) - n0


def metres_to_latlon(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """[N] x, y (m) in the tracks' frame -> [N] lat, lon (degrees)."""
    _, inverse, (e0, n0) = _transformers()
    lon, lat = inverse.transform(np.asarray(x, dtype=float) + e0, np.asarray(y, dtype=float) + n0)
    return np.asarray(lat), np.asarray(lon)


@dataclass(frozen=True)
class Lanelet2Map:
    """Ways as [P, 2] polylines (m) with their tags, and lanelets as (relation id, left way
    id, right way id, tags)."""

    ways: dict[str, np.ndarray]
    way_tags: dict[str, dict[str, str]]
    lanelets: list[tuple[str, str, str, dict[str, str]]]

    def lanelet_polygons(self) -> list[shapely.Polygon]:
        """Each lanelet's area: its left bound, then its right bound backwards. A bound's way
        may run against the lanelet (lanelet2 allows that), so each is turned to match."""
        polys = []
        for _, left, right, _ in self.lanelets:
            lb, rb = self.ways[left], self.ways[right]
            if np.linalg.norm(lb[0] - rb[0]) > np.linalg.norm(lb[0] - rb[-1]):
                rb = rb[::-1]
            ring = np.vstack([lb, rb[::-1]])
            with warnings.catch_warnings():   # a degenerate lanelet (bounds on one line) has no area: no warning
                warnings.simplefilter("ignore", RuntimeWarning)
                polys.append(shapely.make_valid(shapely.Polygon(ring)))
        return polys

    def share_inside(self, xy: np.ndarray, margin_m: float = 0.3) -> float:
        """Share of points [N, 2] (m) within margin_m of some lanelet."""
        if len(xy) == 0:
            return float("nan")
        area = shapely.union_all(self.lanelet_polygons()).buffer(margin_m)
        return float(shapely.contains_xy(area, xy[:, 0], xy[:, 1]).mean())


def read_lanelet2_map(path: Path) -> Lanelet2Map:
    """Parse a lanelet2 .osm file (lat/lon nodes, or x/y tags in metres where present)."""
    try:
        root = ET.parse(path).getroot()
    except FileNotFoundError:
        raise UserInputError(f"{path}: map file not found") from None
    except (ET.ParseError, UnicodeDecodeError) as exc:
        raise UserInputError(f"{path}: not a lanelet2 .osm map ({exc})") from None
    except OSError as exc:
        raise UserInputError(f"{path}: cannot be read ({exc.strerror})") from None
    if root.tag != "osm":
        raise UserInputError(f"{path}: not a lanelet2 .osm map (its root element is <{root.tag}>, not <osm>)")
    ids, lats, lons, local = [], [], [], {}
    for n in root.iter("node"):
        tags = {t.get("k"): t.get("v") for t in n.iter("tag")}
        try:
            if "local_x" in tags and "local_y" in tags:
                xy = (float(tags["local_x"]), float(tags["local_y"]))
                local[n.get("id")] = xy
            else:
                xy = (float(n.get("lat")), float(n.get("lon")))
                ids.append(n.get("id"))
                lats.append(xy[0])
                lons.append(xy[1])
        except (TypeError, ValueError):
            xy = (float("nan"),)
        if not np.isfinite(xy).all() or (n.get("id") in ids and not (abs(xy[0]) <= 90 and abs(xy[1]) <= 180)):
            raise UserInputError(f"{path}: node {n.get('id')!r} has no usable position (lat/lon, or local_x/local_y "
                                 "tags in metres); repair the map")
    x, y = latlon_to_metres(np.array(lats), np.array(lons))
    nodes = dict(zip(ids, zip(x.tolist(), y.tolist()))) | local
    ways, way_tags = {}, {}
    for w in root.iter("way"):
        refs = [nd.get("ref") for nd in w.iter("nd")]
        missing = [r for r in refs if r not in nodes]
        if missing:
            raise UserInputError(f"{path}: way {w.get('id')!r} refers to node {missing[0]!r}, which the map does not "
                                 "hold; repair the map")
        if len(refs) >= 2:
            ways[w.get("id")] = np.asarray([nodes[r] for r in refs], dtype=float)
            way_tags[w.get("id")] = {t.get("k"): t.get("v") for t in w.iter("tag")}
    lanelets = []
    for r in root.iter("relation"):
        tags = {t.get("k"): t.get("v") for t in r.iter("tag")}
        if tags.get("type") != "lanelet":
            continue
        roles = {m.get("role"): m.get("ref") for m in r.iter("member") if m.get("type") == "way"}
        for side in ("left", "right"):
            if roles.get(side) not in ways:
                what = "has no" if side not in roles else f"has way {roles[side]!r} (not a polyline of the map) as its"
                raise UserInputError(f"{path}: lanelet {r.get('id')!r} {what} {side} bound; every lanelet needs a "
                                     "left and a right way of two or more nodes")
        lanelets.append((r.get("id"), roles["left"], roles["right"], tags))
    return Lanelet2Map(ways, way_tags, lanelets)
