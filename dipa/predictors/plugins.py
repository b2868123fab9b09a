"""Outside predictors: installed packages that register a factory under the entry-point
group `dipa_sumo.predictors`, and `py:MODULE:FACTORY` for code that is not installed.

A factory is called with the spec's options (`?key=value&key=value`, each value read as
JSON where it parses, else kept as text) and returns an object with a `window`
(dipa.prediction.PredictionWindow) and `predict(batch, targets_only=False)` returning a
GMMPrediction or a TrajectoryPrediction; `predict_scene(scene)` and `k` are optional
(docs/predictors.md). PluginPredictor wraps it into the Predictor every command takes.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import sys
from collections.abc import Callable
from pathlib import Path

from dipa.data.batch import AgentBatch
from dipa.data.scenes import SceneBatch
from dipa.errors import UserInputError
from dipa.prediction import GMMPrediction, PredictionWindow, TrajectoryPrediction
from dipa.predictors.specs import installed_plugins


class PluginFailed(UserInputError):
    """An outside predictor raised or returned something that is not a prediction."""


def parse_options(query: str, spec: str) -> dict[str, object]:
    """`key=value&key=value` -> {key: value}, a value read as JSON where it parses (numbers,
    true/false, lists), else as text."""
    options: dict[str, object] = {}
    for part in filter(None, query.split("&")):
        key, eq, value = part.partition("=")
        if not eq or not key.isidentifier():
            raise UserInputError(f"predictor {spec!r}: option {part!r} is not key=value with a Python name as key")
        try:
            options[key] = json.loads(value)
        except ValueError:
            options[key] = value
    return options


def _factory_from_code(target: str, spec: str) -> Callable:
    """MODULE:FACTORY, MODULE a dotted module importable from here (the working folder
    counts) or a path to a .py file."""
    module_name, colon, attr = target.rpartition(":")
    if not colon or not module_name or not attr:
        raise UserInputError(f"predictor {spec!r}: expected py:MODULE:FACTORY (or py:FILE.py:FACTORY)")
    try:
        if module_name.endswith(".py"):
            path = Path(module_name)
            if not path.is_file():
                raise UserInputError(f"predictor {spec!r}: {path} not found")
            loader = importlib.util.spec_from_file_location(f"dipa_plugin_{path.stem}", path)
            module = importlib.util.module_from_spec(loader)
            loader.loader.exec_module(module)
        else:
            if "" not in sys.path and str(Path.cwd()) not in sys.path:
                sys.path.insert(0, str(Path.cwd()))    # as `python -m` would: code beside the user imports
            module = importlib.import_module(module_name)
    except UserInputError:
        raise
    except ModuleNotFoundError as exc:
        raise UserInputError(f"predictor {spec!r}: module {exc.name!r} not found (run from the folder that "
                             "holds it, or install it)") from None
    except Exception as exc:
        raise PluginFailed(f"predictor {spec!r}: importing {module_name} raised {type(exc).__name__}: {exc}") from None
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise UserInputError(f"predictor {spec!r}: {module_name} has no callable {attr!r}")
    return factory


def load_plugin(spec: str) -> PluginPredictor | None:
    """The outside predictor `spec` names (py:MODULE:FACTORY[?options], or an installed
    NAME[?options]), None when it names neither."""
    target, _, query = spec.partition("?")
    if target.startswith("py:"):
        factory = _factory_from_code(target[3:], spec)
    else:
        entry = installed_plugins().get(target)
        if entry is None:
            return None
        try:
            factory = entry.load()
        except Exception as exc:
            raise PluginFailed(f"predictor {spec!r}: loading the installed plugin {entry.value} raised "
                               f"{type(exc).__name__}: {exc}") from None
    options = parse_options(query, spec)
    try:
        inner = factory(**options)
    except Exception as exc:
        raise PluginFailed(f"predictor {spec!r}: its factory raised {type(exc).__name__}: {exc}") from None
    return PluginPredictor(spec, inner)


class PluginPredictor:
    """An outside predictor as a Predictor: TrajectoryPredictions become mixtures
    (TrajectoryPrediction.to_mixture), a predictor without predict_scene predicts scenes
    as batches of instances (SceneBatch.instance_batch), and anything it raises offline
    ends in one line naming it."""

    def __init__(self, spec: str, inner: object):
        self.spec = spec
        self.inner = inner
        window = getattr(inner, "window", None)
        if not isinstance(window, PredictionWindow):
            raise PluginFailed(f"predictor {spec!r}: its object has no `window` (a dipa.prediction.PredictionWindow "
                               f"saying how many frames it reads and predicts); got {window!r}")
        if not callable(getattr(inner, "predict", None)):
            raise PluginFailed(f"predictor {spec!r}: its object has no predict(batch, targets_only) method")
        self.window = window
        self.k = getattr(inner, "k", None)
        self.reads_lanes = bool(getattr(inner, "reads_lanes", False))
        self.reads_plans = bool(getattr(inner, "reads_plans", False))

    def __reduce__(self):
        # a spawned worker (evaluate --workers, Ray) rebuilds it from its spec: code loaded
        # from a file path is not importable there under its name
        return load_plugin, (self.spec,)

    def _as_mixture(self, out: object) -> GMMPrediction:
        if isinstance(out, TrajectoryPrediction):
            try:
                return out.to_mixture()
            except ValueError as exc:
                raise PluginFailed(f"predictor {self.spec!r} returned a TrajectoryPrediction that is not one: "
                                   f"{exc}") from None
        if not isinstance(out, GMMPrediction):
            raise PluginFailed(f"predictor {self.spec!r} returned {type(out).__name__}; expected a GMMPrediction "
                               "or a TrajectoryPrediction (dipa.prediction)")
        return out

    def predict(self, batch: AgentBatch, targets_only: bool = False) -> GMMPrediction:
        """The plugin's prediction as a mixture; PluginFailed (one line) where it raises."""
        try:
            out = self.inner.predict(batch, targets_only=targets_only)
        except Exception as exc:
            raise PluginFailed(f"predictor {self.spec!r} raised {type(exc).__name__}: {exc}") from None
        return self._as_mixture(out)

    def predict_scene(self, scene: SceneBatch) -> GMMPrediction:
        """The targets of `scene` [N, 1, ...]: the plugin's own predict_scene where it has
        one, else its predict on the scene's instances. Exceptions pass through, for the
        online loop to name the vehicle that caused them."""
        own = getattr(self.inner, "predict_scene", None)
        if callable(own):
            return self._as_mixture(own(scene))
        return self._as_mixture(self.inner.predict(scene.instance_batch(), targets_only=True))
