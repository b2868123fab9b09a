"""On-disk cache of windowed instances, keyed by the source files' content and the windowing.

Written atomically (temporary file, then rename); a stale entry is never found (its key
differs) and a corrupt one is rebuilt, never trusted.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import zipfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from dipa.data.instance_store import InstanceStore, StoreWriter
from dipa.data.instances import ROW_FIELDS, InstanceSet, WindowConfig
from dipa.data.lane_context import LanePieces
from dipa.io.atomic import atomic_output
from dipa.io.provenance import file_sha256

# Bump when the featuriser's output changes, so old entries are not reused.
FEATURISER_VERSION = 7
_TEXT_FIELDS = ("scene", "track_ids", "agent_types")
# the lane piece table, kept beside the per-instance arrays
_PIECE_ARRAYS = ("lane_points", "lane_widths_m")


def cache_dir() -> Path:
    """$DIPA_SUMO_CACHE/instances, else ~/.cache/dipa-sumo/instances."""
    return Path(os.environ.get("DIPA_SUMO_CACHE", Path.home() / ".cache" / "dipa-sumo")) / "instances"


def cache_key(files: list[Path], scheme: str, split: str | None, cfg: WindowConfig) -> str:
    """sha256 over every file's bytes (track files and the maps their lanes come from), the
    scheme, split and windowing, and the two folders above each file: scene names (and
    splits drawn from them) come from those, so the same bytes elsewhere are other scenes.
    Moving the data higher up keeps the cache."""
    h = hashlib.sha256()
    for f in sorted(files):
        h.update("/".join((*Path(f).resolve().parent.parts[-2:], f.name)).encode())
        h.update(file_sha256(f).encode())
    h.update(json.dumps({"scheme": scheme, "split": split, "window": asdict(cfg),
                         "version": FEATURISER_VERSION}, sort_keys=True).encode())
    return h.hexdigest()[:24]


def load_cached(key: str) -> InstanceSet | None:
    """The cached instances, or None when absent, unreadable, or not the entry for `key`
    (edited, truncated, or copied from another key): such an entry is removed, never used."""
    path = cache_dir() / f"{key}.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in ROW_FIELDS + _PIECE_ARRAYS}
            stored_key, stored_digest = str(data["_key"]), str(data["_digest"])
        intact = stored_key == key and stored_digest == _digest(arrays)
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, EOFError):
        intact = False
    if not intact:
        path.unlink(missing_ok=True)
        return None
    for name in _TEXT_FIELDS:
        arrays[name] = arrays[name].astype(object)
    pieces = LanePieces(arrays.pop("lane_points"), arrays.pop("lane_widths_m"))
    return InstanceSet(**arrays, lane_pieces=pieces)


def _digest(arrays: dict[str, np.ndarray]) -> str:
    """sha256 over every array's name, dtype, shape and bytes, in field order."""
    h = hashlib.sha256()
    for name in ROW_FIELDS + _PIECE_ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def store(key: str, instances: InstanceSet) -> None:
    """Keep the instances under `key`; where the cache cannot be written (read-only, full),
    say so once and go on without it."""
    global _unwritable_said
    folder = cache_dir()
    arrays = {**instances.rows(), "lane_points": instances.lane_pieces.points,
              "lane_widths_m": instances.lane_pieces.widths_m}
    for name in _TEXT_FIELDS:
        arrays[name] = arrays[name].astype(str)      # fixed-width text: no pickle needed to read back
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_output(folder / f"{key}.npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays, _key=np.array(key), _digest=np.array(_digest(arrays)))
    except OSError as exc:
        if not _unwritable_said:
            _unwritable_said = True
            print(f"note: instance cache {folder} is not writable ({exc.strerror}); going on without it "
                  "(set DIPA_SUMO_CACHE to a writable folder to keep instances between runs)", file=sys.stderr)


_unwritable_said = False


def open_store(folder: Path, key: str) -> InstanceStore | None:
    """The cached store at `folder` if it is the entry for `key` and its files have the
    sizes its manifest promises; a damaged one is removed, never used."""
    if not (folder / "manifest.json").is_file():
        return None
    try:
        manifest = json.loads((folder / "manifest.json").read_text())
        intact = manifest.get("key") == key and all(
            (folder / f"{name}.bin").stat().st_size == expected for name, expected in manifest["bytes"].items())
        store = InstanceStore(folder) if intact else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        store = None
    if store is None:
        shutil.rmtree(folder, ignore_errors=True)
    return store


def seal_store(writer: StoreWriter, key: str) -> None:
    """Close a store being written into the cache, recording its key and file sizes."""
    writer.close(extra={"key": key})
