"""Per-step agent states from SUMO, kept as the track table's columns.

SUMO reports a vehicle's front bumper centre and its angle in degrees clockwise from
north; the table holds the centre and yaw counter-clockwise from +x. Values are rounded
to what the csv export writes, so a table rebuilt from the exported files is identical.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from cosim.export import DECIMALS
from dipa.data.instances import TrackColumns
from dipa.data.tracks import TRACK_COLUMNS



def sumo_to_centre(x: np.ndarray, y: np.ndarray, angle_deg: np.ndarray, length: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Front bumper (m) and SUMO angle (deg clockwise from north) -> centre (m) and yaw (rad)."""
    a = np.radians(angle_deg)
    yaw = np.arctan2(np.cos(a), np.sin(a))
    return x - 0.5 * length * np.cos(yaw), y - 0.5 * length * np.sin(yaw), yaw


class TrackRecorder:
    """Accumulates one block of arrays per recorded frame; tables are built on demand."""

    def __init__(self, scene: str):
        self.scene = scene
        self._frames: list[int] = []
        self._blocks: list[dict[str, np.ndarray]] = []
        self._key_of: dict[str, int] = {}       # track id -> integer key, given on first use

    def add(self, frame: int, track_ids: list[str], x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
            vx: np.ndarray, vy: np.ndarray, length: np.ndarray, width: np.ndarray, agent_type: list[str]) -> None:
        """Record one frame: centres (m), yaw (rad), velocity (m/s), sizes (m)."""
        if not track_ids:
            return
        self._frames.append(frame)
        def rounded(a: np.ndarray) -> np.ndarray:
            return np.round(a, DECIMALS) + 0.0   # + 0.0: no -0.0, which the csv would print

        self._blocks.append({
            "track_id": np.asarray(track_ids, dtype=object),
            "x": rounded(x), "y": rounded(y), "vx": rounded(vx), "vy": rounded(vy), "yaw": rounded(yaw),
            "length": rounded(length), "width": rounded(width), "agent_type": np.asarray(agent_type, dtype=object),
        })

    def _since(self, since_frame: int | None) -> tuple[list[int], list[dict[str, np.ndarray]]]:
        start = 0 if since_frame is None else int(np.searchsorted(self._frames, since_frame))
        return self._frames[start:], self._blocks[start:]

    def columns(self, since_frame: int | None = None) -> TrackColumns | None:
        """The featuriser's arrays for frames >= since_frame, built without pandas (hot path)."""
        frames, blocks = self._since(since_frame)
        if not blocks:
            return None
        for b in blocks:
            if "key" not in b:   # each frame's ids are looked up once, when first needed
                b["key"] = np.array([self._key_of.setdefault(t, len(self._key_of)) for t in b["track_id"]], np.int64)
        cols = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0] if k != "key"}
        frame = np.repeat(frames, [len(b["x"]) for b in blocks]).astype(np.int64)
        return TrackColumns.from_arrays(scene=np.full(len(frame), self.scene, dtype=object), frame=frame, **cols,
                                        track_key=np.concatenate([b["key"] for b in blocks]))

    def table(self, since_frame: int | None = None) -> pd.DataFrame:
        """Track table of the recorded frames >= since_frame, sorted by track then frame."""
        frames, blocks = self._since(since_frame)
        if not blocks:
            return pd.DataFrame({c: pd.Series(dtype=object if c in ("scene", "track_id", "agent_type") else float)
                                 for c in TRACK_COLUMNS}).astype({"frame": np.int64})
        cols = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
        df = pd.DataFrame({"scene": self.scene, "track_id": cols["track_id"],
                           "frame": np.repeat(frames, [len(b["x"]) for b in blocks]).astype(np.int64),
                           **{k: cols[k] for k in ("x", "y", "vx", "vy", "yaw", "length", "width", "agent_type")}})
        return df.sort_values(["track_id", "frame"], kind="stable", ignore_index=True)[list(TRACK_COLUMNS)]
