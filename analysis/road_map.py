"""Drawing the road: SUMO networks through sumolib, INTERACTION lanelet2 maps from .osm."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PolyCollection

ROAD_COLOUR = "#d9d9d9"
JUNCTION_COLOUR = "#c8c8c8"
MARKING_COLOUR = "#8c8c8c"
METRES_PER_DEG_LON = 111_319.49   # equatorial
METRES_PER_DEG_LAT = 110_574.0    # meridional, at the equator


def draw_sumo_network(ax: Axes, net_file: Path) -> None:
    """Lanes as grey bands of their real width, junction areas filled, sidewalks lighter."""
    import sumolib

    net = sumolib.net.readNet(str(net_file), withInternal=False, withPedestrianConnections=False)
    polys = [n.getShape() for n in net.getNodes() if len(n.getShape()) >= 3]
    ax.add_collection(PolyCollection(polys, facecolors=JUNCTION_COLOUR, edgecolors="none", zorder=0))
    road, walk, widths, walk_widths = [], [], [], []
    for edge in net.getEdges():
        for lane in edge.getLanes():
            if lane.allows("pedestrian") and not lane.allows("passenger"):
                walk.append(lane.getShape())
                walk_widths.append(lane.getWidth())
            else:
                road.append(lane.getShape())
                widths.append(lane.getWidth())
    scale = _points_per_metre(ax)
    ax.add_collection(LineCollection(walk, colors="#ececec", linewidths=[w * scale for w in walk_widths], zorder=0))
    ax.add_collection(LineCollection(road, colors=ROAD_COLOUR, linewidths=[w * scale for w in widths], zorder=0))
    ax.add_collection(LineCollection(road, colors=MARKING_COLOUR, linewidths=0.4, linestyles="--", zorder=1))
    (x0, y0), (x1, y1) = net.getBBoxXY()
    ax.set_xlim(x0 - 5, x1 + 5)
    ax.set_ylim(y0 - 5, y1 + 5)
    ax.set_aspect("equal")


def draw_lanelet2_map(ax: Axes, osm_file: Path) -> None:
    """Every way of a lanelet2 .osm map (x/y tags in metres when present) as a thin line."""
    root = ET.parse(osm_file).getroot()
    nodes = {}
    for n in root.iter("node"):
        tags = {t.get("k"): t.get("v") for t in n.iter("tag")}
        if "x" in tags and "y" in tags:
            nodes[n.get("id")] = (float(tags["x"]), float(tags["y"]))
        else:  # INTERACTION maps use lat/lon around (0, 0): metres per degree at the equator
            nodes[n.get("id")] = (float(n.get("lon")) * METRES_PER_DEG_LON, float(n.get("lat")) * METRES_PER_DEG_LAT)
    lines = []
    for way in root.iter("way"):
        pts = [nodes[nd.get("ref")] for nd in way.iter("nd") if nd.get("ref") in nodes]
        if len(pts) >= 2:
            lines.append(pts)
    ax.add_collection(LineCollection(lines, colors=MARKING_COLOUR, linewidths=0.8, zorder=0))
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
    """A PNG of a SUMO network: the whole network, and beside it a zoom on the junction."""
    import sumolib

    (x0, y0), (x1, y1) = sumolib.net.readNet(str(net_file), withInternal=False).getBBoxXY()
    panels = [((x0 - 5, x1 + 5), (y0 - 5, y1 + 5), "whole network")]
    if zoom_centre is not None:
        cx, cy = zoom_centre
        h = zoom_half_width_m
        panels.append(((cx - h, cx + h), (cy - h, cy + h), f"centre, {2 * h:.0f} m across"))
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 6), squeeze=False)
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
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
