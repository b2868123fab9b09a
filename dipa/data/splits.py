"""Deterministic train/val/test assignment of tracks, so that a track never sits in two splits."""

from __future__ import annotations

import zlib

import numpy as np
import pandas as pd

SPLITS: tuple[str, ...] = ("train", "val", "test")
SPLIT_FRACTIONS: tuple[float, float, float] = (0.7, 0.1, 0.2)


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
