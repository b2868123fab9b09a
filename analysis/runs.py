"""Reading the outputs of evaluate, simulate, train and experiment runs."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from dipa.data.interaction import load_interaction
from dipa.data.track_columns import TrackColumns, realised_after
from dipa.errors import UserInputError
from dipa.io.prediction_file import PREDICTIONS_SUFFIX


@dataclass
class RunOutputs:
    """What one run folder (or metrics JSON file) holds; absent parts are None."""

    path: Path
    methods: dict[str, dict] = field(default_factory=dict)   # name -> evaluate-style metrics
    online: dict | None = None                               # online_metrics.json
    history: list[dict] | None = None                        # train history.json epochs
    train_config: dict | None = None                         # train config.json
    experiment: dict | None = None                           # experiment results.json
    realism: dict | None = None                              # realism realism.json
    offline_predictions: Path | None = None                  # evaluate's OUT.predictions.parquet
    calibration: dict | None = None                          # calibrate's CALIB.json (+ its trial log)
    shards: list[Path] = field(default_factory=list)         # generate's shard folders (with manifest.json)
    whatif: dict | None = None                               # whatif's whatif.json
    cv_parameters: dict | None = None                        # fit-cv's parameters JSON
    paired: dict | None = None                               # evaluate's or simulate's paired differences

    label: str = ""                                          # set by load_run; unique among a report's runs

    def __post_init__(self) -> None:
        self.label = self.label or (self.path.stem if self.path.is_file() else self.path.name)

    @property
    def slug(self) -> str:
        """The label as part of a file name (figures of this run)."""
        return self.label.replace("/", "--")

    def tracks(self) -> pd.DataFrame:
        """The realised tracks a simulate run exported, their scene named as the run's
        predictions name it (the scenario; the export's scene is its file's path)."""
        tracks = load_interaction(self.path / "tracks")
        if self.online is not None:
            tracks["scene"] = self.online["run"]["scenario"]
        return tracks

    @property
    def network(self) -> Path | None:
        net = self.path / "network.net.xml"
        return net if net.is_file() else None


def load_run(path: Path) -> RunOutputs:
    """Recognise a run by the files it holds; one clear error if it holds none of them."""
    if not path.exists():
        raise UserInputError(f"{path}: no such run folder or metrics file")
    out = RunOutputs(path)
    if path.is_file():
        payload = _read_json(path)
        if payload.get("predictor") == "constant_velocity":    # fit-cv's output
            out.cv_parameters = payload
            return out
        if "behaviour" in payload and "score" in payload:      # calibrate's output
            trials = path.with_name(path.name + ".trials.json")
            out.calibration = payload | {"trials": _read_json(trials)["trials"] if trials.is_file() else []}
            return out
        out.methods = _methods_of(payload, path.stem, path)
        out.paired = payload.get("paired") if isinstance(payload.get("paired"), dict) else None
        beside = path.with_name(path.stem + PREDICTIONS_SUFFIX)
        out.offline_predictions = beside if beside.is_file() else None
        return out
    if (path / "online_metrics.json").is_file():
        out.online = _read_json(path / "online_metrics.json")
        if not isinstance(out.online.get("predictors"), dict) or not isinstance(out.online.get("run"), dict):
            raise UserInputError(f"{path / 'online_metrics.json'}: lacks its run or predictors; was it written by "
                                 "`dipa-sumo simulate`?")
        out.methods = _methods_of(out.online["predictors"], "", path / "online_metrics.json")
        out.paired = out.online.get("paired") if isinstance(out.online.get("paired"), dict) else None
    if (path / "history.json").is_file():
        out.history = _read_json(path / "history.json")["epochs"]
        if (path / "config.json").is_file():
            out.train_config = _read_json(path / "config.json")
    if (path / "results.json").is_file():
        out.experiment = _read_json(path / "results.json")
    if (path / "realism.json").is_file():
        out.realism = _read_json(path / "realism.json")
    for metrics_file in sorted(path.glob("*metrics.json")):
        if metrics_file.name != "online_metrics.json":
            out.methods.update(_methods_of(_read_json(metrics_file), metrics_file.stem, metrics_file))
    if (path / "whatif.json").is_file():
        out.whatif = _read_json(path / "whatif.json")
        if not out.whatif.get("decisions"):
            raise UserInputError(f"{path / 'whatif.json'}: holds no decisions; was it written by `dipa-sumo whatif`?")
    out.shards = sorted({m.parent for pattern in ("manifest.json", "*/manifest.json", "*/*/manifest.json")
                         for m in path.glob(pattern)})
    if not (out.methods or out.history or out.experiment or out.realism or out.shards or out.whatif):
        raise UserInputError(f"{path}: holds no online_metrics.json, metrics JSON, history.json, results.json, "
                             "realism.json, whatif.json or generated shards; pass a folder written by simulate, "
                             "evaluate --out, train, experiment, realism, whatif or generate, or a calibrate or "
                             "fit-cv JSON")
    return out


def unique_labels(paths: list[Path]) -> list[str]:
    """Labels for runs shown together: each folder's (or metrics file's) name, with as many
    parent folders as it takes to tell apart runs whose names clash (`A/run`, `B/run`); one
    clear error for the same run given twice."""
    resolved = [p.resolve() for p in paths]
    if len(set(resolved)) < len(resolved):
        twice = next(p for p, r in zip(paths, resolved) if resolved.count(r) > 1)
        raise UserInputError(f"{twice}: given more than once; name each run once")
    for parents in range(64):
        labels = ["/".join([*r.parent.parts[max(1, len(r.parent.parts) - parents):], r.stem if r.is_file() else r.name])
                  for r in resolved]
        if len(set(labels)) == len(labels):
            return labels
    return [str(r) for r in resolved]


def _read_json(path: Path) -> dict:
    try:
        payload = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise UserInputError(f"{path}: not valid JSON (line {exc.lineno}); was it written completely?") from None
    except (UnicodeDecodeError, OSError) as exc:
        raise UserInputError(f"{path}: cannot be read as JSON text ({exc})") from None
    if not isinstance(payload, dict):
        raise UserInputError(f"{path}: holds a JSON {type(payload).__name__}, not the object dipa-sumo writes")
    return payload


def _methods_of(payload: dict, default_name: str, path: Path) -> dict[str, dict]:
    """An evaluate JSON holds a map of predictor -> metrics under `predictors` (and, as
    version 0.1.0 wrote it, one method's metrics, or such a map at the top); each must hold
    what the figures and tables read."""
    if isinstance(payload.get("predictors"), dict):
        payload = payload["predictors"]
    found = {default_name: payload} if "minFDE" in payload else {
        k: v for k, v in payload.items() if isinstance(v, dict) and "minFDE" in v}
    for name, m in found.items():
        _check_metrics(m, f"{path} ({name})")
    return found


_SCALARS = ("minADE", "minFDE", "MR")
_BY_HORIZON = ("predRMS", "NLL", "NLL_raw")


def _check_metrics(m: dict, where: str) -> None:
    def number(v: object) -> bool:
        return v is None or (not isinstance(v, bool) and isinstance(v, (int, float)))

    missing = [k for k in ("n_instances", "K", *_SCALARS, *_BY_HORIZON) if k not in m]
    if missing:
        raise UserInputError(f"{where}: metrics lack {', '.join(missing)}; pass metrics written by "
                             "`dipa-sumo evaluate` or `simulate`")
    horizons = m["predRMS"].keys() if isinstance(m["predRMS"], dict) else None
    if (not all(number(m[k]) for k in _SCALARS) or not isinstance(m["K"], int) or horizons is None
            or not all(isinstance(m[k], dict) and m[k].keys() == horizons and all(map(number, m[k].values()))
                       for k in _BY_HORIZON)):
        raise UserInputError(f"{where}: metrics are not numbers per horizon as `dipa-sumo evaluate` writes them")
    try:
        [float(s) for s in horizons]
    except ValueError:
        raise UserInputError(f"{where}: horizons {sorted(horizons)} are not seconds") from None


def realised_paths(tracks: pd.DataFrame, scenes: np.ndarray, track_ids: np.ndarray, frames: np.ndarray,
                   future_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """World positions [N, Tf, 2] after each (scene, track, frame), 0 where unrecorded, and
    their mask [N, Tf]."""
    xy, _, mask = realised_after(TrackColumns.from_table(tracks), scenes, track_ids, frames, future_frames)
    return np.nan_to_num(xy), mask


def recipe_key(config: dict | None) -> str | None:
    """What a training run's config.json says of its recipe with the seed left out: runs
    with one key are seeds of one recipe (the same network, settings and data files), whose
    figures may be averaged. None without a config (a run that matches no other)."""
    if not config:
        return None
    train = {k: v for k, v in config.get("train", {}).items() if k != "seed"}
    data = config.get("data", {})
    return json.dumps({"model": config.get("model"), "train": train, "files": data.get("files"),
                       "mix": config.get("mix"), "init": config.get("init")}, sort_keys=True)
