"""predictions.parquet's nested list columns as dense numpy arrays, one predictor at a time."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq


@dataclass
class PredictionArrays:
    """N predictions of one predictor, world frame: frame [N], track_id [N], agent_type [N],
    weights / weights_s / weights_n [N, K], means and scales [N, K, Tf, 2] (m), rho [N, K, Tf]."""

    frame: np.ndarray
    track_id: np.ndarray
    agent_type: np.ndarray
    weights: np.ndarray
    weights_s: np.ndarray
    weights_n: np.ndarray
    means: np.ndarray
    scales: np.ndarray
    rho: np.ndarray


def predictor_names(path: Path) -> list[str]:
    table = pq.read_table(path, columns=["predictor"])
    return sorted(set(table.column("predictor").to_pylist()))


def load_predictions(path: Path, predictor: str) -> PredictionArrays:
    table = pq.read_table(path)
    table = table.filter(pc.equal(table.column("predictor"), predictor))

    def dense(name: str) -> np.ndarray:
        arr = table.column(name).combine_chunks()
        shape = [len(arr)]
        while pa.types.is_list(arr.type) or pa.types.is_fixed_size_list(arr.type):
            width = arr.type.list_size if pa.types.is_fixed_size_list(arr.type) else (
                len(arr.flatten()) // max(len(arr), 1))
            shape.append(width)
            arr = arr.flatten()
        return arr.to_numpy(zero_copy_only=False).astype(np.float64).reshape(shape)

    return PredictionArrays(
        frame=table.column("frame").to_numpy(), track_id=np.asarray(table.column("track_id").to_pylist(), object),
        agent_type=np.asarray(table.column("agent_type").to_pylist(), object),
        weights=dense("weights"), weights_s=dense("weights_s"), weights_n=dense("weights_n"),
        means=dense("means"), scales=dense("scales"), rho=dense("rho"))
