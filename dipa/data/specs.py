"""Data specs `SCHEME:PATH[?split=train|val|test]`: which loader reads a source, which split."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pandas as pd

from dipa.data.interaction import load_interaction
from dipa.data.splits import SPLITS, split_by_hash, split_by_id_order
from dipa.errors import UserInputError


@dataclass(frozen=True)
class Scheme:
    """How to read one kind of source and how its tracks are assigned to splits."""

    load: Callable[[Path], pd.DataFrame]
    split: Callable[[pd.DataFrame], pd.Series]
    history_frames: int
    future_frames: int


def _load_ngsim(path: Path) -> pd.DataFrame:
    from dipa.data.ngsim import load_ngsim  # imported lazily: only NGSIM users need it

    return load_ngsim(path)


# SUMO exports use the INTERACTION v1.1 layout, so `sumo:` reuses that loader.
SCHEMES: dict[str, Scheme] = {
    "interaction": Scheme(load_interaction, split_by_hash, 10, 30),
    "sumo": Scheme(load_interaction, split_by_hash, 10, 30),
    "ngsim": Scheme(_load_ngsim, split_by_id_order, 30, 50),
}


@dataclass(frozen=True)
class DataSpec:
    """A parsed data spec; `split` None means every track."""

    scheme: str
    path: Path
    split: str | None = None

    @property
    def source(self) -> Scheme:
        return SCHEMES[self.scheme]

    def __str__(self) -> str:
        return f"{self.scheme}:{self.path}" + (f"?split={self.split}" if self.split else "")


def parse_spec(text: str) -> DataSpec:
    """Parse 'interaction:../data?split=val' into a DataSpec, or raise one clear UserInputError."""
    scheme, sep, rest = text.partition(":")
    if not sep or not rest:
        raise UserInputError(f"data spec {text!r}: expected SCHEME:PATH, e.g. interaction:data/")
    if scheme not in SCHEMES:
        raise UserInputError(f"data spec {text!r}: unknown scheme {scheme!r}; known: {', '.join(SCHEMES)}")
    path, _, query = rest.partition("?")
    split = None
    if query:
        key, _, value = query.partition("=")
        if key != "split" or value not in SPLITS:
            raise UserInputError(f"data spec {text!r}: query must be split=train|val|test")
        split = value
    return DataSpec(scheme, Path(path), split)


def load_spec(spec: DataSpec) -> tuple[pd.DataFrame, pd.Series | None]:
    """The spec's whole track table, and per row whether the track is in the spec's split.

    Tracks outside the split stay as neighbours (context) but are never targets and their
    futures are never trained on or scored.
    """
    tracks = spec.source.load(spec.path)
    if spec.split is None:
        return tracks, None
    return tracks, spec.source.split(tracks) == spec.split
