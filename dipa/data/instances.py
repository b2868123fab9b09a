"""The featuriser: track table -> agent-centric instances. Offline datasets and the online
SUMO bridge both call `make_instances`; there is no second copy.

An instance is one target agent at its last observed frame t0, with its history, its
future, and up to `max_neighbours` other agents present at t0 (nearest first, within a
radius). Agent 0 is the target. Coordinates are in the target frame: origin at the
target's centre at t0, rotated so that the target's yaw at t0 is 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace

import numpy as np
import pandas as pd

from dipa.data.features import AGENT_TYPES, DEFAULT_SIZE_M, HISTORY_FEATURES
from dipa.data.lane_context import LANES_PER_AGENT, LanePieces, base_scene, lane_anchor
from dipa.data.neighbours import neighbour_codes
from dipa.data.track_columns import Anchors, TrackColumns, TrackIndex, future_rows
from dipa.geometry import to_frame

_TYPE_CODE = {t: i for i, t in enumerate(AGENT_TYPES)}


@dataclass(frozen=True)
class WindowConfig:
    """Windowing of a track table into instances (frames are 0.1 s)."""

    history_frames: int = 10
    future_frames: int = 30
    stride: int = 10
    max_neighbours: int = 20
    neighbour_radius_m: float = 50.0


@dataclass
class InstanceSet:
    """Instances as padded numpy arrays; N instances, A agents (target first), Th/Tf steps.
    The channel names are in dipa.data.features.

    history [N, A, Th, F] float32 (HISTORY_FEATURES, target frame, m and m/s),
    history_mask [N, A, Th] bool, attributes [N, A, C] float32 (ATTRIBUTE_FEATURES),
    agent_mask [N, A] bool, future [N, A, Tf, 2] float32 (target frame, m),
    future_mask [N, A, Tf] bool, target_end [N, 2] float32 (the target's recorded yaw, rad in
    the target frame, and speed, m/s, at the last future frame; NaN where not observed),
    origin [N, 2] float64 (world m), yaw [N] float64 (rad),
    scene [N] str, frame [N] int64 (t0), track_ids [N, A] str ('' for padding),
    agent_types [N, A] str ('' for padding), lanes [N, A, L] int32 (each agent's nearest
    lane pieces at t0, indices into `lane_pieces`; -1 pads, and an instance without a map
    has none), ego [N, A] bool (the ego: the agent whose future is the plan the others are
    conditioned on, at most one per instance; a branch's held vehicle, or one the trainer
    picks; False everywhere else).

    `lane_pieces` is the one table of lane pieces (dipa.data.lane_context) the instances
    index; every other field has one row per instance.
    """

    history: np.ndarray
    history_mask: np.ndarray
    attributes: np.ndarray
    agent_mask: np.ndarray
    future: np.ndarray
    future_mask: np.ndarray
    target_end: np.ndarray
    origin: np.ndarray
    yaw: np.ndarray
    scene: np.ndarray
    frame: np.ndarray
    track_ids: np.ndarray
    agent_types: np.ndarray
    lanes: np.ndarray
    ego: np.ndarray
    lane_pieces: LanePieces = field(default_factory=LanePieces.empty)

    def __len__(self) -> int:
        return int(self.history.shape[0])

    def rows(self) -> dict[str, np.ndarray]:
        """The per-instance fields by name (all but lane_pieces)."""
        return {name: getattr(self, name) for name in ROW_FIELDS}

    def subset(self, index: np.ndarray) -> InstanceSet:
        """The instances at `index` (int array or bool mask over N)."""
        return InstanceSet(**{name: a[index] for name, a in self.rows().items()}, lane_pieces=self.lane_pieces)

    def without_lanes(self) -> InstanceSet:
        """The same instances with no lane context (L = 0): a map-free view."""
        return replace(self, lanes=self.lanes[..., :0], lane_pieces=LanePieces.empty())

    @property
    def frames(self) -> tuple[int, int]:
        """(Th, Tf): history and future steps."""
        return int(self.history.shape[2]), int(self.future.shape[2])

    @property
    def width(self) -> int:
        """The agent axis' length A (the widest instance, with padding)."""
        return int(self.agent_mask.shape[1])

    @property
    def has_lanes(self) -> np.ndarray:
        """[N] bool: whether the instance's target has lane context (its recording has a map)."""
        return (self.lanes[:, 0] >= 0).any(-1)

    @staticmethod
    def concat(parts: list[InstanceSet]) -> InstanceSet:
        """Join instance sets, padding the agent axis to the widest; their lane piece tables
        are joined (each distinct table once) and the indices moved with them."""
        width = max(p.agent_mask.shape[1] for p in parts)
        padded = [p.pad_agents(width) for p in parts]
        tables = list({id(p.lane_pieces): p.lane_pieces for p in parts}.values())
        pieces, offsets = LanePieces.joined(tables)
        offset_of = {id(t): o for t, o in zip(tables, offsets)}
        out = {name: np.concatenate([getattr(p, name) for p in padded]) for name in ROW_FIELDS if name != "lanes"}
        out["lanes"] = np.concatenate([np.where(p.lanes >= 0, p.lanes + int(offset_of[id(p.lane_pieces)]), -1)
                                       for p in padded]).astype(np.int32)
        return InstanceSet(**out, lane_pieces=pieces)

    def pad_agents(self, width: int) -> InstanceSet:
        """Pad the agent axis with masked-out agents up to `width`."""
        extra = width - self.agent_mask.shape[1]
        if extra == 0:
            return self
        out = {}
        for name, a in self.rows().items():
            if a.ndim >= 2 and name not in ("origin", "target_end"):
                pad = [(0, 0), (0, extra)] + [(0, 0)] * (a.ndim - 2)
                out[name] = np.pad(a, pad, constant_values="" if a.dtype == object else -1 if name == "lanes" else 0)
            else:
                out[name] = a
        return InstanceSet(**out, lane_pieces=self.lane_pieces)


ROW_FIELDS: tuple[str, ...] = tuple(f.name for f in fields(InstanceSet) if f.name != "lane_pieces")


def make_instances(tracks: pd.DataFrame | TrackColumns, cfg: WindowConfig = WindowConfig(),
                   anchors: pd.DataFrame | Anchors | None = None, in_split: pd.Series | None = None,
                   require_future: bool = True, maps: Mapping[str, LanePieces] | None = None,
                   egos: Mapping[str, str] | None = None) -> InstanceSet:
    """Window a track table into instances.

    anchors: optional (scene, track_id, frame) rows naming each target and its last observed
    frame; by default every frame on the scene's stride grid where the target is observed
    for the whole history and (if `require_future`) the whole future. in_split: optional
    bool per track-table row (TrackColumns carry their own); only windows whose every row
    is in the split become instances (a time split thus leaves a guard of one window at
    block edges), and out-of-split rows of other agents serve as history context but are
    masked out of the future. maps: the lane pieces of each recording by scene name (a
    challenge case 'X/caseK' is looked up as X); instances of a scene without one have no
    lane context. egos: the ego's track id of each scene that has one (an intervention
    branch's held vehicle), marked in `ego` wherever it is an agent.
    """
    if isinstance(tracks, TrackColumns):
        cols = tracks
    else:
        cols = TrackColumns.from_table(tracks, None if in_split is None else in_split.to_numpy(bool))
    idx = cols.index
    if anchors is None:
        target, t0 = _grid_anchors(cols, idx, cfg, require_future)
    else:
        target, t0 = _given_anchors(idx, anchors if isinstance(anchors, Anchors) else Anchors.of(anchors))
    neighbours = neighbour_codes(cols, idx, target, t0, cfg.max_neighbours, cfg.neighbour_radius_m)
    return featurise(cols, idx, cfg, t0, neighbours, maps, egos)


def featurise(cols: TrackColumns, idx: TrackIndex, cfg: WindowConfig, t0: np.ndarray,
              agents: np.ndarray, maps: Mapping[str, LanePieces] | None = None,
              egos: Mapping[str, str] | None = None) -> InstanceSet:
    """Instances of the agents `agents` [N, A] (track codes, -1 padding; column 0 the
    target) at frames t0 [N], in each target's frame, with lane context from `maps` and
    egos from `egos` (see make_instances)."""
    th, tf = cfg.history_frames, cfg.future_frames
    target = agents[:, 0]
    valid_agent = agents >= 0
    n, a = agents.shape
    safe = np.where(valid_agent, agents, 0)
    # work on the (instance, agent) pairs that exist, then scatter into the padded arrays
    vi, va = np.nonzero(valid_agent)
    codes, pair_t0 = agents[vi, va], t0[vi]
    hist_rows = idx.rows(codes[:, None], pair_t0[:, None] + np.arange(-th + 1, 1)[None])      # [M, Th]
    fut_rows = future_rows(cols, idx, codes, pair_t0, tf)                                    # [M, Tf]

    target_row = hist_rows[va == 0, -1]      # each target's row at t0: pairs are in (instance, agent) order
    origin = cols.xy[target_row]                                               # [N, 2]
    yaw0 = cols.yaw[target_row]                                                # [N]
    c, s = np.cos(yaw0)[vi], np.sin(yaw0)[vi]                                  # per pair

    # HISTORY_FEATURES written straight into one buffer [M, Th, F]: a prediction tick then
    # allocates and copies far less than when it concatenates seven arrays
    hist = np.maximum(hist_rows, 0)
    features = np.empty(hist_rows.shape + (len(HISTORY_FEATURES),))
    to_frame(cols.xy[hist] - origin[vi][:, None], c[:, None], s[:, None], out=features[..., 0:2])
    rel_yaw = cols.yaw[hist] - yaw0[vi][:, None]
    np.cos(rel_yaw, out=features[..., 2])
    np.sin(rel_yaw, out=features[..., 3])
    hist_vel = to_frame(cols.vel[hist], c[:, None], s[:, None], out=features[..., 4:6])
    np.hypot(hist_vel[..., 0], hist_vel[..., 1], out=features[..., 6])
    features[hist_rows < 0] = 0.0
    history = np.zeros((n, a, th, len(HISTORY_FEATURES)), np.float32)
    history_mask = np.zeros((n, a, th), bool)
    history_mask[vi, va] = hist_rows >= 0
    history[vi, va] = features
    future = np.zeros((n, a, tf, 2), np.float32)
    future_mask = np.zeros((n, a, tf), bool)
    future_mask[vi, va] = fut_rows >= 0
    if future_mask.any():
        xy = _rotate(cols.xy[np.maximum(fut_rows, 0)] - origin[vi][:, None], c, s)
        future[vi, va] = np.where(future_mask[vi, va][..., None], xy, 0.0)

    target_end = _target_end(cols, fut_rows[va == 0, -1], yaw0)    # pairs are in (instance, agent) order

    attributes = _attributes(cols, idx, safe)
    attributes[~valid_agent] = 0.0
    types = np.where(valid_agent, cols.track_type[safe], "")
    track_ids = np.where(valid_agent, cols.track_name[safe], "")
    lanes = np.full((n, a, LANES_PER_AGENT), -1, np.int32)
    pieces = LanePieces.empty()
    if maps:
        pieces, lanes[vi, va] = _nearest_lanes(cols, cols.track_scene[target][vi], hist_rows[:, -1], maps)
    ego = np.zeros((n, a), bool)
    if egos:
        ego_id = np.array([egos.get(str(sc), "") for sc in cols.track_scene[target]], dtype=object)
        ego = valid_agent & (track_ids == ego_id[:, None]) & (ego_id[:, None] != "")
    return InstanceSet(
        history=history, history_mask=history_mask,
        attributes=attributes.astype(np.float32), agent_mask=valid_agent,
        future=future, future_mask=future_mask, target_end=target_end,
        origin=origin.astype(np.float64), yaw=yaw0.astype(np.float64),
        scene=cols.track_scene[target].astype(object), frame=t0.astype(np.int64),
        track_ids=track_ids.astype(object), agent_types=types.astype(object),
        lanes=lanes, ego=ego, lane_pieces=pieces,
    )


def _nearest_lanes(cols: TrackColumns, scene: np.ndarray, row: np.ndarray, maps: Mapping[str, LanePieces]
                   ) -> tuple[LanePieces, np.ndarray]:
    """The lane pieces of the maps these pairs use, joined, and the pieces nearest to each
    pair's lane_anchor [M, L] in that table, for pairs in scenes `scene` [M] at their rows at
    t0 `row` [M]."""
    scenes, scene_of_pair = np.unique(scene.astype(str), return_inverse=True)
    table_of_scene = [maps.get(s, maps.get(base_scene(s))) for s in scenes]
    tables = list({id(t): t for t in table_of_scene if t is not None}.values())
    pieces, offsets = LanePieces.joined(tables)
    offset_of = {id(t): o for t, o in zip(tables, offsets)}
    out = np.full((len(row), LANES_PER_AGENT), -1, np.int64)
    for table in tables:
        on_it = np.isin(scene_of_pair, [i for i, t in enumerate(table_of_scene) if t is table])
        # an agent is a neighbour in many instances at one frame: each row is looked up once
        rows, back = np.unique(row[on_it], return_inverse=True)
        near = table.nearest(lane_anchor(cols.xy[rows], cols.vel[rows]))[back]
        out[on_it] = np.where(near >= 0, near + offset_of[id(table)], -1)
    return pieces, out


def target_futures(cols: TrackColumns, anchors: Anchors, future_frames: int
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The anchors' targets' recorded futures, each in its own frame at t0: future [N, Tf, 2]
    float32 (m), future_mask [N, Tf] and target_end [N, 2], exactly make_instances' future[:,
    0], future_mask[:, 0] and target_end, without the histories and neighbours it also
    builds (online scoring needs only these)."""
    idx = cols.index
    target, t0 = _given_anchors(idx, anchors)
    rows = future_rows(cols, idx, target, t0, future_frames)
    target_row = idx.rows(target, t0)
    yaw0 = cols.yaw[target_row]
    future = np.empty(rows.shape + (2,), np.float32)
    to_frame(cols.xy[np.maximum(rows, 0)] - cols.xy[target_row][:, None], np.cos(yaw0)[:, None], np.sin(yaw0)[:, None],
             out=future)
    mask = rows >= 0
    future[~mask] = 0.0
    return future, mask, _target_end(cols, rows[:, -1], yaw0)


def _target_end(cols: TrackColumns, end_row: np.ndarray, yaw0: np.ndarray) -> np.ndarray:
    """[N, 2] float32 recorded yaw (relative to yaw0, rad) and speed (m/s) at rows end_row
    [N]; NaN where -1."""
    target_end = np.full((len(end_row), 2), np.nan, np.float32)
    seen = end_row >= 0
    target_end[seen, 0] = cols.yaw[end_row[seen]] - yaw0[seen]
    target_end[seen, 1] = np.hypot(*cols.vel[end_row[seen]].T)
    return target_end


def _rotate(v: np.ndarray, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Vectors [M, ..., 2] into the frames of headings (c, s) [M]."""
    shape = (len(c),) + (1,) * (v.ndim - 2)
    return to_frame(v, c.reshape(shape), s.reshape(shape))


def _grid_anchors(cols: TrackColumns, idx: TrackIndex, cfg: WindowConfig,
                  require_future: bool) -> tuple[np.ndarray, np.ndarray]:
    th, tf = cfg.history_frames, cfg.future_frames
    scene_min = pd.Series(cols.frame).groupby(cols.scene_code).transform("min").to_numpy()[idx.start]
    lo = idx.first + th - 1
    hi = idx.last - (tf if require_future else 0)
    # align to the scene's stride grid so instances of one scene share anchor frames
    lo = lo + (-(lo - scene_min - (th - 1))) % cfg.stride
    count = np.maximum((hi - lo) // cfg.stride + 1, 0)
    target = np.repeat(np.arange(len(idx.start)), count)
    within = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    t0 = lo[target] + cfg.stride * within
    # a track with a gap must be observed on every frame of the window, and the whole
    # window must lie in the split (so instances of two time-split blocks share no frame)
    span = np.arange(-th + 1, (tf if require_future else 0) + 1)
    rows = idx.rows(np.repeat(target[:, None], len(span), 1), t0[:, None] + span[None])
    keep = ((rows >= 0) & cols.in_split[np.maximum(rows, 0)]).all(1)
    return target[keep], t0[keep]


def _given_anchors(idx: TrackIndex, anchors: Anchors) -> tuple[np.ndarray, np.ndarray]:
    target = idx.code_of(anchors.scene, anchors.track_id)
    if (target < 0).any():
        bad = int(np.argmax(target < 0))
        raise KeyError(f"anchor track {anchors.track_id[bad]!r} not in scene {anchors.scene[bad]!r}")
    return target, np.asarray(anchors.frame, np.int64)


def _attributes(cols: TrackColumns, idx: TrackIndex, tracks: np.ndarray) -> np.ndarray:
    """[..., C] length, width (type defaults where missing) and one-hot type of track codes."""
    first = idx.start
    type_code = np.array([_TYPE_CODE[t] for t in cols.track_type], np.int64)[tracks]
    default = np.array([DEFAULT_SIZE_M[t] for t in AGENT_TYPES])
    length = cols.length[first][tracks]
    width = cols.width[first][tracks]
    length = np.where(np.isfinite(length), length, default[type_code, 0])
    width = np.where(np.isfinite(width), width, default[type_code, 1])
    onehot = np.eye(len(AGENT_TYPES))[type_code]
    return np.concatenate([length[..., None], width[..., None], onehot], -1)
