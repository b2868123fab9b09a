"""A track table as the featuriser works on it: numpy columns sorted by scene, track and
frame (`TrackColumns`), the (track, frame) row lookup over them (`TrackIndex`), and named
instance times (`Anchors`)."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import pandas as pd

from dipa.data.tracks import validate_tracks


@dataclass
class TrackColumns:
    """A track table as numpy arrays: R rows sorted by scene, track and frame, and T tracks
    coded 0..T-1 in that order (by scene name, then track id).

    The featuriser's working form. Per row: frame [R] int64, xy [R, 2] and vel [R, 2] (m,
    m/s), yaw [R] (rad), length and width [R] (m), in_split [R] bool, scene_code and
    track_code [R]. Per track: track_scene, track_name and track_type [T] str (a track's
    type is that of its first row). `from_table` validates a DataFrame; `from_keyed` takes
    the SUMO recorder's arrays, valid by construction, and builds no per-row strings on the
    simulation's hot path.
    """

    frame: np.ndarray
    xy: np.ndarray
    vel: np.ndarray
    yaw: np.ndarray
    length: np.ndarray
    width: np.ndarray
    in_split: np.ndarray
    scene_code: np.ndarray
    track_code: np.ndarray      # increasing along the rows
    track_scene: np.ndarray
    track_name: np.ndarray
    track_type: np.ndarray

    @functools.cached_property
    def index(self) -> TrackIndex:
        """The (track, frame) row lookup, built on first use: a prediction tick scores and
        featurises from the same columns, whose arrays nothing modifies."""
        return TrackIndex(self)

    @staticmethod
    def from_table(tracks: pd.DataFrame, in_split: np.ndarray | None = None) -> TrackColumns:
        t = validate_tracks(tracks)  # keeps row order, so in_split still lines up
        scene_code, scenes = pd.factorize(t["scene"].to_numpy(), sort=True)
        name_code, names = pd.factorize(t["track_id"].to_numpy(), sort=True)
        order = np.lexsort((t["frame"].to_numpy(), name_code, scene_code))
        scene_code, name_code = scene_code[order], name_code[order]
        # [:n]: an empty table has no first row
        new_track = np.r_[True, (scene_code[1:] != scene_code[:-1]) | (name_code[1:] != name_code[:-1])][:len(order)]
        flag = np.ones(len(order), bool) if in_split is None else np.asarray(in_split, bool)[order]
        return TrackColumns._sorted(
            t, order, flag, scene_code, np.cumsum(new_track) - 1,
            np.asarray(scenes, dtype=object)[scene_code[new_track]],
            np.asarray(names, dtype=object)[name_code[new_track]],
            t["agent_type"].to_numpy(dtype=object)[order[new_track]])

    @staticmethod
    def from_keyed(scene: str, key: np.ndarray, names: np.ndarray, types: np.ndarray,
                   columns: dict[str, np.ndarray]) -> TrackColumns:
        """One scene's rows, each naming its track by an integer `key` [R] into `names` and
        `types` [K] (the recorder's track ids and agent types); `columns`: frame, x, y, vx,
        vy, yaw, length, width [R]. Only the tracks present are sorted by name."""
        present = np.zeros(len(names), bool)
        present[key] = True
        keys = np.flatnonzero(present)
        by_name = keys[np.argsort(names[keys].astype(str), kind="stable")]
        code_of_key = np.empty(len(names), np.int64)
        code_of_key[by_name] = np.arange(len(by_name))
        track_code = code_of_key[key]
        frame = np.asarray(columns["frame"])
        if (frame[1:] >= frame[:-1]).all():
            # rows in frame order, as the recorder keeps them: a stable sort by track alone
            # keeps each track's rows in that order, and numpy sorts 16-bit keys by radix,
            # much faster than the two-key lexsort (this runs every prediction tick)
            order = np.argsort(track_code.astype(np.uint16) if len(by_name) <= 2**16 else track_code, kind="stable")
        else:
            order = np.lexsort((frame, track_code))
        return TrackColumns._sorted(
            columns, order, np.ones(len(order), bool), np.zeros(len(order), np.int64), track_code[order],
            np.full(len(by_name), scene, dtype=object), names[by_name].astype(object), types[by_name].astype(object))

    @staticmethod
    def _sorted(columns: pd.DataFrame | dict[str, np.ndarray], order: np.ndarray, in_split: np.ndarray,
                scene_code: np.ndarray, track_code: np.ndarray,
                track_scene: np.ndarray, track_name: np.ndarray, track_type: np.ndarray) -> TrackColumns:
        def col(name: str) -> np.ndarray:
            return np.asarray(columns[name], np.float64)[order]
        return TrackColumns(
            frame=np.asarray(columns["frame"], np.int64)[order], xy=np.stack([col("x"), col("y")], -1),
            vel=np.stack([col("vx"), col("vy")], -1), yaw=col("yaw"), length=col("length"), width=col("width"),
            in_split=in_split, scene_code=scene_code, track_code=track_code,
            track_scene=track_scene, track_name=track_name, track_type=track_type)


class TrackIndex:
    """Row lookup for (track, frame) pairs over rows sorted by track code, then frame."""

    def __init__(self, cols: TrackColumns):
        self.codes = cols.track_code
        # np.concatenate, not np.r_: this runs every prediction tick, and np.r_ costs ~10 us
        self.start = np.flatnonzero(np.concatenate([[True], self.codes[1:] != self.codes[:-1]])[:len(self.codes)])
        self.length = np.concatenate([self.start[1:], [len(self.codes)]]) - self.start
        self.frames = cols.frame
        self.first = self.frames[self.start]
        self.last = self.frames[self.start + self.length - 1]
        # tracks with missing frames cannot be indexed by offset from their first frame
        self.gappy = self.last - self.first + 1 != self.length
        self.any_gappy = bool(self.gappy.any())
        self._frame0 = self.frames.min(initial=0)
        self._row_key = (self.codes.astype(np.int64) << 32) | (self.frames - self._frame0) if self.any_gappy else None
        # the names, not the columns: the columns hold their index, and a cycle between
        # them would outlive each tick until the cyclic collector ran
        self._names = (cols.track_scene, cols.track_name)
        self._keys: dict[tuple[str, str], int] | None = None

    def code_of(self, scene: np.ndarray, track_id: np.ndarray) -> np.ndarray:
        """Track code of each (scene, track_id), -1 if absent."""
        if self._keys is None:
            self._keys = {k: i for i, k in enumerate(zip(*self._names))}
        return np.array([self._keys.get(k, -1) for k in zip(scene, track_id)], dtype=np.int64)

    def rows(self, track: np.ndarray, frame: np.ndarray) -> np.ndarray:
        """Row of each (track code, frame), or -1 where that track has no such frame.

        Offset arithmetic for gap-free tracks (the hot path); a binary search over the
        sorted rows for tracks with missing frames, so a gap masks only those frames."""
        offset = frame - self.first[track]
        inside = (offset >= 0) & (offset < self.length[track])
        row = np.where(inside, self.start[track] + np.maximum(offset, 0), 0)
        row = np.minimum(row, len(self.frames) - 1)
        out = np.where(inside & (self.frames[row] == frame), row, -1)
        if self.any_gappy:
            track, frame = np.broadcast_arrays(track, frame)
            gap = self.gappy[track]
            if gap.any():
                key = (track[gap].astype(np.int64) << 32) | (frame[gap] - self._frame0)
                pos = np.minimum(np.searchsorted(self._row_key, key), len(self._row_key) - 1)
                out[gap] = np.where(self._row_key[pos] == key, pos, -1)
        return out


@dataclass(frozen=True)
class Anchors:
    """Named instance times: target (scene, track_id) and last observed frame t0, [N] each.

    The array form of make_instances' anchors table, for hot paths that build no DataFrame."""

    scene: np.ndarray
    track_id: np.ndarray
    frame: np.ndarray

    @staticmethod
    def of(table: pd.DataFrame) -> Anchors:
        return Anchors(table["scene"].astype(str).to_numpy(object), table["track_id"].astype(str).to_numpy(object),
                       table["frame"].to_numpy(np.int64))


def future_rows(cols: TrackColumns, idx: TrackIndex, codes: np.ndarray, t0: np.ndarray, tf: int) -> np.ndarray:
    """[M, Tf] rows of frames t0 + 1 .. t0 + Tf of tracks `codes` [M]; -1 where unrecorded or
    out of the split."""
    if not (len(t0) and cols.frame.max(initial=0) > t0.min()):
        return np.full((len(codes), tf), -1)     # online, at the newest frame: no future exists yet
    rows = idx.rows(codes[:, None], t0[:, None] + np.arange(1, tf + 1)[None])
    rows[(rows >= 0) & ~cols.in_split[np.maximum(rows, 0)]] = -1
    return rows


def realised_after(cols: TrackColumns, scenes: np.ndarray | str, track_ids: np.ndarray, frames: np.ndarray | int,
                   future_frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What each (scene, track, frame) key realised next, at frames + 1 .. + future_frames,
    in world coordinates: xy [N, Tf, 2] (m) and yaw [N, Tf] (rad), NaN where unrecorded,
    and mask [N, Tf]. `scenes` and `frames` may be one value for all N keys. The rows are
    the featuriser's own (future_rows), so scores and figures read the futures the
    instances hold."""
    n = len(track_ids)
    codes = cols.index.code_of(np.broadcast_to(np.asarray(scenes, dtype=object), (n,)), np.asarray(track_ids))
    t0 = np.broadcast_to(np.asarray(frames, dtype=np.int64), (n,))
    rows = np.full((n, future_frames), -1)
    known = codes >= 0
    rows[known] = future_rows(cols, cols.index, codes[known], t0[known], future_frames)
    mask = rows >= 0
    xy = np.where(mask[..., None], cols.xy[np.maximum(rows, 0)], np.nan)
    yaw = np.where(mask, cols.yaw[np.maximum(rows, 0)], np.nan)
    return xy, yaw, mask
