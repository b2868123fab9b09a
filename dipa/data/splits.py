"""Deterministic train/val/test assignment of track-table rows.

Three rules: `time` (contiguous time blocks per scene, the default for recordings: no
second of one split is in another; `fold` rotates which blocks are tested, for
cross-validation), `track` (a hash of the track id; a track never sits
in two splits, but splits share the same seconds) and `id` (NGSIM's id order, Deo &
Trivedi). The featuriser keeps only instances whose whole window (history and future)
lies in the split, so instances of two splits never share a frame.
"""

from __future__ import annotations

import zlib

import numpy as np
import pandas as pd

from dipa.data.time_blocks import TIME_BLOCKS, fold_blocks

SPLITS: tuple[str, ...] = ("train", "val", "test")
SPLIT_FRACTIONS: tuple[float, float, float] = (0.7, 0.1, 0.2)


def split_by_time(tracks: pd.DataFrame, fold: int | None = None) -> pd.Series:
    """Split per row from the row's frame: each scene's frame range is cut into
    len(TIME_BLOCKS) contiguous blocks of equal duration, assigned as TIME_BLOCKS, or as
    fold_blocks(fold) for a cross-validation fold."""
    blocks = TIME_BLOCKS if fold is None else fold_blocks(fold)
    frame = tracks["frame"].to_numpy(np.int64)
    by_scene = tracks.groupby("scene")["frame"]
    first = by_scene.transform("min").to_numpy(np.int64)
    span = by_scene.transform("max").to_numpy(np.int64) - first + 1
    block = np.minimum((frame - first) * len(TIME_BLOCKS) // span, len(TIME_BLOCKS) - 1)
    return pd.Series(np.asarray(blocks, dtype=object)[block], index=tracks.index)


def split_by_hash(tracks: pd.DataFrame) -> pd.Series:
    """Split per row from a CRC32 of 'scene/track_id': stable across runs, machines and files."""
    keys = (tracks["scene"] + "/" + tracks["track_id"]).unique()
    u = np.array([zlib.crc32(k.encode()) / 2**32 for k in keys])
    table = pd.Series(_fraction_to_split(u), index=keys)
    return (tracks["scene"] + "/" + tracks["track_id"]).map(table)


def split_by_id_order(tracks: pd.DataFrame) -> pd.Series:
    """Deo & Trivedi's NGSIM protocol: per scene, first 70 % of ids (numeric order) train,
    next 10 % val, last 20 % test."""
    ids = tracks[["scene", "track_id"]].drop_duplicates()
    ids = ids.assign(num=pd.to_numeric(ids["track_id"], errors="coerce"))
    ids = ids.sort_values(["scene", "num", "track_id"], kind="stable")
    rank = ids.groupby("scene").cumcount()
    count = ids.groupby("scene")["track_id"].transform("size")
    ids["split"] = _fraction_to_split(((rank + 0.5) / count).to_numpy())
    table = ids.set_index(["scene", "track_id"])["split"]
    return pd.Series(table.reindex(pd.MultiIndex.from_frame(tracks[["scene", "track_id"]])).to_numpy(),
                     index=tracks.index)


def _fraction_to_split(u: np.ndarray) -> np.ndarray:
    edges = np.cumsum(SPLIT_FRACTIONS)[:-1]
    return np.asarray(SPLITS, dtype=object)[np.searchsorted(edges, u, side="right")]
