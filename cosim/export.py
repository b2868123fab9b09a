"""Track tables to INTERACTION v1.1 csv files (vehicles and pedestrians), byte-stable."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pa_csv

from dipa.data.tracks import FRAME_DT_S

INTERACTION_V11_COLUMNS = ("track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy",
                           "psi_rad", "length", "width")


def to_interaction_layout(tracks: pd.DataFrame) -> pd.DataFrame:
    """Track table -> INTERACTION v1.1 columns (frame_id = frame, timestamp_ms = frame * 100)."""
    return pd.DataFrame({
        "track_id": tracks["track_id"].to_numpy(), "frame_id": tracks["frame"].to_numpy(),
        "timestamp_ms": np.round(tracks["frame"].to_numpy() * FRAME_DT_S * 1000).astype(np.int64),
        "agent_type": tracks["agent_type"].to_numpy(),
        "x": tracks["x"].to_numpy(), "y": tracks["y"].to_numpy(), "vx": tracks["vx"].to_numpy(),
        "vy": tracks["vy"].to_numpy(), "psi_rad": tracks["yaw"].to_numpy(),
        "length": tracks["length"].to_numpy(), "width": tracks["width"].to_numpy(),
    })


def write_interaction_csvs(tracks: pd.DataFrame, folder: Path, number: str = "000") -> dict[str, int]:
    """Write vehicle_tracks_<n>.csv and, if any, pedestrian_tracks_<n>.csv; returns row counts.

    Floats are written in their shortest exact form (Arrow's writer, 15x faster than
    pandas' here), so reading a file back gives the very floats the recorder held.
    """
    walker = tracks["agent_type"].to_numpy() == "pedestrian"
    counts = {}
    for name, part in (("vehicle", tracks[~walker]), ("pedestrian", tracks[walker])):
        if name == "pedestrian" and part.empty:
            continue
        table = pa.Table.from_pandas(to_interaction_layout(part), preserve_index=False)
        with open(folder / f"{name}_tracks_{number}.csv", "wb") as fh:
            fh.write((",".join(INTERACTION_V11_COLUMNS) + "\n").encode())
            pa_csv.write_csv(table, fh, pa_csv.WriteOptions(include_header=False, quoting_style="none"))
        counts[f"{name}_rows"] = int(len(part))
        counts[f"{name}_tracks"] = int(part["track_id"].nunique())
    return counts
