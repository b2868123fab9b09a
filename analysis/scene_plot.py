"""Scene figures in the style of the paper's Fig. 4: the road, agents as oriented boxes, the
observed history, the realised future, and the predicted GMM as 1-sigma ellipses per mode
and step, drawn more opaque for heavier modes."""

from __future__ import annotations

import textwrap
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse, Polygon

from analysis.plots import save_figure
from dipa.data.tracks import FRAME_DT_S, footprint_sizes
from dipa.geometry import rectangle_corners
from dipa.io.prediction_file import PredictionArrays

HISTORY_COLOUR, FUTURE_COLOUR = "#e6b800", "black"
NEIGHBOUR_COLOUR = "#bdbdbd"
# one colour per drawn target: its box, its modes and its label share it
TARGET_COLOURS = ("#1f77b4", "#d62728", "#9467bd", "#2ca02c", "#8c564b")


def ellipse_of(sx: float, sy: float, rho: float, centre: np.ndarray, **style) -> Ellipse:
    """The 1-sigma ellipse of a 2D Gaussian with standard deviations sx, sy (m) and correlation rho."""
    cov = np.array([[sx**2, rho * sx * sy], [rho * sx * sy, sy**2]])
    vals, vecs = np.linalg.eigh(cov)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    return Ellipse(centre, 2 * np.sqrt(vals[1]), 2 * np.sqrt(vals[0]), angle=angle, **style)


def busiest_moments(preds: PredictionArrays, count: int, min_gap_frames: int = 200) -> list[int]:
    """Prediction frames with the most predicted vehicles, at least `min_gap_frames` apart."""
    frames, n = np.unique(preds.frame, return_counts=True)
    chosen: list[int] = []
    for f in frames[np.argsort(-n, kind="stable")]:
        if all(abs(int(f) - c) >= min_gap_frames for c in chosen):
            chosen.append(int(f))
        if len(chosen) == count:
            break
    return sorted(chosen)


def draw_moment(ax: Axes, tracks: pd.DataFrame, preds: PredictionArrays, frame: int, history_frames: int,
                targets: int = 3, half_width_m: float = 35.0, road: Callable[[Axes], None] | None = None) -> int:
    """Draw one moment; returns the number of targets whose GMM was drawn."""
    at = preds.frame == frame
    idx = np.flatnonzero(at)
    now = tracks[tracks["frame"] == frame]
    if len(idx) == 0 or now.empty:
        return 0
    centre = now[["x", "y"]].median().to_numpy()
    pos = now.set_index("track_id")[["x", "y"]]
    dist = np.array([np.hypot(*(pos.loc[t].to_numpy() - centre)) for t in preds.track_id[idx]])
    chosen = idx[np.argsort(dist)[:targets]]
    focus = np.array([pos.loc[t].to_numpy() for t in preds.track_id[chosen]]).mean(0)
    ax.set_xlim(focus[0] - half_width_m, focus[0] + half_width_m)
    ax.set_ylim(focus[1] - half_width_m, focus[1] + half_width_m)
    ax.set_aspect("equal")
    if road is not None:
        road(ax)
        ax.set_xlim(focus[0] - half_width_m, focus[0] + half_width_m)
        ax.set_ylim(focus[1] - half_width_m, focus[1] + half_width_m)
    colour_of = {t: TARGET_COLOURS[j % len(TARGET_COLOURS)] for j, t in enumerate(preds.track_id[chosen])}
    for (_, r), length, width in zip(now.iterrows(), *footprint_sizes(now)):
        box = rectangle_corners(np.array([r["x"], r["y"]]), np.array(r["yaw"]), length, width)
        ax.add_patch(Polygon(box, closed=True, facecolor=colour_of.get(r["track_id"], NEIGHBOUR_COLOUR),
                             edgecolor="black", linewidth=0.5, alpha=0.85, zorder=5))
    by_track = tracks.set_index("track_id")
    tf = preds.means.shape[2]
    labels = []
    for i in chosen:
        tid = preds.track_id[i]
        colour = colour_of[tid]
        own = by_track.loc[[tid]]
        hist = own[(own["frame"] > frame - history_frames) & (own["frame"] <= frame)]
        fut = own[(own["frame"] > frame) & (own["frame"] <= frame + tf)]
        ax.plot(hist["x"], hist["y"], color=HISTORY_COLOUR, linewidth=2.5, zorder=6)
        ax.plot(fut["x"], fut["y"], color=FUTURE_COLOUR, linewidth=1.5, linestyle="--", zorder=8)
        w = preds.weights[i]
        for m in np.argsort(w):
            alpha = 0.15 + 0.85 * w[m] / w.max()
            ax.plot(preds.means[i, m, :, 0], preds.means[i, m, :, 1], color=colour, alpha=alpha,
                    linewidth=0.8 + 2.0 * w[m], zorder=7)
            for t in range(4, tf, 5):
                ax.add_patch(ellipse_of(*preds.scales[i, m, t], preds.rho[i, m, t], preds.means[i, m, t],
                                        facecolor="none", edgecolor=colour, alpha=alpha * 0.8,
                                        linewidth=0.6, zorder=7))
        label = f"{tid}: W_o max {w.max():.2f}"
        if len(fut) == tf:   # censored futures (the agent left the recording) have no final error
            end = fut[["x", "y"]].to_numpy()[-1]
            label += f", minFDE {np.hypot(*(preds.means[i, :, -1] - end).T).min():.1f} m"
        labels.append(Line2D([], [], color=colour, linewidth=2.5, label=label))
        # beside the box only the id: the details are in the legend, where labels cannot collide
        x0, y0 = pos.loc[tid].to_numpy()
        ax.annotate(tid, (x0, y0), xytext=(3, 3), textcoords="offset points", fontsize=7, color=colour,
                    zorder=9, annotation_clip=True)
    ax.legend(handles=labels, loc="best", fontsize=7, framealpha=0.85)
    clock = preds.time_s[idx[0]] if preds.time_s is not None else frame * FRAME_DT_S
    ax.set_title(f"t = {clock:.1f} s (simulated)" if preds.time_s is not None else f"t = {clock:.1f} s",
                 fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return len(chosen)


def plot_scenes(tracks: pd.DataFrame, preds: PredictionArrays, predictor: str, path: Path, history_frames: int,
                moments: int = 3, road: Callable[[Axes], None] | None = None) -> Figure:
    """A row of the busiest moments of a run, each with its targets' predicted GMM."""
    frames = busiest_moments(preds, moments)
    fig, axes = plt.subplots(1, len(frames), figsize=(5.2 * len(frames), 5.4), squeeze=False)
    for ax, frame in zip(axes[0], frames):
        draw_moment(ax, tracks, preds, frame, history_frames, road=road)
    fig.suptitle(textwrap.fill(f"{predictor}: targets in colour (legend: id, heaviest mode weight, "
                               "minFDE), neighbours grey; yellow history, black dashed realised future, each "
                               "target's modes in its colour with 1σ ellipses every 0.5 s (opacity by mode weight)",
                               width=60 * len(frames)), fontsize=9)
    return save_figure(fig, path)


def plot_risky_pair(tracks: pd.DataFrame, preds: PredictionArrays, predictor: str, path: Path, history_frames: int,
                    frame: int, pair: tuple[str, str], probability: float, realised_m: float,
                    road: Callable[[Axes], None] | None = None) -> Figure:
    """The moment of the riskiest predicted pair: the scene as plot_scenes draws it, the two
    agents' predictions, and a red link between them labelled with the conflict probability
    and the least footprint distance that followed."""
    keep = (preds.frame == frame) & np.isin(preds.track_id, list(pair))
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    draw_moment(ax, tracks, preds.subset(keep), frame, history_frames, targets=2, road=road)
    now = tracks[(tracks["frame"] == frame) & tracks["track_id"].isin(pair)].set_index("track_id")
    (xa, ya), (xb, yb) = now.loc[pair[0], ["x", "y"]], now.loc[pair[1], ["x", "y"]]
    ax.plot([xa, xb], [ya, yb], "-", color="red", linewidth=2.5, zorder=10)
    # the figures go in the title, where they cannot hide either vehicle
    fig.suptitle(f"{predictor}: the riskiest predicted pair, {pair[0]} and {pair[1]} (red link): "
                 f"P(conflict) {probability:.2f}, realised least distance {realised_m:.1f} m", fontsize=9)
    return save_figure(fig, path)
