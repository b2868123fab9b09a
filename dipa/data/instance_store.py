"""Instances at full-dataset scale: stored ragged (each instance's real agents only, no
padding to the widest) in flat files, read row range by row range.

An InstanceSet pads every instance to the widest one's agents and lives in memory; a
million instances of a busy junction would need tens of GB. A store keeps agent rows
back to back (`offsets` [N + 1] says where each instance's rows start) and strings as
integer codes, so that a training set of millions of instances occupies disk, not memory:
`subset` reads only the rows a batch needs and pads them to that batch's widest instance.

Rows are read with positioned reads (os.preadv) into the batch's own arrays, not through
memory maps: pages a mapping has touched count in the process' resident memory until it
is unmapped, and random batches touch the whole file within an epoch, so a mapped store
of 4 GB read as 4 GB resident. Read this way, the file's pages stay in the kernel's page
cache, which the system reclaims as it needs, and the process holds only its batches.

Layout of a store folder: `manifest.json` (counts, dtypes, shapes, the vocabularies), one
raw `<field>.bin` per array, and the lane piece table (`lane_points.npy`,
`lane_widths_m.npy`). Written part by part through `StoreWriter` into a staging folder,
renamed into place whole; a folder that exists by then is kept as it is.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from dipa.data.instances import InstanceSet
from dipa.data.lane_context import LanePieces
from dipa.io.atomic import publish_folder, staging_path

FORMAT = "dipa-instance-store-v1"
# per agent row [M, ...] and per instance [N, ...]; strings are stored as int32 codes
AGENT_FIELDS = ("history", "history_mask", "attributes", "future", "future_mask", "lanes", "track_ids",
                "agent_types", "ego")
INSTANCE_FIELDS = ("target_end", "origin", "yaw", "frame", "scene", "has_lanes")
_CODED = ("track_ids", "agent_types", "scene")
_ADVISE = hasattr(os, "posix_fadvise")     # not on macOS


class StoreWriter:
    """Appends instance sets to a new store at `folder`; `close()` puts it in place."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self._staging = staging_path(self.folder)
        shutil.rmtree(self._staging, ignore_errors=True)
        self._staging.mkdir(parents=True)
        # held open until close() or abort(): the writer appends to them part by part
        self._files = {name: open(self._staging / f"{name}.bin", "wb")  # noqa: SIM115
                       for name in AGENT_FIELDS + INSTANCE_FIELDS}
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
                                                                                                part.agent_types),
                 "ego": part.ego}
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
        publish_folder(self._staging, self.folder)   # a store another process built meanwhile is kept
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


def write_store(folder: Path, parts: Iterable[InstanceSet]) -> InstanceStore:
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
    """A store opened for reading: per-instance fields in memory, agent rows read from
    their files as batches ask for them. Offers what training reads of an InstanceSet:
    len, width, has_lanes and `subset`, which builds a padded InstanceSet of the instances
    asked for."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        manifest = json.loads((self.folder / "manifest.json").read_text())
        if manifest.get("format") != FORMAT:
            raise ValueError(f"{self.folder}: not a {FORMAT} folder")
        self._n, self.width = manifest["instances"], manifest["width"]
        self.offsets = np.load(self.folder / "offsets.npy")
        self._specs = {name: (np.dtype(spec["dtype"]), tuple(spec["tail"]))
                       for name, spec in manifest["fields"].items()}
        # a few dozen bytes per instance: a million instances hold tens of MB
        self._instance = {name: np.fromfile(self.folder / f"{name}.bin", dtype=self._specs[name][0]).reshape(
            self._n, *self._specs[name][1]) for name in INSTANCE_FIELDS if name in self._specs}
        self._files = {name: os.open(self.folder / f"{name}.bin", os.O_RDONLY) for name in AGENT_FIELDS
                       if name in self._specs}
        self._vocab = {name: np.array(v, dtype=object) for name, v in manifest["vocabularies"].items()}
        self.lane_pieces = LanePieces(np.load(self.folder / "lane_points.npy"),
                                      np.load(self.folder / "lane_widths_m.npy"))

    def __getstate__(self) -> dict:
        # file descriptors do not travel to another process: it opens the folder again
        return {"folder": self.folder}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["folder"])

    def __del__(self) -> None:
        for fd in getattr(self, "_files", {}).values():
            os.close(fd)

    def __len__(self) -> int:
        return self._n

    @property
    def frames(self) -> tuple[int, int]:
        """(Th, Tf), as InstanceSet.frames."""
        return int(self._specs["history"][1][0]), int(self._specs["future"][1][0])

    @property
    def has_lanes(self) -> np.ndarray:
        """[N] bool, as InstanceSet.has_lanes."""
        return self._instance["has_lanes"] if self._n else np.zeros(0, bool)

    def subset(self, index: np.ndarray) -> InstanceSet:
        """The instances at `index` [B] (ints) as an InstanceSet padded to their widest."""
        index = np.asarray(index, np.int64)
        start, count = self.offsets[index], self.offsets[index + 1] - self.offsets[index]
        width = max(int(count.max(initial=1)), 1)
        inst = np.repeat(np.arange(len(index)), count)
        slot = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        out = {}
        for name in AGENT_FIELDS:
            self._announce(name, start, count)
        for name in AGENT_FIELDS:
            dtype, tail = self._specs[name]
            rows = self._read_rows(name, start, count)
            fill = -1 if name == "lanes" else 0
            padded = np.full((len(index), width, *tail), fill, dtype)
            padded[inst, slot] = rows
            out[name] = self._decoded(name, padded, inst, slot) if name in _CODED else padded
        agent_mask = np.zeros((len(index), width), bool)
        agent_mask[inst, slot] = True
        for name in INSTANCE_FIELDS:
            if name != "has_lanes":
                values = self._instance[name][index]
                out[name] = self._vocab[name][values] if name in _CODED else values
        return InstanceSet(agent_mask=agent_mask, **out, lane_pieces=self.lane_pieces)

    def _announce(self, name: str, start: np.ndarray, count: np.ndarray) -> None:
        """Tell the kernel every row range a batch will read, so that the reads of pages not
        yet cached run at once, not one after another as the reads below reach them."""
        if not _ADVISE:
            return
        row_bytes = self._row_bytes(name)
        fd = self._files[name]
        for first, n in zip((start * row_bytes).tolist(), (count * row_bytes).tolist()):
            os.posix_fadvise(fd, first, n, os.POSIX_FADV_WILLNEED)

    def _row_bytes(self, name: str) -> int:
        dtype, tail = self._specs[name]
        return dtype.itemsize * int(np.prod(tail, dtype=np.int64))

    def _read_rows(self, name: str, start: np.ndarray, count: np.ndarray) -> np.ndarray:
        """[sum(count), ...] the rows start[i] .. start[i] + count[i] - 1 of each i, one
        positioned read per instance into one array."""
        dtype, tail = self._specs[name]
        row_bytes = self._row_bytes(name)
        rows = np.empty((int(count.sum()), *tail), dtype)
        view = memoryview(rows.reshape(-1).view(np.uint8))
        fd, at = self._files[name], 0
        for first, n in zip((start * row_bytes).tolist(), (count * row_bytes).tolist()):
            if n and os.preadv(fd, [view[at:at + n]], first) != n:
                raise OSError(f"{self.folder / name}.bin: shorter than its manifest says; "
                              "delete the store to rebuild it")
            at += n
        return rows

    def _decoded(self, name: str, codes: np.ndarray, inst: np.ndarray, slot: np.ndarray) -> np.ndarray:
        text = np.full(codes.shape, "", dtype=object)
        text[inst, slot] = self._vocab[name][codes[inst, slot]]
        return text
