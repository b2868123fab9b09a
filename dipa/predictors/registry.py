"""Predictor specs on the command line: `cv`, `cv:PARAMS.json` or `dipa:CHECKPOINT` (the
command line also takes a bare `dipa` for the shipped model)."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from dipa.data.batch import collate
from dipa.data.instances import InstanceSet
from dipa.errors import UserInputError
from dipa.evaluation import Predictor
from dipa.predictors.constant_velocity import ConstantVelocity

PREDICTOR_SCHEMES = ("cv", "cv:PARAMS.json", "dipa (the shipped model)", "dipa:CHECKPOINT")


def load_predictor(text: str, history_frames: int, future_frames: int,
                   fit_on: InstanceSet | None = None, device: torch.device | str = "cpu") -> Predictor:
    """Build the predictor a spec names; `cv` is fitted on `fit_on` when given. DiPA runs
    on `device` (cv always on the CPU: it is cheaper than the copy to a GPU)."""
    scheme, _, arg = text.partition(":")
    if scheme == "cv" and not arg:
        cv = ConstantVelocity(future_frames)
        return cv.fit(collate(fit_on)) if fit_on is not None else cv
    if scheme == "cv":
        return load_cv_params(Path(arg), future_frames)
    if scheme == "dipa" and arg:
        from dipa.model.checkpoint import load_checkpoint_predictor  # torch model only when asked

        return load_checkpoint_predictor(Path(arg), history_frames, future_frames, device)
    raise UserInputError(f"predictor {text!r}: unknown; expected one of {', '.join(PREDICTOR_SCHEMES)}")


def load_cv_params(path: Path, future_frames: int) -> ConstantVelocity:
    """A constant-velocity predictor with parameters written by `dipa-sumo fit-cv`."""
    try:
        cv = ConstantVelocity.from_json(json.loads(path.read_text()))
    except FileNotFoundError:
        raise UserInputError(f"{path}: cv parameter file not found") from None
    except (ValueError, KeyError, TypeError):
        raise UserInputError(f"{path}: not a cv parameter file written by `dipa-sumo fit-cv`") from None
    if cv.future_frames != future_frames:
        raise UserInputError(f"{path}: fitted for {cv.future_frames} future frames, the data has {future_frames}")
    return cv
