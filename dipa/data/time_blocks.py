"""The time split's blocks and its cross-validation folds, without numpy or pandas (a
command's parser names the folds; dipa.data.splits assigns table rows to them)."""

from __future__ import annotations

# The time rule cuts each scene into 10 equal blocks, in this order (7 train, 1 val, 2 test
# spread over the recording, so that no split holds only its start or its end).
TIME_BLOCKS: tuple[str, ...] = ("train", "train", "test", "train", "train", "val", "train", "train", "test", "train")
# Cross-validation over the same ten blocks: fold k tests blocks k and k + 5 and validates on
# block k + 3, so over the FOLDS folds every block is tested exactly once, each fold's two
# test blocks lie half a recording apart, and its validation block lies between them.
FOLDS = 5


def fold_blocks(fold: int) -> tuple[str, ...]:
    """The split of each of the ten time blocks in cross-validation fold `fold` (0..FOLDS-1)."""
    if not 0 <= fold < FOLDS:
        raise ValueError(f"fold {fold}: expected 0..{FOLDS - 1}")
    n = len(TIME_BLOCKS)
    return tuple("test" if b % FOLDS == fold else "val" if b == (fold + 3) % n else "train" for b in range(n))
