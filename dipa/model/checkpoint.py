"""Checkpoints hold only tensors and plain config, so `torch.load(weights_only=True)` reads them."""

from __future__ import annotations

import errno
import warnings
from pathlib import Path

import torch
from torch import nn

from dipa.errors import UserInputError
from dipa.io.atomic import atomic_output
from dipa.model.build import build_network
from dipa.model.config import DiPAConfig
from dipa.model.predictor import DiPAPredictor

FORMAT = "dipa-checkpoint-v1"


def save_checkpoint(path: Path, model: nn.Module, **extra) -> None:
    """Write {format, config, state_dict, **extra} through a temp file and a rename."""
    payload = {"format": FORMAT, "config": model.cfg.to_dict(), "state_dict": model.state_dict(), **extra}
    with atomic_output(path) as tmp:
        try:
            torch.save(payload, tmp)
        except RuntimeError as exc:     # torch's writer reports a failed write (full disk, file-size limit) so
            raise OSError(errno.EIO, "could not write the checkpoint (a full disk or a file-size limit?)",
                          str(path)) from exc


def read_checkpoint(path: Path) -> dict:
    """The checkpoint's dict, or one clear UserInputError for a missing or corrupt file."""
    if not path.is_file():
        raise UserInputError(f"{path}: checkpoint not found")
    try:
        with warnings.catch_warnings():     # torch warns of a foreign pickle before refusing it: one line suffices
            warnings.simplefilter("ignore", UserWarning)
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise UserInputError(f"{path}: not a readable checkpoint ({type(exc).__name__}); "
                             "it may be truncated: retrain or copy it again") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise UserInputError(f"{path}: not a {FORMAT} file")
    return payload


def checkpoint_parts(path: Path) -> tuple[DiPAConfig, dict[str, torch.Tensor]]:
    """The checkpoint's validated config and finite weights, or one clear UserInputError
    (a missing, corrupt or foreign file, a config out of range, weights not tensors)."""
    payload = read_checkpoint(path)
    if "config" not in payload or "state_dict" not in payload:
        raise UserInputError(f"{path}: checkpoint lacks its config or weights; it was not written by `dipa-sumo train`")
    try:
        config = DiPAConfig.from_dict(payload["config"])
    except UserInputError as exc:
        raise UserInputError(f"{path}: {exc}") from None
    except TypeError as exc:
        raise UserInputError(f"{path}: model config does not hold DiPA's settings ({exc})") from None
    weights = payload["state_dict"]
    if not isinstance(weights, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                                  for k, v in weights.items()):
        raise UserInputError(f"{path}: weights are a {type(weights).__name__}, not named tensors; "
                             "it was not written by `dipa-sumo train`")
    bad = [k for k, v in weights.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise UserInputError(f"{path}: weights {bad[0]!r} hold NaN or infinite values (a diverged run); "
                             "use an earlier checkpoint or retrain")
    return config, weights


def load_weights(model: nn.Module, weights: dict[str, torch.Tensor], path: Path) -> None:
    """Load `weights` into `model`, or one UserInputError saying how they differ."""
    try:
        model.load_state_dict(weights)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[1 if "\n" in str(exc) else 0].strip()
        raise UserInputError(f"{path}: weights do not match its config ({first})") from None


def load_model(path: Path) -> nn.Module:
    """The network stored in a checkpoint, with its own config."""
    config, weights = checkpoint_parts(path)
    model = build_network(config)
    load_weights(model, weights, path)
    return model


def load_checkpoint_predictor(path: Path, device: torch.device | str = "cpu") -> DiPAPredictor:
    """A ready predictor on `device`; its `window` says how the data must be cut."""
    return DiPAPredictor(load_model(path), device=device)
