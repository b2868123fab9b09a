"""Checkpoints hold only tensors and plain config, so `torch.load(weights_only=True)` reads them."""

from __future__ import annotations

from pathlib import Path

import torch

from dipa.atomic_io import atomic_output
from dipa.errors import UserInputError
from dipa.model.config import DiPAConfig
from dipa.model.network import DiPA
from dipa.model.predictor import DiPAPredictor

FORMAT = "dipa-checkpoint-v1"


def save_checkpoint(path: Path, model: DiPA, **extra) -> None:
    """Write {format, config, state_dict, **extra} through a temp file and a rename."""
    payload = {"format": FORMAT, "config": model.cfg.to_dict(), "state_dict": model.state_dict(), **extra}
    with atomic_output(path) as tmp:
        torch.save(payload, tmp)


def read_checkpoint(path: Path) -> dict:
    """The checkpoint's dict, or one clear UserInputError for a missing or corrupt file."""
    if not path.is_file():
        raise UserInputError(f"{path}: checkpoint not found")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise UserInputError(f"{path}: not a readable checkpoint ({type(exc).__name__}); "
                             "it may be truncated: retrain or copy it again") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise UserInputError(f"{path}: not a {FORMAT} file")
    return payload


def load_model(path: Path) -> DiPA:
    """The network stored in a checkpoint, with its own config."""
    payload = read_checkpoint(path)
    if "config" not in payload or "state_dict" not in payload:
        raise UserInputError(f"{path}: checkpoint lacks its config or weights; it was not written by `dipa-sumo train`")
    bad = [k for k, v in payload["state_dict"].items() if not torch.isfinite(v).all()]
    if bad:
        raise UserInputError(f"{path}: weights {bad[0]!r} hold NaN or infinite values (a diverged run); "
                             "use an earlier checkpoint or retrain")
    model = DiPA(DiPAConfig.from_dict(payload["config"]))
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[1 if "\n" in str(exc) else 0].strip()
        raise UserInputError(f"{path}: weights do not match its config ({first})") from None
    return model


def load_checkpoint_predictor(path: Path, device: torch.device | str = "cpu") -> DiPAPredictor:
    """A ready predictor on `device`; its `window` says how the data must be cut."""
    return DiPAPredictor(load_model(path), device=device)
