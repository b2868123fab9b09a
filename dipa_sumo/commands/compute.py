"""`--threads N` and `--device`, shared by every command that trains or predicts with torch.

Threads: a second busy process on the same cores makes one torch thread per core slower,
not faster, and a container often exposes fewer cores than the machine has; so the
default is the number of cores this process may run on, and `--threads` or
$DIPA_SUMO_THREADS set it. Device: cpu (default), cuda or auto; nothing needs a GPU.

torch is imported only once a command applies these, so that `--help` and a user's mistake
answer without its start-up (benchmarks/bench_cli.py)."""

from __future__ import annotations

import argparse
import os
from typing import TYPE_CHECKING

from dipa.errors import UserInputError

if TYPE_CHECKING:
    import torch

ENV = "DIPA_SUMO_THREADS"
DEVICE_CHOICES = ("cpu", "cuda", "auto")


def add_compute_options(p: argparse.ArgumentParser, device: bool = True) -> None:
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help=f"torch CPU threads (default: ${ENV}, else the cores this process may use); "
                        "a training run records it in its config")
    if device:
        p.add_argument("--device", default="cpu", metavar="|".join(DEVICE_CHOICES),
                       help="where the network runs: cpu, cuda (or cuda:N), or auto (a GPU when torch sees one)")


def apply_threads(args: argparse.Namespace) -> int:
    """Set torch's intra-op thread count from --threads, $DIPA_SUMO_THREADS or the usable
    cores; returns it."""
    import torch

    value = args.threads if args.threads is not None else os.environ.get(ENV)
    if value is None:
        n = min(torch.get_num_threads(), usable_cores())
    else:
        try:
            n = int(value)
        except ValueError:
            n = 0
        if n < 1:
            raise UserInputError(f"--threads / ${ENV} {value!r}: expected a whole number of at least 1")
    torch.set_num_threads(n)
    return n


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity where the platform tells it)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS and Windows have no affinity call
        return max(1, os.cpu_count() or 1)


def apply_device(args: argparse.Namespace) -> torch.device:
    from dipa.devices import resolve_device

    return resolve_device(args.device)
