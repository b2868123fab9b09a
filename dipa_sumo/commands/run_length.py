"""`--minutes` and `--warmup` of the commands that simulate: one check, one message, and
a refusal of very long runs unless --force says they are meant."""

from __future__ import annotations

import argparse
import math

from dipa.errors import UserInputError

# A day of simulated time: longer runs are almost always a typo (1e9 for 1e3).
LARGE_RUN_MIN = 24 * 60.0


def add_force_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true",
                   help=f"start even when --minutes is more than {LARGE_RUN_MIN / 60:.0f} simulated hours")


def check_run_length(args: argparse.Namespace, refuse_long: bool = True) -> None:
    """--minutes positive and finite (and, with `refuse_long`, at most LARGE_RUN_MIN without
    --force), --warmup finite and not negative; one clear error otherwise."""
    if not (math.isfinite(args.minutes) and args.minutes > 0):
        raise UserInputError(f"--minutes {args.minutes:g}: must be a positive number")
    warmup = getattr(args, "warmup", 0.0)
    if not (math.isfinite(warmup) and warmup >= 0):
        raise UserInputError(f"--warmup {warmup:g}: must be a number of seconds, 0 or more")
    if refuse_long and args.minutes > LARGE_RUN_MIN and not getattr(args, "force", False):
        raise UserInputError(f"--minutes {args.minutes:g} is {args.minutes / 60:.3g} simulated hours, more than "
                             f"{LARGE_RUN_MIN / 60:.0f}; pass --force to start it anyway")
