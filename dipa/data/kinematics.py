"""Quantities derived from a track table's motion, the same way for real and synthetic
tracks: speed, accelerations, jerk and yaw rate from position differences, headway to the
leader, and the kinematic consistency checks of ../shared/DESIGN.md.

Differences are taken only between consecutive frames of one track (a gap breaks them).
Units: m/s, m/s^2, m/s^3, rad/s, m, s.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from dipa.data.tracks import FRAME_DT_S
from dipa.geometry import rectangles_overlap, to_frame

VEHICLE_TYPES: tuple[str, ...] = ("car", "truck", "bus", "motorcycle")
# The leader: ahead along the heading, within half a lane sideways, heading within 45 deg.
LEADER_LATERAL_M = 1.75
LEADER_MAX_HEADING_RAD = np.pi / 4
LEADER_MAX_GAP_M = 100.0
MIN_HEADWAY_SPEED_MPS = 1.0
FOOTPRINT_SHRINK = 0.9   # real footprints shrunk by 10 % never overlap (DESIGN.md)


def motion_quantities(tracks: pd.DataFrame) -> pd.DataFrame:
    """Per vehicle row (pedestrians and bicycles left out), where the differences exist:
    speed_mps (central position difference), recorded_speed_mps, speed_error_mps
    (|difference|), lateral_speed_mps (that velocity across the recorded heading),
    lon_acc_mps2, lat_acc_mps2 (along / across the motion), jerk_mps3 (of the longitudinal
    acceleration), yaw_rate_radps. NaN where a neighbour frame is missing."""
    t = tracks[tracks["agent_type"].isin(VEHICLE_TYPES)].sort_values(["scene", "track_id", "frame"])
    key = (t["scene"] + "/" + t["track_id"]).to_numpy()
    frame = t["frame"].to_numpy(np.int64)
    xy = t[["x", "y"]].to_numpy(float)
    yaw = t["yaw"].to_numpy(float)

    def step_ok(k: int) -> np.ndarray:
        """Row i has a row i + k of the same track exactly k frames later."""
        ok = np.zeros(len(t), bool)
        if len(t) > k:
            ok[:-k] = (key[k:] == key[:-k]) & (frame[k:] - frame[:-k] == k)
        return ok

    def forward(values: np.ndarray, ok: np.ndarray) -> np.ndarray:
        out = np.full(values.shape, np.nan)
        out[:-1] = (values[1:] - values[:-1]) / FRAME_DT_S
        out[~ok] = np.nan
        return out

    ok1 = step_ok(1)
    vel = forward(xy, ok1)                                         # velocity over [t, t + 1]
    central = np.full(vel.shape, np.nan)                           # over [t - 1, t + 1], at t
    central[1:] = (vel[:-1] + vel[1:]) / 2
    heading = np.stack([np.cos(yaw), np.sin(yaw)], -1)
    normal = np.stack([-np.sin(yaw), np.cos(yaw)], -1)
    speed = np.linalg.norm(central, axis=1)
    recorded = np.hypot(t["vx"].to_numpy(float), t["vy"].to_numpy(float))
    acc = forward(vel, ok1 & step_ok(2))                           # over [t, t + 2]
    fwd_speed = np.linalg.norm(vel, axis=1)
    motion_dir = np.where(fwd_speed[:, None] > 0.1, vel / np.maximum(fwd_speed, 1e-9)[:, None], heading)
    lon_acc = (acc * motion_dir).sum(1)
    lat_acc = (acc * np.stack([-motion_dir[:, 1], motion_dir[:, 0]], -1)).sum(1)
    jerk = forward(lon_acc, ok1 & step_ok(3))
    yaw_rate = np.angle(np.exp(1j * forward(yaw, ok1) * FRAME_DT_S)) / FRAME_DT_S
    return pd.DataFrame({
        "scene": t["scene"].to_numpy(), "track_id": t["track_id"].to_numpy(), "frame": frame,
        "speed_mps": speed, "recorded_speed_mps": recorded, "speed_error_mps": np.abs(speed - recorded),
        "lateral_speed_mps": np.abs((central * normal).sum(1)), "lon_acc_mps2": lon_acc, "lat_acc_mps2": lat_acc,
        "jerk_mps3": jerk, "yaw_rate_radps": yaw_rate,
    })


def _frame_pairs(t: pd.DataFrame, frame_stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (i, j), i != j, of vehicles in the same scene and frame, on every
    `frame_stride`-th frame."""
    t = t[t["frame"] % frame_stride == 0]
    group = t.groupby(["scene", "frame"]).ngroup().to_numpy()
    order = np.argsort(group, kind="stable")
    rows = t.index.to_numpy()[order]
    g = group[order]
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    sizes = np.diff(np.r_[starts, len(g)])
    i_parts, j_parts = [], []
    for size in np.unique(sizes):
        if size < 2:
            continue
        s = starts[sizes == size]
        a, b = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
        off = a != b
        i_parts.append(rows[(s[:, None] + a[off][None]).ravel()])
        j_parts.append(rows[(s[:, None] + b[off][None]).ravel()])
    if not i_parts:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(i_parts), np.concatenate(j_parts)


def leader_headways(tracks: pd.DataFrame, frame_stride: int = 5) -> pd.DataFrame:
    """Per vehicle row with a leader, on every `frame_stride`-th frame: gap_m (bumper to
    bumper along the heading) and time_headway_s (gap / own speed, for speeds of at least
    1 m/s, else NaN). The leader is the nearest vehicle ahead within half a lane sideways
    heading the same way (within 45 deg), up to 100 m."""
    t = tracks[tracks["agent_type"].isin(VEHICLE_TYPES)].reset_index(drop=True)
    i, j = _frame_pairs(t, frame_stride)
    xy, yaw = t[["x", "y"]].to_numpy(float), t["yaw"].to_numpy(float)
    length = t["length"].fillna(4.5).to_numpy(float)
    d = xy[j] - xy[i]
    lon, lat = to_frame(d, np.cos(yaw[i]), np.sin(yaw[i])).T
    same_way = np.abs(np.angle(np.exp(1j * (yaw[j] - yaw[i])))) < LEADER_MAX_HEADING_RAD
    gap = lon - (length[i] + length[j]) / 2
    ahead = (lon > 0) & (np.abs(lat) < LEADER_LATERAL_M) & same_way & (gap < LEADER_MAX_GAP_M)
    pairs = pd.DataFrame({"row": i[ahead], "gap_m": gap[ahead]})
    nearest = pairs.loc[pairs.groupby("row")["gap_m"].idxmin()] if len(pairs) else pairs
    speed = np.hypot(t["vx"].to_numpy(float), t["vy"].to_numpy(float))[nearest["row"].to_numpy()]
    headway = np.where(speed >= MIN_HEADWAY_SPEED_MPS, nearest["gap_m"].to_numpy() / np.maximum(speed, 1e-9),
                       np.nan)
    return pd.DataFrame({"gap_m": nearest["gap_m"].to_numpy(), "time_headway_s": headway})


def footprint_overlaps(tracks: pd.DataFrame, shrink: float = FOOTPRINT_SHRINK) -> int:
    """How many (frame, vehicle pair) footprints overlap once each is shrunk by `shrink`
    (oriented rectangles, length x width around the centre)."""
    t = tracks[tracks["agent_type"].isin(VEHICLE_TYPES)].reset_index(drop=True)
    i, j = _frame_pairs(t, 1)
    keep = i < j
    return int(_footprints_overlap(t[["x", "y"]].to_numpy(float), t["yaw"].to_numpy(float),
                                     t["length"].fillna(4.5).to_numpy(float) * shrink,
                                     t["width"].fillna(1.8).to_numpy(float) * shrink, i[keep], j[keep]).sum())


def overlapping_footprint_pairs(xy: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray,
                                shrink: float = FOOTPRINT_SHRINK) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) of one frame's vehicles whose footprints overlap once each is
    shrunk by `shrink`: centres xy [N, 2] (m), yaw [N] (rad), sizes [N] (m).

    Sweeps along x over the enclosing discs' extents, so the cost follows the number of
    vehicles side by side in x, not N^2 (the simulation runs this every step)."""
    length, width = length * shrink, width * shrink
    radius = np.hypot(length, width) / 2
    left = xy[:, 0] - radius
    order = np.argsort(left)
    left = left[order]
    # two extents overlap exactly when one's left end lies within the other: pair each
    # vehicle with those whose left end lies between its own two ends
    stop = np.searchsorted(left, left + 2 * radius[order], "right")
    counts = stop - np.arange(len(left)) - 1
    if not counts.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    a = np.repeat(np.arange(len(left)), counts)
    b = a + 1 + np.arange(len(a)) - np.repeat(np.cumsum(counts) - counts, counts)
    i, j = order[a], order[b]
    hit = _footprints_overlap(xy, yaw, length, width, i, j)
    return i[hit], j[hit]


def _footprints_overlap(xy: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray,
                          i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """[P] whether rectangles i and j overlap (rectangles: centres xy [N, 2], yaw [N],
    sizes [N]); only pairs whose enclosing discs meet are tested exactly."""
    radius = np.hypot(length, width) / 2
    d = xy[i] - xy[j]
    hit = np.hypot(d[:, 0], d[:, 1]) < radius[i] + radius[j]
    near = np.flatnonzero(hit)
    if len(near):
        a, b = i[near], j[near]
        hit[near] = rectangles_overlap(xy[a], yaw[a], length[a], width[a], xy[b], yaw[b], length[b], width[b])
    return hit


# Conflict points: where two vehicles' paths come within this distance at headings at
# least this far apart (crossing or merging, not following), within this many seconds.
CONFLICT_RADIUS_M = 1.0
CONFLICT_MIN_ANGLE_RAD = np.pi / 6
MAX_PET_S = 10.0


def post_encroachment_times(tracks: pd.DataFrame, frame_stride: int = 2) -> np.ndarray:
    """[P] post-encroachment time (s) of every pair of vehicles whose paths cross or merge:
    the least time between the two passing the same point (within 1 m, headings at least
    30 deg apart), up to 10 s. At a roundabout entry or a crossing this is the gap the
    second driver accepted. Positions are sampled every `frame_stride` frames."""
    t = tracks[tracks["agent_type"].isin(VEHICLE_TYPES) & (tracks["frame"] % frame_stride == 0)]
    if t.empty:
        return np.zeros(0)
    pts = pd.DataFrame({"scene": t["scene"].to_numpy(), "track": (t["scene"] + "/" + t["track_id"]).to_numpy(),
                        "t": t["frame"].to_numpy(np.int64) * FRAME_DT_S, "x": t["x"].to_numpy(float),
                        "y": t["y"].to_numpy(float), "yaw": t["yaw"].to_numpy(float)})
    pts["cx"] = np.floor(pts["x"] / CONFLICT_RADIUS_M).astype(np.int64)
    pts["cy"] = np.floor(pts["y"] / CONFLICT_RADIUS_M).astype(np.int64)
    # a vehicle standing still repeats its cell: one point per track, cell and second is enough
    pts = pts.assign(sec=np.floor(pts["t"]).astype(np.int64)).drop_duplicates(["track", "cx", "cy", "sec"])
    best: dict[tuple[str, str], float] = {}
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            other = pts.assign(cx=pts["cx"] + dx, cy=pts["cy"] + dy)
            pairs = pts.merge(other, on=["scene", "cx", "cy"], suffixes=("_a", "_b"))
            pairs = pairs[pairs["track_a"] < pairs["track_b"]]
            dt = (pairs["t_a"] - pairs["t_b"]).abs()
            close = np.hypot(pairs["x_a"] - pairs["x_b"], pairs["y_a"] - pairs["y_b"]) < CONFLICT_RADIUS_M
            angle = np.abs(np.angle(np.exp(1j * (pairs["yaw_a"] - pairs["yaw_b"]).to_numpy())))
            keep = close.to_numpy() & (angle >= CONFLICT_MIN_ANGLE_RAD) & (dt.to_numpy() <= MAX_PET_S)
            hits = pd.DataFrame({"a": pairs["track_a"][keep], "b": pairs["track_b"][keep], "dt": dt[keep]})
            for (a, b), v in hits.groupby(["a", "b"])["dt"].min().items():
                best[(a, b)] = min(v, best.get((a, b), np.inf))
    return np.array(sorted(best.values()))
