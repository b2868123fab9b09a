"""Predictor specs on the command line: `cv`, `cv:PARAMS.json`, `dipa:CHECKPOINT`, an
installed plugin's NAME or `py:MODULE:FACTORY` (dipa.predictors.plugins), each optionally
as LABEL=SPEC (the command line also takes a bare `dipa` for the shipped model)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch

from dipa.data.batch import collate
from dipa.data.instances import InstanceSet, WindowConfig
from dipa.errors import UserInputError
from dipa.eval.evaluation import Predictor
from dipa.io.provenance import file_sha256
from dipa.prediction import PredictionWindow, common_window
from dipa.predictors import PREDICTOR_SCHEMES
from dipa.predictors.constant_velocity import ConstantVelocity
from dipa.predictors.plugins import load_plugin
from dipa.predictors.specs import known_plugins_line


def load_predictor(text: str, fit_on: InstanceSet | None = None, device: torch.device | str = "cpu",
                   future_frames: int = WindowConfig.future_frames) -> Predictor:
    """Build the predictor a spec names; its `window` says how data must be cut for it.
    `cv` is fitted on `fit_on` when given (and then predicts its horizon), else predicts
    `future_frames`. DiPA runs on `device` (cv always on the CPU: it is cheaper than the
    copy to a GPU)."""
    scheme, _, arg = text.partition(":")
    if scheme == "cv" and not arg:
        if fit_on is None:
            return ConstantVelocity(future_frames)
        return ConstantVelocity(fit_on.future.shape[2]).fit(collate(fit_on, lanes=False))
    if scheme == "cv":
        return load_cv_params(Path(arg))
    if scheme == "dipa" and arg:
        from dipa.model.checkpoint import load_checkpoint_predictor  # torch model only when asked

        return load_checkpoint_predictor(Path(arg), device)
    plugin = load_plugin(text)
    if plugin is not None:
        return plugin
    known = known_plugins_line() or "no plugin is installed"
    raise UserInputError(f"predictor {text!r}: unknown; expected one of {', '.join(PREDICTOR_SCHEMES)} ({known})")


def load_cv_params(path: Path) -> ConstantVelocity:
    """A constant-velocity predictor with parameters written by `dipa-sumo fit-cv`."""
    try:
        return ConstantVelocity.from_json(json.loads(path.read_text()))
    except FileNotFoundError:
        raise UserInputError(f"{path}: cv parameter file not found") from None
    except (ValueError, KeyError, TypeError, RuntimeError, AttributeError) as exc:
        why = f" ({exc})" if isinstance(exc, ValueError) and not isinstance(exc, json.JSONDecodeError) else ""
        raise UserInputError(f"{path}: not a cv parameter file written by `dipa-sumo fit-cv`{why}") from None
    except OSError as exc:
        raise UserInputError(f"{path}: cannot be read ({exc.strerror})") from None


@dataclass
class LoadedPredictors:
    """Predictors loaded together under short labels, the one window they share, and per
    label what the outputs record of it: spec, fit_on, file sha256 and k_n."""

    predictors: dict[str, Predictor]
    window: PredictionWindow
    sources: dict[str, dict]


def load_predictors(specs: dict[str, str], fit_spec: str | None = None, device: torch.device | str = "cpu",
                    plain_cv: str | None = None) -> LoadedPredictors:
    """Load each spec (by label, see predictor_labels); they must share one window. A plain
    `cv` is fitted on `fit_spec`'s instances (cut for the others' window) when given, else
    replaced by `plain_cv` (a parameter file for the default horizon) when that is given."""
    from dipa.data.datasets import load_instances
    from dipa.data.specs import parse_spec

    fixed = {label: load_predictor(text, device=device) for label, text in specs.items() if text != "cv"}
    window = common_window({label: p.window for label, p in fixed.items()}) if fixed else \
        PredictionWindow(None, WindowConfig.future_frames)
    fit_on = load_instances(parse_spec(fit_spec), window.windowing()) if fit_spec else None

    def resolved(text: str) -> str:
        use_file = text == "cv" and fit_on is None and plain_cv is not None
        return f"cv:{plain_cv}" if use_file and window.future_frames == WindowConfig.future_frames else text

    texts = {label: resolved(text) for label, text in specs.items()}
    predictors = {label: fixed[label] if label in fixed else
                  load_predictor(texts[label], fit_on, device, future_frames=window.future_frames)
                  for label in specs}
    window = common_window({label: p.window for label, p in predictors.items()})
    sources = {}
    for label, text in texts.items():
        file = Path(text.partition(":")[2])
        sources[label] = {"spec": text, "fit_on": fit_spec, "sha256": file_sha256(file) if file.is_file() else None,
                          "k_n": getattr(predictors[label], "k_n", None)}
    return LoadedPredictors(predictors, window, sources)
