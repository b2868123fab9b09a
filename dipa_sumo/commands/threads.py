"""`--threads N`, shared by every command that trains or predicts with torch (a second busy
process on the same cores makes torch's default of one thread per core slower, not faster)."""

from __future__ import annotations

import argparse
import os

import torch

from dipa.errors import UserInputError

ENV = "DIPA_SUMO_THREADS"


def add_threads_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help=f"torch CPU threads (default: ${ENV}, else torch's default, one per core); a "
                        "training run records it in its config")


def apply_threads(args: argparse.Namespace) -> int:
    """Set torch's intra-op thread count from --threads or $DIPA_SUMO_THREADS; returns it."""
    value = args.threads if args.threads is not None else os.environ.get(ENV)
    if value is not None:
        try:
            n = int(value)
        except ValueError:
            n = 0
        if n < 1:
            raise UserInputError(f"--threads / ${ENV} {value!r}: expected a whole number of at least 1")
        torch.set_num_threads(n)
    return torch.get_num_threads()
