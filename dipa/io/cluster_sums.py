"""The cluster-sums parquet: each predictor's metric sums per bootstrap cluster, from which
`study` and `report` pool runs and recompute intervals (docs/formats.md)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from dipa.errors import UserInputError
from dipa.eval.summary import ClusterSums
from dipa.io.atomic import atomic_output

CLUSTER_SUMS_FILE = "cluster_sums.parquet"     # in a simulate run's folder


def cluster_sums_path(metrics_json: Path) -> Path:
    """Where evaluate writes the cluster sums beside its metrics JSON: OUT.clusters.parquet."""
    return metrics_json.with_name(metrics_json.stem + ".clusters.parquet")


def write_cluster_sums(path: Path, sums: dict[str, ClusterSums], k: dict[str, int]) -> None:
    """One row per predictor and cluster (`predictor`, `K`, then ClusterSums.to_frame's
    columns), through a temporary name."""
    table = pd.concat([s.to_frame().assign(predictor=label, K=k[label]) for label, s in sums.items()],
                      ignore_index=True)
    with atomic_output(path) as tmp:
        table.to_parquet(tmp, index=False)


def read_cluster_sums(path: Path, prefix: str = "") -> dict[str, tuple[ClusterSums, int]]:
    """{predictor: (its ClusterSums, K)}, in file order; `prefix` goes before every
    cluster name (a study names each run's clusters by scenario and seed)."""
    try:
        table = pd.read_parquet(path)
    except FileNotFoundError:
        raise UserInputError(f"{path}: not found (written by evaluate --out or simulate since intervals "
                             "were added; rerun it)") from None
    except Exception as exc:
        raise UserInputError(f"{path}: not a cluster-sums parquet ({type(exc).__name__})") from None
    out = {}
    try:
        for label in dict.fromkeys(table["predictor"]):
            rows = table[table["predictor"] == label]
            sums = ClusterSums.from_frame(rows.assign(cluster=prefix + rows["cluster"].astype(str)))
            out[str(label)] = (sums, int(rows["K"].iloc[0]))
    except KeyError as exc:
        raise UserInputError(f"{path}: lacks the column {exc.args[0]!r} of a cluster-sums parquet (written by "
                             "evaluate --out or simulate); rerun it") from None
    return out
