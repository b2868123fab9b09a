"""One seed for Python, numpy and torch (SUMO takes the same seed through its --seed option).

numpy and torch are imported only when seeding: commands that only check a seed (generate,
calibrate) start without them."""

import operator
import random

from dipa.errors import UserInputError

# SUMO reads its --seed as a signed 32-bit number and numpy refuses negative seeds: the
# seeds every tool here takes alike.
SEED_MAX = 2**31 - 1


def check_seed(seed: int, option: str = "--seed") -> int:
    """`seed` if every seeded tool takes it, else one UserInputError naming `option`."""
    try:
        value = operator.index(seed) if not isinstance(seed, bool) else None
    except TypeError:
        value = None
    if value is None or not 0 <= value <= SEED_MAX:
        raise UserInputError(f"{option} {seed}: must be a whole number from 0 to {SEED_MAX}")
    return value


def seed_everything(seed: int) -> None:
    import numpy as np
    import torch

    check_seed(seed)
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
