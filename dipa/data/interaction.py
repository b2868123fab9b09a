"""INTERACTION dataset loader: v1.0, v1.1+ and challenge csv layouts, vehicles and pedestrians."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd

from dipa.data.csv_reading import files_under, first_line, read_csv_checked
from dipa.data.tracks import FRAME_DT_S, validate_tracks
from dipa.errors import UserInputError

_NUMERIC = ("frame_id", "timestamp_ms", "x", "y", "vx", "vy", "psi_rad", "length", "width")
_TYPE_MAP = {
    "car": "car", "truck": "truck", "truck_bus": "truck", "bus": "bus",
    "motorcycle": "motorcycle", "bicycle": "bicycle", "pedestrian": "pedestrian",
}
# INTERACTION's own vocabulary, which its devkit and trajdata accept; exports write it in
# `agent_type` and keep the finer type in SUBTYPE_COLUMN.
INTERACTION_AGENT_TYPE = {"car": "car", "truck": "car", "bus": "car", "motorcycle": "car",
                          "bicycle": "pedestrian/bicycle", "pedestrian": "pedestrian/bicycle"}
SUBTYPE_COLUMN = "agent_subtype"
# the types INTERACTION files as pedestrian/bicycle (its pedestrian files)
WALKER_TYPES = frozenset(t for t, label in INTERACTION_AGENT_TYPE.items() if label == "pedestrian/bicycle")
_FILE_RE = re.compile(r"^(vehicle|pedestrian)_tracks_(\w+)\.csv$")
# the prediction challenge's case files: <scenario>_train.csv, _val.csv, and _obs.csv (test
# cases, observed part only), each in a folder of its split
_CASE_FILE_RE = re.compile(r"^(.+)_(train|val|obs)\.csv$")
# INTERACTION labels both as "pedestrian/bicycle"; walking is under ~2.5 m/s, cycling above.
_CYCLIST_MEDIAN_SPEED_MPS = 2.5
_HEADING_MIN_SPEED_MPS = 0.2
FRAME_PERIOD_MS = 1000.0 * FRAME_DT_S
# a shard's intervention branches (cosim.generation), one folder each, and beside each
# branch's tracks the ego and the plan it was held to
BRANCHES = "branches"
BRANCH_FILE = "branch.json"


def find_track_files(path: Path) -> list[Path]:
    """The INTERACTION track csv files at `path` (a file, or a directory searched
    recursively): recordings (vehicle_tracks_*.csv, pedestrian_tracks_*.csv) and the
    prediction challenge's case files (*_train.csv, *_val.csv, *_obs.csv whose header has
    case_id)."""
    if path.is_file():
        return [path]
    if not path.exists():
        raise UserInputError(f"{path}: no such file or directory")
    files = [p for p in files_under(path) if _FILE_RE.match(p.name) or _is_case_file(p)]
    if not files:
        raise UserInputError(
            f"{path}: no vehicle_tracks_*.csv, pedestrian_tracks_*.csv or challenge case files "
            "(*_train.csv, *_val.csv with a case_id column) found under this directory"
        )
    return files


def _is_case_file(path: Path) -> bool:
    if not _CASE_FILE_RE.match(path.name):
        return False
    try:
        header = first_line(path, "a challenge case file's header")
    except UserInputError:
        return False
    return "case_id" in {c.strip() for c in header.split(",")}


def scene_name(file: Path) -> str:
    """Vehicle and pedestrian files of one recording share a scene, named by the two folders
    above them and the file number ('recorded_trackfiles/DR_DEU_Roundabout_OF/000'), so that
    the name, and the split drawn from it, do not depend on how the path was given."""
    m = _FILE_RE.match(file.name)
    suffix = m.group(2) if m else file.stem
    parents = file.resolve().parent.parts[-2:]
    return "/".join((*parents, suffix))


def map_for(track_file: Path) -> Path | None:
    """The lanelet2 map of a recording: a shard's own `map.osm`, or INTERACTION's
    `maps/<scenario>.osm` beside `recorded_trackfiles/`; None if there is none."""
    f = Path(track_file).resolve()
    case = _CASE_FILE_RE.match(f.name)
    # a challenge case file lies in its split's folder, one below the recording's own
    own, scenario = (f.parent.parent, case.group(1)) if case else (f.parent, f.parent.name)
    if (own / "map.osm").is_file():
        return own / "map.osm"
    for up in f.parents[1:4]:
        candidate = up / "maps" / f"{scenario}.osm"
        if candidate.is_file():
            return candidate
    return None


def branch_file(track_file: Path) -> Path | None:
    """An intervention branch's BRANCH_FILE beside a recording (`generate --interventions`),
    None for any other recording."""
    candidate = Path(track_file).resolve().parent / BRANCH_FILE
    return candidate if candidate.is_file() else None


def branch_decision(scene: str) -> str:
    """The decision a branch's scene belongs to: its name without the plan
    ('branches/roundabout_1lane_s0003_d02_stop/000' -> 'branches/roundabout_1lane_s0003_d02'),
    which the branches of one decision share; any other scene is its own."""
    folder, _, number = scene.rpartition("/")
    parent, _, name = folder.rpartition("/")
    return f"{parent}/{name.rsplit('_', 1)[0]}" if parent == BRANCHES and number else scene


def scene_egos(files: list[Path]) -> dict[str, str]:
    """The ego's track id of each recording among `files` that is an intervention branch,
    by scene name; one clear error for a branch file that does not name one."""
    egos = {}
    for f in files:
        branch = branch_file(f)
        if branch is None:
            continue
        try:
            ego = json.loads(branch.read_text())["ego"]
            if not isinstance(ego, str) or not ego:
                raise ValueError(f"ego {ego!r} is not a track id")
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise UserInputError(f"{branch}: not a branch file naming its ego ({exc}); regenerate the branch "
                                 "with `dipa-sumo generate --interventions`") from None
        egos[scene_name(f)] = ego
    return egos


def scene_maps(files: list[Path]) -> dict[str, Path]:
    """The lanelet2 map (map_for) of each recording among `files`, by scene name; recordings
    without one are left out."""
    found = {}
    for f in files:
        osm = map_for(f)
        if osm is not None:
            found[scene_name(f)] = osm
    return found


def load_interaction(path: Path | str) -> pd.DataFrame:
    """Load INTERACTION csv files into one validated track table (see dipa.data.tracks)."""
    frames = [load_interaction_file(f) for f in find_track_files(Path(path))]
    return validate_tracks(pd.concat(frames, ignore_index=True), source=str(path))


def load_interaction_file(file: Path) -> pd.DataFrame:
    """One INTERACTION csv as a track table; the layout is told apart by its header."""
    header = {c.strip() for c in first_line(file, "an INTERACTION csv header").split(",")}
    # pedestrian files have neither heading nor size; a vehicle file missing one is an error
    pedestrian = file.name.startswith("pedestrian_tracks") or not header & {"psi_rad", "length", "width"}
    required = ("track_id", "frame_id", "x", "y", "vx", "vy") + (() if pedestrian else ("psi_rad", "length", "width"))
    numeric = tuple(c for c in _NUMERIC if c in required or c in header)
    df = read_csv_checked(file, required, numeric, whole=("frame_id", "timestamp_ms"))
    _check_frame_period(df, file)
    scene = scene_name(file)
    out = pd.DataFrame({
        "scene": scene if "case_id" not in df.columns else scene + "/case" + _case_names(df["case_id"]),
        "track_id": df["track_id"].astype(str),
        "frame": df["frame_id"].astype(np.int64),
        "x": df["x"], "y": df["y"], "vx": df["vx"], "vy": df["vy"],
    })
    # INTERACTION pedestrian files lack heading and size; SUMO exports carry both
    out["yaw"] = df["psi_rad"] if "psi_rad" in df else _heading_from_velocity(out)
    out["length"] = df.get("length", np.nan)
    out["width"] = df.get("width", np.nan)
    out["agent_type"] = _agent_type(df, out, file)
    out = out.sort_values(["scene", "track_id", "frame"], kind="stable")
    return validate_tracks(out, source=str(file))


def _case_names(case_id: pd.Series) -> pd.Series:
    """Case ids as scene suffixes: '7' for the challenge release's 7.0, so that a case's
    scene names the recording it belongs to (lane_context.base_scene) and its map."""
    number = pd.to_numeric(case_id, errors="coerce")
    if number.notna().all() and (number == np.round(number)).all():
        return number.astype(np.int64).astype(str)
    return case_id.astype(str)


def _check_frame_period(df: pd.DataFrame, file: Path) -> None:
    """INTERACTION recordings are 10 Hz: timestamp_ms advances 100 ms per frame_id. A file at
    another rate would be read as 10 Hz and every speed and horizon would be wrong."""
    if "timestamp_ms" not in df.columns or len(df) < 2:
        return
    order = df.sort_values(["track_id", "frame_id"], kind="stable").index.to_numpy()
    track, frame = df["track_id"].to_numpy()[order], df["frame_id"].to_numpy(float)[order]
    stamp = df["timestamp_ms"].to_numpy(float)[order]
    same = (track[1:] == track[:-1]) & (np.diff(frame) > 0)
    if "case_id" in df.columns:
        same &= df["case_id"].to_numpy()[order][1:] == df["case_id"].to_numpy()[order][:-1]
    with np.errstate(divide="ignore", invalid="ignore"):
        period = np.diff(stamp) / np.diff(frame)
    off = same & (np.abs(period - FRAME_PERIOD_MS) > 1.0)
    if off.any():
        i = int(np.argmax(off))
        line = int(order[i + 1]) + 2
        raise UserInputError(
            f"{file}: line {line}: timestamp_ms advances {period[i]:.4g} ms per frame_id "
            f"({1000.0 / period[i]:.3g} Hz) where INTERACTION's 10 Hz needs {FRAME_PERIOD_MS:g}; "
            "resample the recording to 10 Hz (every frame_id 100 ms after the last)")


def _agent_type(df: pd.DataFrame, out: pd.DataFrame, file: Path) -> pd.Series:
    if SUBTYPE_COLUMN in df.columns:   # our exports: the finer type beside INTERACTION's
        raw = df[SUBTYPE_COLUMN].astype(str).str.strip().str.lower()
    elif "agent_type" not in df.columns:  # v1.0 layout: vehicles only
        return pd.Series("car", index=df.index)
    else:
        raw = df["agent_type"].str.strip().str.lower()
    if (raw == "pedestrian/bicycle").any():
        walkers = _walker_type(out)
        raw = raw.where(raw != "pedestrian/bicycle", walkers)
    mapped = raw.map(_TYPE_MAP)
    if mapped.isna().any():
        i = int(np.argmax(mapped.isna().to_numpy()))
        raise UserInputError(
            f"{file}: line {i + 2}, column '{SUBTYPE_COLUMN if SUBTYPE_COLUMN in df.columns else 'agent_type'}' "
            f"is {raw.iloc[i]!r}; "
            f"expected one of {', '.join(sorted(_TYPE_MAP))}"
        )
    return mapped


def _heading_from_velocity(tracks: pd.DataFrame) -> pd.Series:
    """Pedestrian files have no heading: direction of motion, held while (nearly) standing."""
    speed = np.hypot(tracks["vx"], tracks["vy"])
    yaw = pd.Series(np.arctan2(tracks["vy"], tracks["vx"]), index=tracks.index).where(
        speed > _HEADING_MIN_SPEED_MPS)
    by_track = yaw.groupby(tracks["track_id"])
    return by_track.ffill().groupby(tracks["track_id"]).bfill().fillna(0.0)


def _walker_type(tracks: pd.DataFrame) -> pd.Series:
    speed = pd.Series(np.hypot(tracks["vx"], tracks["vy"]), index=tracks.index)
    median = speed.groupby(tracks["track_id"]).transform("median")
    return pd.Series(np.where(median > _CYCLIST_MEDIAN_SPEED_MPS, "bicycle", "pedestrian"), index=tracks.index)
