"""The time split's ten blocks and its cross-validation folds."""

import pytest

from dipa.data.time_blocks import FOLDS, TIME_BLOCKS, fold_blocks


def test_every_block_is_tested_in_exactly_one_fold_and_validated_at_most_once():
    folds = [fold_blocks(k) for k in range(FOLDS)]
    assert [sum(f[b] == "test" for f in folds) for b in range(10)] == [1] * 10
    assert all(sum(f[b] == "val" for f in folds) <= 1 for b in range(10))
    assert all(f.count("test") == 2 and f.count("val") == 1 for f in folds)


@pytest.mark.parametrize("fold", [pytest.param(-1, id="below-0"), pytest.param(FOLDS, id="past-the-last")])
def test_a_fold_outside_0_to_4_is_refused(fold):
    with pytest.raises(ValueError, match=f"fold {fold}: expected 0..4"):
        fold_blocks(fold)


def test_the_fixed_split_is_seven_train_one_val_two_test_blocks():
    assert (TIME_BLOCKS.count("train"), TIME_BLOCKS.count("val"), TIME_BLOCKS.count("test")) == (7, 1, 2)
