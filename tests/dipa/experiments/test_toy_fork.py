"""The paper's Fig. 3 claim on a toy fork (70 % left, 30 % right): DiPA puts a mode on each
branch and about the data's share of W_o on the left one.

The branches end about 22 m apart, so a mode within 0.5 m of each (on average over the
path) is a clear cover, while averaging the branches would leave every mode metres from
both. Measured: 0.17-0.24 m and a W_o mass within 0.1 of the data's share on seeds 0 and 1
(docs/training.md); the margins leave room for other CPUs and thread counts.
"""

import pytest

from dipa.experiments.toy_fork import run_fork

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("seed", [0, 1], ids=["seed-0", "seed-1"])
def test_dipa_puts_modes_on_both_branches_with_matching_weight(tmp_path, seed):
    outcome = run_fork("dipa", tmp_path, seed=seed)
    assert outcome.left_ade_m < 0.5 and outcome.right_ade_m < 0.5
    assert abs(outcome.left_mass - outcome.data_left_share) < 0.15
