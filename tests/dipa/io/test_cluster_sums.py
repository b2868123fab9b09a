"""The cluster-sums parquet: read back as written, and one clear error for a file that is not one."""

import pandas as pd
import pytest

from dipa.errors import UserInputError
from dipa.eval.summary import ClusterSums
from dipa.io.cluster_sums import read_cluster_sums, write_cluster_sums


def test_written_sums_read_back_with_their_clusters_prefixed(tmp_path):
    import numpy as np

    sums = ClusterSums.empty(3)
    sums.add(np.array(["min0000", "min0001", "min0001"]), {"n": np.ones(3), "min_fde": np.array([1.0, 2.0, 4.0])},
             {"known": np.ones((3, 3))})
    write_cluster_sums(tmp_path / "c.parquet", {"cv": sums}, {"cv": 1})
    (back, k), = read_cluster_sums(tmp_path / "c.parquet", "s/seed0/").values()
    assert k == 1 and back.keys == ["s/seed0/min0000", "s/seed0/min0001"]
    assert back.scalars["min_fde"].tolist() == [1.0, 6.0] and back.steps["known"][1].tolist() == [2.0, 2.0, 2.0]


def test_a_cluster_sums_file_without_its_columns_is_one_clear_error(tmp_path):
    pd.DataFrame({"predictor": ["cv"], "K": [1], "cluster": ["a"]}).to_parquet(tmp_path / "c.parquet")
    with pytest.raises(UserInputError, match="lacks the column 'n'"):
        read_cluster_sums(tmp_path / "c.parquet")
