"""predictions.parquet: world-frame mixtures, one row per prediction, with self-describing
metadata. Written by the co-simulation, read by `report` and by users through
`read_predictions` and `read_prediction_metadata`.

Columns (one row per predictor per target per prediction time):

| column | type | meaning |
|---|---|---|
| predictor | str | short label (`dipa`, `cv`, `dipa:best`); the full spec is in the metadata |
| scene | str | the recording (track table scene) the prediction was made in |
| frame | int64 | last observed frame, in the exported tracks' frame_id (0.1 s frames from 1) |
| time_s | float64 | last observed time, SUMO's clock (s) |
| track_id | str | the exported track id (`7`, `P3`), as in the tracks csv |
| sumo_id | str | SUMO's vehicle or person id |
| agent_type | str | car, truck, bus, motorcycle, bicycle or pedestrian |
| weights, weights_s, weights_n | list<float32> [K] | W_o (the blend), W_s, W_n |
| means | list<[Tf][2] float64> [K] | per mode and future step: mean (m, world; float64, as map
  coordinates in UTM metres need) |
| scales | list<[Tf][2] float32> [K] | per mode and future step: std (m) |
| rho | list<[Tf] float32> [K] | per mode and step: x-y correlation |

The schema's key-value metadata holds one JSON document under METADATA_KEY: units, frame
convention, time step, history and future lengths, scenario, seed, package version and
each predictor's spec and file sha256.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from dipa.data.tracks import FRAME_DT_S
from dipa.errors import UserInputError
from dipa.io.atomic import publish, temporary_path

if TYPE_CHECKING:       # the readers of predictions files need neither
    from dipa.data.instances import InstanceSet
    from dipa.data.specs import DataSpec

METADATA_KEY = b"dipa_sumo"
# evaluate writes metrics.json and, beside it, metrics.predictions.parquet
PREDICTIONS_SUFFIX = ".predictions.parquet"
SCHEMA_VERSION = 1
UNITS = {"means": "m", "scales": "m", "time_s": "s", "frame": "0.1 s frames from 1", "rho": "1",
         "weights": "1"}


@dataclass
class PredictionArrays:
    """N predictions of one predictor, world frame: the rows of a predictions file, as a
    run holds them before writing (means float64, the rest float32) and as read_predictions
    reads them back (float64 throughout).

    scene [N], frame [N], track_id [N], agent_type [N], weights / weights_s / weights_n
    [N, K], means and scales [N, K, Tf, 2] (m), rho [N, K, Tf]; `predictor` the label of
    the predictor that made them, `sumo_id` [N] SUMO's ids ('' offline; None: not known),
    `time_s` [N] the simulation's clock at `frame` (None: frame x 0.1 s, as offline)."""

    scene: np.ndarray
    frame: np.ndarray
    track_id: np.ndarray
    agent_type: np.ndarray
    weights: np.ndarray
    weights_s: np.ndarray
    weights_n: np.ndarray
    means: np.ndarray
    scales: np.ndarray
    rho: np.ndarray
    predictor: str = ""
    sumo_id: np.ndarray | None = None
    time_s: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.frame)

    def subset(self, index: np.ndarray) -> PredictionArrays:
        """The predictions at `index` (int array or bool mask over N)."""
        return PredictionArrays(**{f.name: (value if value is None or isinstance(value, str) else value[index])
                                   for f in fields(self) for value in [getattr(self, f.name)]})

    @staticmethod
    def by_predictor(blocks: list[PredictionArrays]) -> list[PredictionArrays]:
        """The blocks joined into one per predictor (in order of first appearance), so that
        predictions made at one time are together however the blocks were cut (batches,
        workers). Blocks of one predictor share their K."""
        joined = []
        for name in dict.fromkeys(b.predictor for b in blocks):
            parts = [b for b in blocks if b.predictor == name]
            if len(parts) == 1:
                joined.append(parts[0])
                continue
            joined.append(PredictionArrays(**{
                f.name: name if f.name == "predictor" else None if getattr(parts[0], f.name) is None
                else np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(PredictionArrays)}))
        return joined


def _modes(a: np.ndarray, dtype: type = np.float32) -> pa.Array:
    """[N, K, ...] -> list<fixed_size_list...> with K entries per row."""
    inner = pa.array(a.reshape(-1).astype(dtype))
    for size in reversed(a.shape[2:]):
        inner = pa.FixedSizeListArray.from_arrays(inner, size)
    offsets = pa.array(np.arange(a.shape[0] + 1, dtype=np.int32) * a.shape[1])
    return pa.ListArray.from_arrays(offsets, inner)


def world_block(predictor: str, instances_index: np.ndarray, instances, batch, pred) -> PredictionArrays:
    """One batch's target predictions as a block of predictions_table: the world frame,
    keyed by the instances' scene, frame and target id. `instances` is an InstanceSet,
    `batch` its AgentBatch at `instances_index`, `pred` the batch's GMMPrediction."""
    return prediction_block(predictor, instances.scene[instances_index], instances.frame[instances_index],
                            instances.track_ids[instances_index, 0], instances.agent_types[instances_index, 0],
                            pred.target().to_world(batch.origin, batch.yaw))


def prediction_block(predictor: str, scene: np.ndarray, frame: np.ndarray, track_id: np.ndarray,
                     agent_type: np.ndarray, world) -> PredictionArrays:
    """A block of predictions_table from N targets' keys ([N] each) and their world-frame
    GMMPrediction [N, 1, ...]."""
    return PredictionArrays(scene=scene, frame=frame, track_id=track_id, agent_type=agent_type,
                            means=world.means[:, 0].double().numpy(), predictor=predictor,
                            sumo_id=np.full(len(frame), ""), time_s=np.asarray(frame) * FRAME_DT_S,
                            **{k: getattr(world, k)[:, 0].float().numpy() for k in
                               ("weights", "weights_s", "weights_n", "scales", "rho")})


def predictions_table(blocks: list[PredictionArrays], metadata: dict) -> pa.Table:
    """Blocks of predictions -> one Arrow table carrying `metadata` (JSON-able) under
    METADATA_KEY."""
    meta = {METADATA_KEY: json.dumps({"schema_version": SCHEMA_VERSION, "units": UNITS, **metadata},
                                     sort_keys=True).encode()}
    if not blocks:
        return pa.table({"predictor": pa.array([], pa.string())}).replace_schema_metadata(meta)
    tables = [pa.table({
        "predictor": [b.predictor] * len(b), "scene": np.asarray(b.scene).astype(str),
        "frame": np.asarray(b.frame, np.int64),
        "time_s": np.asarray(b.time_s if b.time_s is not None else np.asarray(b.frame) * FRAME_DT_S, np.float64),
        "track_id": np.asarray(b.track_id).astype(str),
        "sumo_id": np.asarray(b.sumo_id if b.sumo_id is not None else np.full(len(b), "")).astype(str),
        "agent_type": np.asarray(b.agent_type).astype(str), "means": _modes(b.means, np.float64),
        **{k: _modes(getattr(b, k)) for k in ("weights", "weights_s", "weights_n", "scales", "rho")},
    }) for b in blocks]
    return pa.concat_tables(tables).replace_schema_metadata(meta)


class PredictionWriter:
    """A predictions.parquet written a few blocks at a time, through a temporary name that
    close() renames into place: memory holds only the blocks of one write."""

    def __init__(self, path: Path, metadata: dict):
        self.path = path
        self._tmp = temporary_path(path)
        self._metadata = metadata
        self._writer: pq.ParquetWriter | None = None

    def write(self, blocks: list[PredictionArrays]) -> None:
        if not blocks:
            return
        table = predictions_table(blocks, self._metadata)
        if self._writer is None:
            self._writer = pq.ParquetWriter(self._tmp, table.schema)
        self._writer.write_table(table)

    def close(self) -> None:
        if self._writer is None:
            pq.write_table(predictions_table([], self._metadata), self._tmp)
        else:
            self._writer.close()
        publish(self._tmp, self.path)

    def abort(self) -> None:
        """Drop the unfinished file (a run that failed: a full disk, a file-size limit)."""
        if self._writer is not None:
            with contextlib.suppress(OSError, pa.ArrowException):
                self._writer.close()
        self._tmp.unlink(missing_ok=True)


def read_prediction_metadata(path: Path) -> dict:
    """The metadata document of a predictions.parquet ({} for files written before it existed)."""
    try:
        raw = (pq.read_schema(path).metadata or {}).get(METADATA_KEY)
    except (OSError, pa.ArrowException) as exc:
        raise UserInputError(f"{path}: not a readable parquet file ({str(exc).splitlines()[0]})") from None
    try:
        meta = json.loads(raw) if raw else {}
    except ValueError:
        meta = None
    if not isinstance(meta, dict):
        raise UserInputError(f"{path}: its dipa_sumo metadata is not a JSON object; rerun the command that wrote it")
    return meta


REQUIRED_COLUMNS = ("predictor", "scene", "frame", "track_id", "agent_type", "weights", "weights_s", "weights_n",
                    "means", "scales", "rho")


def _text(t: pa.DataType) -> bool:
    return pa.types.is_string(t) or pa.types.is_large_string(t)


_COLUMN_KINDS = {"predictor": _text, "scene": _text, "track_id": _text, "sumo_id": _text, "agent_type": _text,
                 "frame": pa.types.is_integer, "time_s": pa.types.is_floating,
                 **dict.fromkeys(("weights", "weights_s", "weights_n", "means", "scales", "rho"), pa.types.is_list)}


def _read_table(path: Path, columns: list[str] | None = None, predictor: str | None = None) -> pa.Table:
    """The file's table (or `columns` of it; only `predictor`'s rows where given), or one
    UserInputError for a file that is missing, truncated, empty, not parquet, or lacks the
    columns of a predictions file."""
    try:
        schema = pq.read_schema(path)
        missing = [c for c in (columns or REQUIRED_COLUMNS) if c not in schema.names and c != "scene"]
        if missing and schema.names != ["predictor"]:      # an empty run's file holds the predictor column alone
            raise UserInputError(f"{path}: lacks column(s) {', '.join(missing)}; not a predictions file "
                                 "written by dipa-sumo")
        for name in schema.names:
            kind = _COLUMN_KINDS.get(name)
            if kind is not None and not kind(schema.field(name).type):
                raise UserInputError(f"{path}: column {name!r} holds {schema.field(name).type}, not what "
                                     "dipa-sumo writes there; not a predictions file written by dipa-sumo")
        table = pq.read_table(path, columns=[c for c in (columns or schema.names) if c in schema.names],
                              filters=None if predictor is None else [("predictor", "=", predictor)])
        return table
    except (OSError, pa.ArrowException) as exc:
        raise UserInputError(f"{path}: not a readable predictions parquet file ({str(exc).splitlines()[0]}); "
                             "it may be truncated: rerun the command that wrote it") from None


def predictor_names(path: Path) -> list[str]:
    table = _read_table(path, ["predictor"])
    return sorted(set(table.column("predictor").to_pylist()))


def read_predictions(path: Path, predictor: str) -> PredictionArrays:
    """One predictor's rows of a predictions.parquet as dense float64 arrays: only that
    predictor's rows are read."""
    table = _read_table(path, predictor=predictor)

    def dense(name: str) -> np.ndarray:
        arr = table.column(name).combine_chunks()
        shape = [len(arr)]
        while pa.types.is_list(arr.type) or pa.types.is_fixed_size_list(arr.type):
            width = arr.type.list_size if pa.types.is_fixed_size_list(arr.type) else (
                len(arr.flatten()) // max(len(arr), 1))
            shape.append(width)
            arr = arr.flatten()
        return arr.to_numpy(zero_copy_only=False).astype(np.float64).reshape(shape)

    try:
        arrays = PredictionArrays(
            # files written before the scene column existed hold one run's scene
            scene=np.asarray(table.column("scene").to_pylist() if "scene" in table.column_names
                             else [""] * table.num_rows, object),
            frame=table.column("frame").to_numpy(), track_id=np.asarray(table.column("track_id").to_pylist(), object),
            agent_type=np.asarray(table.column("agent_type").to_pylist(), object),
            weights=dense("weights"), weights_s=dense("weights_s"), weights_n=dense("weights_n"),
            means=dense("means"), scales=dense("scales"), rho=dense("rho"), predictor=predictor,
            sumo_id=(np.asarray(table.column("sumo_id").to_pylist(), object) if "sumo_id" in table.column_names
                     else None),
            time_s=table.column("time_s").to_numpy() if "time_s" in table.column_names else None)
        n, k = arrays.weights.shape[:2] if arrays.weights.ndim == 2 else (len(arrays.frame), -1)
        shapes_agree = (arrays.weights.ndim == 2 and arrays.means.ndim == 4 and arrays.means.shape[-1] == 2
                        and arrays.means.shape[:2] == (n, k) and arrays.scales.shape == arrays.means.shape
                        and arrays.rho.shape == arrays.means.shape[:3]
                        and arrays.weights_s.shape == arrays.weights_n.shape == (n, k))
        if not shapes_agree and n:
            raise ValueError("the mixtures' columns disagree in modes or steps")
        return arrays
    except (ValueError, TypeError, pa.ArrowException) as exc:
        raise UserInputError(f"{path}: its columns do not hold predictions as dipa-sumo writes them "
                             f"({str(exc).splitlines()[0]})") from None


def predictions_path(metrics_file: Path) -> Path:
    """Where evaluate keeps the predictions behind a metrics file: metrics.json ->
    metrics.predictions.parquet."""
    return metrics_file.with_name(metrics_file.stem + PREDICTIONS_SUFFIX)


def write_evaluation_predictions(path: Path, blocks: list[PredictionArrays], spec: DataSpec,
                                 instances: InstanceSet) -> None:
    """An offline evaluation's predictions (`spec` the DataSpec, `instances` the InstanceSet
    they were made on), with the data spec, the window and each recording's lanelet2 map
    (where it has one) in the metadata, written through a temporary name."""
    from dataclasses import replace

    from dipa import __version__
    from dipa.data.interaction import load_interaction_file, scene_maps
    from dipa.io.atomic import atomic_output

    maps = {}
    if spec.source.load_file is load_interaction_file:
        maps = {scene: str(osm) for scene, osm in scene_maps(spec.source.files(spec.path)).items()}
    meta = {"data": str(replace(spec, path=spec.path.resolve())), "frame_dt_s": FRAME_DT_S,
            "history_frames": int(instances.history.shape[2]),
            "future_frames": int(instances.future.shape[2]), "maps": maps, "package_version": __version__,
            "coordinates": "world: the recording's metres"}
    with atomic_output(path) as tmp:
        pq.write_table(predictions_table(blocks, meta), tmp)
