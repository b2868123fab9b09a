"""Track tables to the files the field's tools read: INTERACTION recordings and the
prediction-challenge case layout, byte-stable.

INTERACTION's conventions (its devkit and trajdata rely on them): integer vehicle ids and
`P<n>` pedestrian ids, frames from 1 with timestamp_ms = 100 * frame_id, agent_type `car`
or `pedestrian/bicycle`, 3 decimals. SUMO's own id and our finer type ride along in two
extra columns after the standard ones, which the devkit (it reads by position) ignores.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pa_csv

from dipa.data.interaction import INTERACTION_AGENT_TYPE, SUBTYPE_COLUMN, WALKER_TYPES
from dipa.data.splits import split_by_time
from dipa.data.tracks import DECIMALS, FRAME_DT_S

VEHICLE_COLUMNS = ("track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy",
                   "psi_rad", "length", "width")
# INTERACTION pedestrian files stop after vy; heading and size follow as extras
PEDESTRIAN_COLUMNS = VEHICLE_COLUMNS[:8] + ("psi_rad", "length", "width")
SUMO_ID_COLUMN = "sumo_id"
EXTRA_COLUMNS = (SUBTYPE_COLUMN, SUMO_ID_COLUMN)
CASE_FRAMES = 40          # the challenge's cases: 1 s observed + 3 s future at 10 Hz


@dataclass(frozen=True)
class ExportIds:
    """How one run's SUMO ids and frames become exported ones.

    Vehicles are numbered 1, 2, ... and walkers P1, P2, ... in order of first appearance
    (ties by SUMO id); the first recorded frame becomes frame 1.
    """

    first_frame: int
    track_ids: dict[str, str]

    @classmethod
    def of(cls, tracks: pd.DataFrame) -> ExportIds:
        if tracks.empty:
            return cls(1, {})
        first = tracks.groupby("track_id", sort=True).agg(frame=("frame", "min"), agent_type=("agent_type", "first"))
        first = first.reset_index().sort_values(["frame", "track_id"], kind="stable")
        walker = first["agent_type"].isin(WALKER_TYPES).to_numpy()
        ids = np.empty(len(first), dtype=object)
        ids[~walker] = [str(i) for i in range(1, int((~walker).sum()) + 1)]
        ids[walker] = [f"P{i}" for i in range(1, int(walker.sum()) + 1)]
        return cls(int(first["frame"].iloc[0]), dict(zip(first["track_id"], ids)))

    def with_tracks_of(self, tracks: pd.DataFrame) -> ExportIds:
        """These ids, and for the tracks of `tracks` they lack (a branch of the run that
        inserts or teleports vehicles otherwise), new ones after the highest, in order of
        first appearance: rows a branch shares with the run keep the run's ids."""
        new = tracks.loc[~tracks["track_id"].isin(self.track_ids.keys())]
        if new.empty:
            return self
        added = ExportIds.of(new).track_ids
        top = {walker: max((int(i.lstrip("P")) for i in self.track_ids.values() if i.startswith("P") == walker),
                           default=0) for walker in (False, True)}
        moved = {sumo: (f"P{int(i[1:]) + top[True]}" if i.startswith("P") else str(int(i) + top[False]))
                 for sumo, i in added.items()}
        return ExportIds(self.first_frame, self.track_ids | moved)

    def frame_id(self, frame: np.ndarray) -> np.ndarray:
        """[N] recorded frames -> [N] exported frame_id (from 1)."""
        return np.asarray(frame, dtype=np.int64) - self.first_frame + 1

    def track_id(self, sumo_ids: np.ndarray) -> np.ndarray:
        """[N] SUMO ids -> [N] exported ids ('7', 'P3')."""
        return np.array([self.track_ids[i] for i in sumo_ids], dtype=object)

    def manifest(self) -> dict:
        """What a manifest records to turn exported frames back into SUMO time."""
        return {"frame_id_1_is_sumo_frame": self.first_frame, "frame_dt_s": FRAME_DT_S,
                "ids": "integers for vehicles, P<n> for pedestrians and bicycles; SUMO's id in column sumo_id"}


def _rounded(values: pd.Series) -> np.ndarray:
    # + 0.0 turns -0.0 into 0.0, which INTERACTION files never hold
    return np.round(values.to_numpy(dtype=float), DECIMALS) + 0.0


def interaction_table(tracks: pd.DataFrame, ids: ExportIds, walkers: bool) -> pd.DataFrame:
    """Rows of one vehicle (walkers=False) or pedestrian file: standard columns, then
    EXTRA_COLUMNS; sorted by id then frame, as the devkit requires of a track file."""
    part = tracks[tracks["agent_type"].isin(WALKER_TYPES) == walkers]
    frame_id = ids.frame_id(part["frame"].to_numpy())
    out = pd.DataFrame({
        "track_id": ids.track_id(part["track_id"].to_numpy()), "frame_id": frame_id,
        "timestamp_ms": np.round(frame_id * FRAME_DT_S * 1000).astype(np.int64),
        "agent_type": part["agent_type"].map(INTERACTION_AGENT_TYPE).to_numpy(),
        **{c: _rounded(part[src]) for c, src in (("x", "x"), ("y", "y"), ("vx", "vx"), ("vy", "vy"),
                                                 ("psi_rad", "yaw"), ("length", "length"), ("width", "width"))},
        SUBTYPE_COLUMN: part["agent_type"].to_numpy(), SUMO_ID_COLUMN: part["track_id"].to_numpy(),
    })
    number = pd.to_numeric(out["track_id"].str.lstrip("P"))
    order = np.lexsort((out["frame_id"].to_numpy(), number.to_numpy()))
    columns = PEDESTRIAN_COLUMNS if walkers else VEHICLE_COLUMNS
    return out.iloc[order][list(columns + EXTRA_COLUMNS)].reset_index(drop=True)


def _write_csv(table: pd.DataFrame, path: Path) -> None:
    with open(path, "wb") as fh:
        _write_header(table, fh)
        _write_rows(table, fh)


def _write_header(table: pd.DataFrame, fh: BinaryIO) -> None:
    fh.write((",".join(table.columns) + "\n").encode())


def _write_rows(table: pd.DataFrame, fh: BinaryIO) -> None:
    """Shortest exact float form (Arrow's writer, 15x faster than pandas' here), no quoting."""
    pa_csv.write_csv(pa.Table.from_pandas(table, preserve_index=False), fh,
                     pa_csv.WriteOptions(include_header=False, quoting_style="none"))


def write_interaction_csvs(tracks: pd.DataFrame | Iterable[pd.DataFrame], folder: Path, ids: ExportIds,
                           number: str = "000") -> dict[str, int]:
    """Write vehicle_tracks_<n>.csv and, if any, pedestrian_tracks_<n>.csv; returns row counts.

    `tracks` is one track table, or chunks of whole tracks in the exported ids' order
    (TrackRecorder.track_chunks), written one after another so that only a chunk is held."""
    counts: dict[str, int] = {}
    files: dict[str, BinaryIO] = {}
    with contextlib.ExitStack() as open_files:
        for chunk in [tracks] if isinstance(tracks, pd.DataFrame) else tracks:
            for name, walkers in (("vehicle", False), ("pedestrian", True)):
                table = interaction_table(chunk, ids, walkers)
                if walkers and table.empty and name not in files:
                    continue
                if name not in files:
                    files[name] = open_files.enter_context(open(folder / f"{name}_tracks_{number}.csv", "wb"))
                    _write_header(table, files[name])
                _write_rows(table, files[name])
                counts[f"{name}_rows"] = counts.get(f"{name}_rows", 0) + len(table)
                counts[f"{name}_tracks"] = counts.get(f"{name}_tracks", 0) + int(table["track_id"].nunique())
        if "vehicle" not in files:     # a recording without vehicles still has its vehicle file
            _write_csv(pd.DataFrame(columns=list(VEHICLE_COLUMNS + EXTRA_COLUMNS)),
                       folder / f"vehicle_tracks_{number}.csv")
            counts |= {"vehicle_rows": 0, "vehicle_tracks": 0}
    return counts


def write_challenge_csvs(tracks: pd.DataFrame, folder: Path, scene: str, ids: ExportIds) -> dict[str, int]:
    """The prediction-challenge layout: `train/<scene>_train.csv` and `val/<scene>_val.csv`,
    one row per agent per frame of each case, `case_id` first.

    Cases are consecutive 40-frame windows (4 s) that lie wholly inside one block of the
    project's time split (dipa.data.splits), so a case never mixes train and validation
    seconds; every agent seen in the window is in the case, frames renumbered 1..40. The
    test blocks are not written: the challenge withholds its test futures. Returns the
    number of cases per split.
    """
    rows = pd.concat([interaction_table(tracks, ids, w) for w in (False, True)], ignore_index=True)
    rows = rows[list(VEHICLE_COLUMNS + EXTRA_COLUMNS)]
    split = split_by_time(rows.assign(scene=scene, frame=rows["frame_id"])).to_numpy()
    block_of_frame = pd.Series(split, index=rows["frame_id"]).groupby(level=0).first()
    counts = {}
    for name in ("train", "val"):
        cases = []
        frames = block_of_frame.index[block_of_frame.to_numpy() == name].to_numpy()
        for start in _case_starts(frames):
            case = rows[(rows["frame_id"] >= start) & (rows["frame_id"] < start + CASE_FRAMES)].copy()
            case["frame_id"] -= start - 1
            case["timestamp_ms"] = case["frame_id"] * round(FRAME_DT_S * 1000)
            case.insert(0, "case_id", len(cases) + 1)
            cases.append(case)
        counts[f"{name}_cases"] = len(cases)
        if cases:
            (folder / name).mkdir(parents=True, exist_ok=True)
            _write_csv(pd.concat(cases, ignore_index=True), folder / name / f"{scene}_{name}.csv")
    return counts


def _case_starts(frames: np.ndarray) -> list[int]:
    """First frames of back-to-back CASE_FRAMES windows inside runs of consecutive frames."""
    starts = []
    if len(frames) == 0:
        return starts
    breaks = np.flatnonzero(np.diff(frames) != 1)
    for lo, hi in zip(np.r_[0, breaks + 1], np.r_[breaks, len(frames) - 1]):
        starts += range(int(frames[lo]), int(frames[hi]) - CASE_FRAMES + 2, CASE_FRAMES)
    return starts
