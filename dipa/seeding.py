"""One seed for Python, numpy and torch (SUMO takes the same seed through its --seed option)."""

import random

import numpy as np
import torch


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
