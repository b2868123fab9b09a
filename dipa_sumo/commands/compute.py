"""`--threads N` and `--device`, shared by every command that trains or predicts with torch.

Threads: a second busy process on the same cores makes one torch thread per core slower,
not faster, and a container often exposes fewer cores than the machine has; so the
default is the number of cores this process may run on, and `--threads` or
$DIPA_SUMO_THREADS set it. The online loop (simulate, demo) defaults to ONLINE_THREADS
instead. Device: cpu (default), cuda or auto; nothing needs a GPU.

torch is imported only once a command applies these, so that `--help` and a user's mistake
answer without its start-up (benchmarks/bench_cli.py)."""

from __future__ import annotations

import argparse
import os
from typing import TYPE_CHECKING

from dipa.errors import UserInputError
from dipa.runtime.cpu import usable_cores

if TYPE_CHECKING:
    import torch

ENV = "DIPA_SUMO_THREADS"
DEVICE_CHOICES = ("cpu", "cuda", "auto")
# The online loop predicts one scene at a time, between simulation steps: tensors of a few
# hundred agents, too small for a second thread to pay for itself, while every parallel
# region waits for its slowest thread, and on a machine whose other core is taken (a
# second process, a busy neighbour) that thread is often off the core. bench_online's DiPA
# predictions per tick on a 2-core machine on 2026-12-21: 4.3-4.6 ms with 1 thread and
# 4.0-4.4 with 2 while it was quiet, 6.3-7.2 against 15.1-28.9 ms while it was loaded
# (CHANGELOG.md, 0.1.0's measurements).
ONLINE_THREADS = 1


def add_compute_options(p: argparse.ArgumentParser, device: bool = True,
                        threads_default: str = "the cores this process may use") -> None:
    """--threads (its help naming `threads_default`, what applies without the flag or
    $DIPA_SUMO_THREADS) and, with `device`, --device."""
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help=f"torch CPU threads (default: ${ENV}, else {threads_default}); "
                        "a training run records it in its config")
    if device:
        p.add_argument("--device", default="cpu", metavar="|".join(DEVICE_CHOICES),
                       help="where the network runs: cpu, cuda (or cuda:N), or auto (a GPU when torch sees one)")


def max_threads() -> int:
    """The most torch threads a command accepts: a few per usable core (oversubscription
    only slows torch down; libgomp crashes with tens of thousands)."""
    return max(8, 4 * usable_cores())


def check_workers(workers: int, backend: str = "process") -> None:
    """--workers: at least 1, and for local processes at most max_threads() (each is a
    process of its own, with its memory)."""
    if workers < 1:
        raise UserInputError(f"--workers {workers}: must be at least 1")
    if backend != "ray" and workers > max_threads():
        raise UserInputError(f"--workers {workers}: this process may run on {usable_cores()} cores; more than "
                             f"{max_threads()} local worker processes only share them and multiply the memory")


def apply_threads(args: argparse.Namespace, default: int | None = None) -> int:
    """Set torch's intra-op thread count from --threads, $DIPA_SUMO_THREADS, else `default`,
    else the usable cores; returns it. A command without --threads reads the other two."""
    import torch

    value = getattr(args, "threads", None)
    value = value if value is not None else os.environ.get(ENV)
    if value is None:
        n = default if default is not None else min(torch.get_num_threads(), usable_cores())
    else:
        try:
            n = int(value)
        except ValueError:
            n = 0
        if n < 1:
            raise UserInputError(f"--threads / ${ENV} {value!r}: expected a whole number of at least 1")
        if n > max_threads():
            raise UserInputError(f"--threads / ${ENV} {value}: this process may run on {usable_cores()} cores, and "
                                 f"more than {max_threads()} threads only slow torch down (OpenMP fails "
                                 "outright with very many); choose at most that")
    torch.set_num_threads(n)
    return n


def apply_device(args: argparse.Namespace) -> torch.device:
    from dipa.runtime.devices import resolve_device

    return resolve_device(args.device)
