"""Instances at full-dataset scale: stored ragged (each instance's real agents only, no
padding to the widest) in flat files, memory-mapped when read.

An InstanceSet pads every instance to the widest one's agents and lives in memory; a
million instances of a busy junction would need tens of GB. A store keeps agent rows
back to back (`offsets` [N + 1] says where each instance's rows start) and strings as
integer codes, so that a training set of millions of instances occupies disk, not memory:
`subset` reads only the rows a batch needs and pads them to that batch's widest instance.

Layout of a store folder: `manifest.json` (counts, dtypes, shapes, the vocabularies), one
raw `<field>.bin` per array, and the lane piece table (`lane_points.npy`,
`lane_widths_m.npy`). Written part by part through `StoreWriter` into a staging folder,
renamed into place whole; a folder that exists by then is kept as it is.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Iterable

import numpy as np

from dipa.data.instances import InstanceSet
from dipa.data.lane_context import LanePieces

FORMAT = "dipa-instance-store-v1"
# batches read between remappings of the files: the pages a mapping has touched count in
# the process' resident memory until it is unmapped, and an epoch touches every page
REMAP_EVERY = 256
# per agent row [M, ...] and per instance [N, ...]; strings are stored as int32 codes
AGENT_FIELDS = ("history", "history_mask", "attributes", "future", "future_mask", "lanes", "track_ids",
                "agent_types")
INSTANCE_FIELDS = ("target_end", "origin", "yaw", "frame", "scene", "has_lanes")
_CODED = ("track_ids", "agent_types", "scene")


class StoreWriter:
    """Appends instance sets to a new store at `folder`; `close()` puts it in place."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._staging = self.folder.with_name(f".{self.folder.name}.{os.getpid()}.partial")
        shutil.rmtree(self._staging, ignore_errors=True)
        self._staging.mkdir(parents=True)
        self._files = {name: open(self._staging / f"{name}.bin", "wb") for name in AGENT_FIELDS + INSTANCE_FIELDS}
        self._specs: dict[str, dict] = {}
        self._vocab: dict[str, dict[str, int]] = {name: {} for name in _CODED}
        self._counts = [np.zeros(0, np.int64)]
        self._tables: list[LanePieces] = []
        self._pieces = 0

    def add(self, part: InstanceSet) -> None:
        """Append `part`'s instances, each with its own agents only."""
        if len(part) == 0:
            return
        valid = part.agent_mask
        offset = self._pieces
        lanes = np.where(part.lanes >= 0, part.lanes + offset, -1).astype(np.int32)
        agent = {"history": part.history, "history_mask": part.history_mask, "attributes": part.attributes,
                 "future": part.future, "future_mask": part.future_mask, "lanes": lanes,
                 "track_ids": self._codes("track_ids", part.track_ids), "agent_types": self._codes("agent_types",
                                                                                                part.agent_types)}
        for name, array in agent.items():
            self._write(name, array[valid])
        instance = {"target_end": part.target_end, "origin": part.origin, "yaw": part.yaw, "frame": part.frame,
                    "scene": self._codes("scene", part.scene), "has_lanes": part.has_lanes}
        for name, array in instance.items():
            self._write(name, array)
        self._counts.append(valid.sum(1).astype(np.int64))
        self._tables.append(part.lane_pieces)
        self._pieces += len(part.lane_pieces)

    def close(self, extra: dict | None = None) -> Path:
        """Finish the files and rename the store into place (`extra`: more manifest
        entries); returns its folder."""
        for f in self._files.values():
            f.close()
        counts = np.concatenate(self._counts)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        np.save(self._staging / "offsets.npy", offsets)
        pieces, _ = LanePieces.joined(self._tables or [LanePieces.empty()])
        np.save(self._staging / "lane_points.npy", pieces.points)
        np.save(self._staging / "lane_widths_m.npy", pieces.widths_m)
        manifest = {"format": FORMAT, "instances": int(len(counts)), "agent_rows": int(offsets[-1]),
                    "width": int(counts.max(initial=1)), "fields": self._specs,
                    "vocabularies": {name: list(v) for name, v in self._vocab.items()},
                    "bytes": {name: (self._staging / f"{name}.bin").stat().st_size for name in self._files},
                    **(extra or {})}
        (self._staging / "manifest.json").write_text(json.dumps(manifest))
        if self.folder.exists():
            # another process built the same store meanwhile (a cache entry): keep the first
            shutil.rmtree(self._staging)
        else:
            self._staging.rename(self.folder)
        return self.folder

    def abort(self) -> None:
        for f in self._files.values():
            f.close()
        shutil.rmtree(self._staging, ignore_errors=True)

    def _codes(self, name: str, text: np.ndarray) -> np.ndarray:
        vocab = self._vocab[name]
        flat = text.ravel()
        uniques, inverse = np.unique(flat.astype(str), return_inverse=True)
        codes = np.array([vocab.setdefault(u, len(vocab)) for u in uniques], np.int32)
        return codes[inverse].reshape(text.shape)

    def _write(self, name: str, array: np.ndarray) -> None:
        array = np.ascontiguousarray(array)
        spec = {"dtype": array.dtype.str, "tail": list(array.shape[1:])}
        if self._specs.setdefault(name, spec) != spec:
            raise ValueError(f"instance store: {name} {spec} differs from the store's {self._specs[name]}")
        self._files[name].write(array.tobytes())


def write_store(folder: Path, parts: Iterable[InstanceSet]) -> "InstanceStore":
    """A store of every part's instances, in order, at `folder`."""
    writer = StoreWriter(folder)
    try:
        for part in parts:
            writer.add(part)
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return InstanceStore(folder)


class InstanceStore:
    """A store opened for reading: its arrays memory-mapped, so that only the rows a batch
    reads are ever in memory. Offers what training reads of an InstanceSet: len, width,
    has_lanes and `subset`, which builds a padded InstanceSet of the instances asked for."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        manifest = json.loads((self.folder / "manifest.json").read_text())
        if manifest.get("format") != FORMAT:
            raise ValueError(f"{self.folder}: not a {FORMAT} folder")
        self._n, self.width = manifest["instances"], manifest["width"]
        self.offsets = np.load(self.folder / "offsets.npy")
        self._manifest = manifest
        self._map()
        self._vocab = {name: np.array(v, dtype=object) for name, v in manifest["vocabularies"].items()}
        self.lane_pieces = LanePieces(np.load(self.folder / "lane_points.npy"), np.load(self.folder / "lane_widths_m.npy"))

    def _map(self) -> None:
        manifest = self._manifest
        self._arrays = {}
        self._reads = 0
        for name, spec in manifest["fields"].items():
            rows = manifest["agent_rows"] if name in AGENT_FIELDS else self._n
            self._arrays[name] = np.memmap(self.folder / f"{name}.bin", dtype=np.dtype(spec["dtype"]), mode="r",
                                           shape=(rows, *spec["tail"])) if rows else \
                np.zeros((0, *spec["tail"]), np.dtype(spec["dtype"]))

    def __len__(self) -> int:
        return self._n

    @property
    def frames(self) -> tuple[int, int]:
        """(Th, Tf), as InstanceSet.frames."""
        return int(self._arrays["history"].shape[1]), int(self._arrays["future"].shape[1])

    @property
    def has_lanes(self) -> np.ndarray:
        """[N] bool, as InstanceSet.has_lanes."""
        return np.asarray(self._arrays["has_lanes"]) if self._n else np.zeros(0, bool)

    def subset(self, index: np.ndarray) -> InstanceSet:
        """The instances at `index` [B] (ints) as an InstanceSet padded to their widest."""
        self._reads += 1
        if self._reads > REMAP_EVERY:
            self._map()
        index = np.asarray(index, np.int64)
        start, count = self.offsets[index], np.diff(self.offsets)[index]
        width = max(int(count.max(initial=1)), 1)
        inst = np.repeat(np.arange(len(index)), count)
        slot = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        rows = np.repeat(start, count) + slot
        out = {}
        for name in AGENT_FIELDS:
            stored = self._arrays[name]
            fill = -1 if name == "lanes" else 0
            padded = np.full((len(index), width, *stored.shape[1:]), fill, stored.dtype)
            padded[inst, slot] = stored[rows]
            out[name] = self._decoded(name, padded, inst, slot) if name in _CODED else padded
        agent_mask = np.zeros((len(index), width), bool)
        agent_mask[inst, slot] = True
        for name in INSTANCE_FIELDS:
            if name != "has_lanes":
                values = np.asarray(self._arrays[name][index])
                out[name] = self._vocab[name][values] if name in _CODED else values
        return InstanceSet(agent_mask=agent_mask, **out, lane_pieces=self.lane_pieces)

    def _decoded(self, name: str, codes: np.ndarray, inst: np.ndarray, slot: np.ndarray) -> np.ndarray:
        text = np.full(codes.shape, "", dtype=object)
        text[inst, slot] = self._vocab[name][codes[inst, slot]]
        return text
