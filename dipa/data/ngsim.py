"""NGSIM (US-101, I-80) trajectory text -> track table.

The native files have 18 columns, space- or comma-separated, with or without a header, in
feet at 10 Hz. Local_X / Local_Y locate the front centre of the vehicle; there is no
heading, so yaw is the direction of the smoothed motion and the centre lies half a length
behind the front along it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from dipa.data.csv_reading import files_under, first_line, read_csv_checked
from dipa.data.tracks import validate_tracks
from dipa.errors import UserInputError

NGSIM_COLUMNS = ("Vehicle_ID", "Frame_ID", "Total_Frames", "Global_Time", "Local_X", "Local_Y", "Global_X",
                 "Global_Y", "v_Length", "v_Width", "v_Class", "v_Vel", "v_Acc", "Lane_ID", "Preceding",
                 "Following", "Space_Headway", "Time_Headway")
FEET_TO_M = 0.3048
V_CLASS = {1: "motorcycle", 2: "car", 3: "truck"}
SMOOTHING_FRAMES = 11           # a centred 1.1 s window for the direction of motion
_NUMERIC = ("Vehicle_ID", "Frame_ID", "Local_X", "Local_Y", "v_Length", "v_Width", "v_Class", "v_Vel")


def find_ngsim_files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if not path.exists():
        raise UserInputError(f"{path}: no such file or directory")
    files = [p for p in files_under(path) if p.suffix in (".txt", ".csv")]
    if not files:
        raise UserInputError(f"{path}: no NGSIM .txt or .csv trajectory files under this directory")
    return files


def _read(file: Path) -> pd.DataFrame:
    first = first_line(file, f"an NGSIM trajectory file ({', '.join(NGSIM_COLUMNS[:3])}, ...)")
    sep = "," if "," in first else r"\s+"
    has_header = "Vehicle_ID" in first
    fields = len(first.split(",")) if sep == "," else len(first.split())
    if fields != len(NGSIM_COLUMNS):
        raise UserInputError(f"{file}: line 1 has {fields} columns; NGSIM trajectory files have "
                             f"{len(NGSIM_COLUMNS)} ({', '.join(NGSIM_COLUMNS[:3])}, ..., {NGSIM_COLUMNS[-1]})")
    kwargs = {"sep": sep} if has_header else {"sep": sep, "header": None, "names": list(NGSIM_COLUMNS)}
    df = read_csv_checked(file, NGSIM_COLUMNS, _NUMERIC, first_data_line=2 if has_header else 1,
                          whole=("Vehicle_ID", "Frame_ID", "v_Class"), **kwargs)
    bad = ~df["v_Class"].isin(list(V_CLASS))
    if bad.any():
        i = int(np.argmax(bad.to_numpy()))
        raise UserInputError(f"{file}: line {i + 1 + has_header}, column 'v_Class' is {df['v_Class'].iloc[i]:g}; "
                             "expected 1 (motorcycle), 2 (car) or 3 (truck)")
    return df


def load_ngsim_file(file: Path) -> pd.DataFrame:
    """One NGSIM file as a validated track table (metres, centre, yaw); read all of a
    folder with the `ngsim:` data spec."""
    df = _read(file).drop_duplicates(["Vehicle_ID", "Frame_ID"]).sort_values(["Vehicle_ID", "Frame_ID"])
    df = df.reset_index(drop=True)
    vid = df["Vehicle_ID"].astype(np.int64)
    front_x = df["Local_X"].to_numpy() * FEET_TO_M
    front_y = df["Local_Y"].to_numpy() * FEET_TO_M
    length = df["v_Length"].to_numpy() * FEET_TO_M
    yaw = _direction_of_motion(vid.to_numpy(), front_x, front_y)
    speed = df["v_Vel"].to_numpy() * FEET_TO_M
    out = pd.DataFrame({
        "scene": f"{file.parent.name}/{file.stem}", "track_id": vid.astype(str).to_numpy(),
        "frame": df["Frame_ID"].astype(np.int64).to_numpy(),
        "x": front_x - 0.5 * length * np.cos(yaw), "y": front_y - 0.5 * length * np.sin(yaw),
        "vx": speed * np.cos(yaw), "vy": speed * np.sin(yaw), "yaw": yaw,
        "length": length, "width": df["v_Width"].to_numpy() * FEET_TO_M,
        "agent_type": df["v_Class"].astype(int).map(V_CLASS).to_numpy(),
    })
    return validate_tracks(out, source=str(file))


def _direction_of_motion(vid: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Yaw (rad) per row (rows sorted by vehicle and frame) from positions smoothed over
    SMOOTHING_FRAMES within each vehicle; a vehicle that never moves faces +y (pi/2)."""
    frame = pd.DataFrame({"x": x, "y": y})
    by = frame.groupby(vid)
    smooth = by.rolling(SMOOTHING_FRAMES, center=True, min_periods=1).mean().reset_index(level=0, drop=True)
    smooth = smooth.sort_index()
    step = {}
    for c in ("x", "y"):
        ahead = smooth[c].groupby(vid).shift(-1)
        behind = smooth[c].groupby(vid).shift(1)
        step[c] = ahead.fillna(smooth[c]) - behind.fillna(smooth[c])
    moving = np.hypot(step["x"], step["y"]) > 1e-3
    yaw = pd.Series(np.where(moving, np.arctan2(step["y"], step["x"]), np.nan))
    return yaw.groupby(vid).ffill().groupby(vid).bfill().fillna(np.pi / 2).to_numpy()
