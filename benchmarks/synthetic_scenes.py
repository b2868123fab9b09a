"""Synthetic traffic for the model benchmarks: straight constant-velocity agents through the
real featuriser, so benchmark inputs have the shapes and masks real data has."""

from __future__ import annotations

import numpy as np
import pandas as pd

from dipa.data.batch import AgentBatch, collate
from dipa.data.instances import InstanceSet, WindowConfig, make_instances
from dipa.data.lane_context import LanePieces
from dipa.data.lanes import Lanes
from dipa.data.scenes import SceneBatch, make_scene
from dipa.data.track_columns import Anchors, TrackColumns
from dipa.data.tracks import FRAME_DT_S

# One agent per 200 m^2 (a 14 m x 14 m cell): about 40 within the 50 m neighbour radius,
# so every instance holds the full 20 neighbours, as at a busy junction.
AREA_PER_AGENT_M2 = 200.0
HISTORY_FRAMES, FUTURE_FRAMES = 10, 30


def synthetic_tracks(agents: int, seed: int = 0, area_per_agent_m2: float = AREA_PER_AGENT_M2) -> pd.DataFrame:
    """`agents` cars spread uniformly over a square at the given density, each driving
    straight at 3-15 m/s for history + future frames."""
    rng = np.random.default_rng(seed)
    side = np.sqrt(agents * area_per_agent_m2)
    frames = np.arange(HISTORY_FRAMES + FUTURE_FRAMES)
    start = rng.uniform(0, side, (agents, 2))
    heading = rng.uniform(-np.pi, np.pi, agents)
    speed = rng.uniform(3.0, 15.0, agents)
    vel = np.stack([np.cos(heading), np.sin(heading)], -1) * speed[:, None]
    xy = start[:, None] + vel[:, None] * (frames[None, :, None] * FRAME_DT_S)
    return pd.DataFrame({
        "scene": "synthetic", "track_id": np.repeat([f"a{i}" for i in range(agents)], len(frames)),
        "frame": np.tile(frames, agents), "x": xy[..., 0].ravel(), "y": xy[..., 1].ravel(),
        "vx": np.repeat(vel[:, 0], len(frames)), "vy": np.repeat(vel[:, 1], len(frames)),
        "yaw": np.repeat(heading, len(frames)), "length": 4.5, "width": 1.8, "agent_type": "car"})


LANE_GRID_M = 10.0     # the synthetic map: lanes along x and along y every 10 m, both ways


def lane_grid(agents: int) -> LanePieces:
    """A street grid over the square synthetic_tracks(agents) fills (and 50 m around it), one
    lane each way along every line: every agent has a full set of lane pieces nearby."""
    side = np.sqrt(agents * AREA_PER_AGENT_M2)
    lines = np.arange(-50.0, side + 50.0, LANE_GRID_M)
    along = np.arange(-50.0, side + 50.0 + 1e-9, 1.0)
    centres = []
    for c in lines:
        for line in (np.stack([along, np.full_like(along, c)], 1), np.stack([np.full_like(along, c), along], 1)):
            centres += [line, line[::-1]]
    return LanePieces.of_lanes(Lanes(tuple(map(str, range(len(centres)))), tuple(centres), np.full(len(centres), 3.5)))


def joint_instances(agents: int | list[int], instances: int = 1, seed: int = 0, lanes: bool = False) -> InstanceSet:
    """`instances` instances of `agents` agents each (or one instance per entry of a list of
    counts), every agent of its own synthetic scene, predicted jointly: the paper's "up to
    20 agents at a time"; with `lanes`, on the lane_grid map."""
    counts = agents if isinstance(agents, list) else [agents] * instances
    parts = []
    for i, n in enumerate(counts):
        tracks = synthetic_tracks(n, seed + i)
        cfg = WindowConfig(HISTORY_FRAMES, FUTURE_FRAMES, max_neighbours=n - 1, neighbour_radius_m=1e9)
        anchors = Anchors(np.array(["synthetic"], object), np.array(["a0"], object),
                          np.array([HISTORY_FRAMES - 1]))
        parts.append(make_instances(tracks, cfg, anchors=anchors, maps={"synthetic": lane_grid(n)} if lanes else None))
    return InstanceSet.concat(parts)


def joint_batch(agents: int, instances: int = 1, seed: int = 0, lanes: bool = False) -> AgentBatch:
    return collate(joint_instances(agents, instances, seed, lanes))


def real_like_agent_counts(n: int, seed: int = 0) -> list[int]:
    """Agents per instance as in generated SUMO training data (measured on data/synthetic:
    mean 6.2, median 5, 90th percentile 13, at most 21): geometric with mean 6, capped."""
    return [int(k) for k in np.clip(np.random.default_rng(seed).geometric(1 / 6.0, n), 1, 21)]


def scene_batch(agents: int, seed: int = 0, lanes: bool = False) -> SceneBatch:
    """A scene of `agents` agents at the benchmark density, every agent a target with the
    default WindowConfig's neighbours (20 nearest within 50 m): the online workload; with
    `lanes`, on the lane_grid map."""
    cols = TrackColumns.from_table(synthetic_tracks(agents, seed))
    scene = make_scene(cols, WindowConfig(HISTORY_FRAMES, FUTURE_FRAMES), HISTORY_FRAMES - 1, np.ones(agents, bool),
                       lane_grid(agents) if lanes else None)
    return scene.tensors()
