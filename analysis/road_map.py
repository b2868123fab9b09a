"""Drawing the road: SUMO networks through sumolib, INTERACTION lanelet2 maps from .osm."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PolyCollection

from dipa.data.lanelet2_maps import read_lanelet2_map

ROAD_COLOUR = "#d9d9d9"
JUNCTION_COLOUR = "#c8c8c8"
MARKING_COLOUR = "#8c8c8c"


def draw_sumo_network(ax: Axes, net_file: Path) -> None:
    """Lanes as grey bands of their real width with an arrow in their driving direction,
    junction areas filled, sidewalks lighter, pedestrian crossings striped, traffic lights
    as red-amber-green markers."""
    import sumolib

    net = sumolib.net.readNet(str(net_file), withInternal=True, withPedestrianConnections=True)
    polys = [n.getShape() for n in net.getNodes() if len(n.getShape()) >= 3]
    ax.add_collection(PolyCollection(polys, facecolors=JUNCTION_COLOUR, edgecolors="none", zorder=0))
    road, walk, crossings, widths, walk_widths, crossing_widths = [], [], [], [], [], []
    for edge in net.getEdges(withInternal=True):
        for lane in edge.getLanes():
            if edge.getFunction() == "crossing":
                crossings.append(lane.getShape())
                crossing_widths.append(lane.getWidth())
            elif edge.getFunction() in ("internal", "walkingarea"):
                continue
            elif lane.allows("pedestrian") and not lane.allows("passenger"):
                walk.append(lane.getShape())
                walk_widths.append(lane.getWidth())
            else:
                road.append(lane.getShape())
                widths.append(lane.getWidth())
    scale = _points_per_metre(ax)
    ax.add_collection(LineCollection(walk, colors="#ececec", linewidths=[w * scale for w in walk_widths], zorder=0))
    ax.add_collection(LineCollection(road, colors=ROAD_COLOUR, linewidths=[w * scale for w in widths], zorder=0))
    ax.add_collection(LineCollection(road, colors=MARKING_COLOUR, linewidths=0.4, linestyles="--", zorder=1))
    # zebra stripes: white dashes across a grey band
    ax.add_collection(LineCollection(crossings, colors=MARKING_COLOUR, linewidths=[w * scale for w in crossing_widths],
                                     zorder=1))
    ax.add_collection(LineCollection(crossings, colors="white", linewidths=[0.8 * w * scale for w in crossing_widths],
                                     linestyles=(0, (0.3, 0.3)), zorder=1))
    for shape in road:
        _direction_arrows(ax, np.asarray(shape, dtype=float))
    lights = [n.getCoord() for n in net.getNodes() if "traffic_light" in n.getType()]
    if lights:
        xy = np.asarray(lights, dtype=float)
        for dx, colour in ((-2.0, "#d62728"), (0.0, "#ffbf00"), (2.0, "#2ca02c")):
            ax.plot(xy[:, 0] + dx, xy[:, 1], "o", color=colour, markersize=3, markeredgecolor="black",
                    markeredgewidth=0.3, zorder=2)
    (x0, y0), (x1, y1) = net.getBBoxXY()
    ax.set_xlim(x0 - 5, x1 + 5)
    ax.set_ylim(y0 - 5, y1 + 5)
    ax.set_aspect("equal")


def _direction_arrows(ax: Axes, shape: np.ndarray) -> None:
    """Small arrows pointing the way traffic drives: mid-lane, and 8 m before the lane's end
    so that a zoom on the junction shows them too."""
    seg = np.hypot(*np.diff(shape, axis=0).T)
    total = seg.sum()
    if total < 8.0:
        return
    ends = np.cumsum(seg)
    for s in {0.5 * total, max(total - 8.0, 0.5 * total)}:
        at = min(int(np.searchsorted(ends, s)), len(seg) - 1)
        a, b = shape[at], shape[at + 1]
        d = (b - a) / max(seg[at], 1e-9)
        p = a + d * (s - (ends[at] - seg[at]))
        ax.annotate("", xy=p + 1.5 * d, xytext=p - 1.5 * d, zorder=2,
                    arrowprops={"arrowstyle": "->", "color": MARKING_COLOUR, "linewidth": 0.8})


def interaction_area_centre(net_file: Path, approach_m: float = 300.0) -> tuple[float, float]:
    """Where traffic streams meet: the centre of the nodes where roads join (two or more
    incoming edges) and of the starts of one-way entries into them shorter than approach_m,
    so that a junction's zoom centres on the junction, a roundabout's on its ring and a
    merge's holds its whole on-ramp (two-way arms, whose far end traffic also enters, do not
    pull it away)."""
    import sumolib

    net = sumolib.net.readNet(str(net_file), withInternal=False)
    joins = [n for n in net.getNodes() if len(n.getIncoming()) >= 2]
    points = [n.getCoord() for n in joins]
    points += [e.getFromNode().getCoord() for n in joins for e in n.getIncoming()
               if e.getLength() < approach_m and not e.getFromNode().getIncoming()]
    xy = np.asarray(points or [n.getCoord() for n in net.getNodes()], dtype=float)
    return float(xy[:, 0].mean()), float(xy[:, 1].mean())


def draw_lanelet2_map(ax: Axes, osm_file: Path) -> None:
    """A lanelet2 .osm map: lanelets filled grey, their bounds drawn by type (curbstones
    solid, lane lines dashed, virtual lines omitted), in the tracks' metres."""
    lanelet_map = read_lanelet2_map(osm_file)
    polys = [np.asarray(p.exterior.coords) for p in lanelet_map.lanelet_polygons() if hasattr(p, "exterior")]
    ax.add_collection(PolyCollection(polys, facecolors=ROAD_COLOUR, edgecolors="none", zorder=0))
    solid, dashed = [], []
    for way_id, pts in lanelet_map.ways.items():
        tags = lanelet_map.way_tags.get(way_id, {})
        if tags.get("type") == "virtual":
            continue
        (dashed if tags.get("subtype") == "dashed" else solid).append(pts)
    ax.add_collection(LineCollection(solid, colors=MARKING_COLOUR, linewidths=0.8, zorder=1))
    ax.add_collection(LineCollection(dashed, colors=MARKING_COLOUR, linewidths=0.6, linestyles="--", zorder=1))
    ax.autoscale()
    ax.set_aspect("equal")


def _points_per_metre(ax: Axes) -> float:
    """Approximate line width scale so a 3.2 m lane looks 3.2 m wide at the figure's extent."""
    fig = ax.figure
    width_in = fig.get_size_inches()[0] * ax.get_position().width
    x0, x1 = ax.get_xlim()
    span = max(x1 - x0, 1.0)
    return width_in * 72.0 / span if span > 1.0 else 1.0


def plot_network_file(net_file: Path, title: str, out_png: Path, zoom_centre: tuple[float, float] | None = None,
                      zoom_half_width_m: float = 60.0) -> None:
    """A PNG of a SUMO network: the whole network, and beside it a zoom on where traffic
    streams meet (`zoom_centre`, default interaction_area_centre)."""
    import sumolib

    (x0, y0), (x1, y1) = sumolib.net.readNet(str(net_file), withInternal=False).getBBoxXY()
    panels = [((x0 - 5, x1 + 5), (y0 - 5, y1 + 5), "whole network")]
    if zoom_centre is None:
        zoom_centre = interaction_area_centre(net_file)
    if zoom_half_width_m > 0:
        cx, cy = zoom_centre
        h = zoom_half_width_m
        hy = min(h, 0.5 * (y1 - y0) + 10.0)   # a long thin road (a merge) keeps its zoom thin
        panels.append(((cx - h, cx + h), (cy - hy, cy + hy), f"where streams meet, {2 * h:.0f} m across"))
    # constrained layout keeps the suptitle clear of the panels' titles and every label inside
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 6), squeeze=False, layout="constrained")
    for ax, (xlim, ylim, label) in zip(axes[0], panels):
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal")
        draw_sumo_network(ax, net_file)
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_title(label, fontsize=10)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.suptitle(title, fontsize=11)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110, bbox_inches="tight")
    plt.close(fig)
