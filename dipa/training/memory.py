"""Whether a training batch fits in memory, estimated before the first step.

A batch's peak (its forward pass and the activations kept for backward) grows with the
agents per instance A twice over (the edge encodings of every ordered pair, [B, A, A, H])
and once with the per-agent heads (K modes x Tf steps). The coefficients below put the
estimate at two to three times the tensors autograd keeps for backward, which covers the
step's transient copies (tests/dipa/training/test_memory.py holds it there), so a refused
batch would not have fitted.
"""

from __future__ import annotations

import os

from dipa.model.config import DiPAConfig

FLOAT_BYTES = 4
# of the memory available when training starts, what one batch may take
USABLE_SHARE = 0.8


def batch_peak_bytes(cfg: DiPAConfig, batch_size: int, agents: int) -> int:
    """Estimated peak bytes of one training step on `batch_size` instances padded to
    `agents` agents each."""
    per_agent = 4 * agents * cfg.hidden + 140 * cfg.hidden + 52 * cfg.modes * cfg.future_frames
    return batch_size * agents * per_agent * FLOAT_BYTES


def available_memory_bytes() -> int | None:
    """Memory the system can give without swapping (MemAvailable), or None where unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_batch_fits(cfg: DiPAConfig, batch_size: int, agents: int) -> None:
    """One clear UserInputError, before any step, for a batch that would not fit."""
    from dipa.errors import UserInputError

    need, have = batch_peak_bytes(cfg, batch_size, agents), available_memory_bytes()
    if have is not None and need > USABLE_SHARE * have:
        fits = max(1, int(USABLE_SHARE * have // max(need // batch_size, 1)))
        raise UserInputError(f"--batch-size {batch_size}: one step on instances of {agents} agents would take about "
                             f"{need / 2**30:.3g} GB, and {have / 2**30:.3g} GB is available; use --batch-size "
                             f"{min(fits, batch_size - 1)} or less")
