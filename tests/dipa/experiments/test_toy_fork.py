"""The paper's Fig. 3 claim on a toy fork (70 % left, 30 % right)."""

from dipa.experiments.toy_fork import run_fork


def test_dipa_puts_modes_on_both_branches_with_matching_weight(tmp_path):
    outcome = run_fork("dipa", tmp_path)
    assert outcome.left_ade_m < 1.0 and outcome.right_ade_m < 1.0
    assert abs(outcome.left_mass - 0.7) < 0.15
