"""Where torch computes: `--device cpu|cuda|auto` for every command that trains or predicts.
Nothing requires a GPU; `auto` takes one when torch sees it."""

from __future__ import annotations

import torch

from dipa.errors import UserInputError


def resolve_device(text: str) -> torch.device:
    """cpu, cuda, cuda:N or auto (cuda when available, else cpu)."""
    if text == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if text == "cpu":
        return torch.device("cpu")
    if text == "cuda" or text.startswith("cuda:"):
        if not torch.cuda.is_available():
            raise UserInputError(f"--device {text}: torch sees no CUDA GPU here; use --device cpu or auto")
        try:
            device = torch.device(text)
        except RuntimeError:
            raise UserInputError(f"--device {text!r}: expected cpu, cuda, cuda:N or auto") from None
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise UserInputError(f"--device {text}: only {torch.cuda.device_count()} GPU(s) here")
        return device
    raise UserInputError(f"--device {text!r}: expected cpu, cuda, cuda:N or auto")


def synchronise(device: torch.device) -> None:
    """Wait for queued GPU work, so that wall-clock timings measure it."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)
