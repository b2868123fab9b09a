"""Training's CPU float mode: denormal numbers flushed to zero.

Late in training some mixture components lie so far from a target that their share of
the loss gradient falls below float32's smallest normal number (1.2e-38); the output
heads' gradients then hold denormal numbers, which x86 CPUs compute with at a small
fraction of their usual speed, so that epochs slow down as training goes on. Flushed to
zero they change nothing a weight holds: Adam's step from a gradient that small lies far
below a weight's rounding.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch


@contextlib.contextmanager
def denormals_flushed() -> Iterator[bool]:
    """Denormal inputs read as zero and denormal results written as zero, for the duration,
    on the calling thread and on torch's intra-op threads that start meanwhile (a thread
    starts with its creator's mode and keeps it). Yields whether the CPU supports it; turns
    the mode off again at the end, torch's default."""
    supported = torch.set_flush_denormal(True)
    try:
        yield supported
    finally:
        torch.set_flush_denormal(False)
