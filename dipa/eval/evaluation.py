"""Offline evaluation: run a predictor over instances and stack its target predictions with
the ground truth (dipa.eval.summary turns them into metrics)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Protocol

import numpy as np
import torch

from dipa.data.batch import AgentBatch, collate
from dipa.data.instances import InstanceSet
from dipa.data.scenes import SceneBatch
from dipa.data.tracks import FRAME_DT_S
from dipa.eval import metrics
from dipa.eval.intervals import OFFLINE_CLUSTER_S
from dipa.geometry import from_frame
from dipa.prediction import GMMPrediction, PredictionWindow, require_finite
from dipa.runtime.progress import ProgressBar


class Predictor(Protocol):
    """Predicts the agents of a batch of instances, or the targets of a scene (the online
    form of the same instances, dipa.data.scenes), in the batch / each target's frame."""

    k: int
    window: PredictionWindow

    def predict(self, batch: AgentBatch, targets_only: bool = False) -> GMMPrediction: ...

    def predict_scene(self, scene: SceneBatch) -> GMMPrediction: ...


class StackedRows:
    """For dataclasses whose fields are all tensors with one row per instance (axis 0)."""

    def subset(self, index: torch.Tensor | slice):
        """The rows at `index` (int or bool tensor, or slice)."""
        return type(self)(*(getattr(self, f.name)[index] for f in fields(self)))

    @classmethod
    def concat(cls, parts: list):
        """The parts' rows, one after another."""
        return cls(*(torch.cat([getattr(p, f.name) for p in parts]) for f in fields(cls)))


@dataclass
class TargetPredictions(StackedRows):
    """Target-agent predictions and ground truth, stacked over instances, target frame.

    mu [N, K, T, 2], sigma [N, K, T, 2], rho [N, K, T], weights [N, K], gt [N, T, 2],
    mask [N, T]; end_yaw [N] (rad, target frame) and end_speed [N] (m/s): the recorded
    heading and speed at the last future step (NaN where it is not observed)."""

    mu: torch.Tensor
    sigma: torch.Tensor
    rho: torch.Tensor
    weights: torch.Tensor
    gt: torch.Tensor
    mask: torch.Tensor
    end_yaw: torch.Tensor
    end_speed: torch.Tensor


def predict_targets(predictor: Predictor, instances: InstanceSet, batch_size: int = 256,
                    progress: bool = False,
                    on_batch: Callable[[np.ndarray, AgentBatch, GMMPrediction], None] | None = None,
                    who: str = "predictor") -> TargetPredictions:
    """Predict every instance's target agent in batches; `on_batch(index, batch, prediction)`
    sees each batch (e.g. to keep world-frame predictions). A non-finite prediction raises
    NonFinitePrediction naming `who` and the instance."""
    parts: list[TargetPredictions] = []
    starts = range(0, len(instances), batch_size)
    # transient bars only on a terminal (None): in a log they leave escape codes
    bar = ProgressBar(starts, desc="predicting", unit="batch", disable=None if progress else True, leave=False)
    for start in bar:
        index = np.arange(start, min(start + batch_size, len(instances)))
        batch = collate(instances, index)
        with torch.inference_mode():
            p = predictor.predict(batch, targets_only=True)
        require_finite(p, who, lambda i, index=index: f"scene {instances.scene[index[i]]}, track "
                                         f"{instances.track_ids[index[i], 0]}, frame {instances.frame[index[i]]}")
        if on_batch is not None:
            on_batch(index, batch, p)
        parts.append(TargetPredictions(p.means[:, 0].double(), p.scales[:, 0].double(), p.rho[:, 0].double(),
                                       p.weights[:, 0].double(), batch.future[:, 0].double(), batch.future_mask[:, 0],
                                       batch.target_end[:, 0].double(), batch.target_end[:, 1].double()))
    return TargetPredictions.concat(parts)


def offroad_scores(mu: np.ndarray, weights: np.ndarray, future: np.ndarray, mask: np.ndarray, origin: np.ndarray,
                   yaw: np.ndarray, on_road: Callable[[np.ndarray], np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per instance, the share of mode weight whose mean path leaves the road [N], and
    whether the realised future does at an observed step [N] bool.

    mu [N, K, T, 2] and future [N, T, 2] in each target's frame (m), weights [N, K], mask
    [N, T], origin [N, 2] (world m) and yaw [N] (rad) of the frames; `on_road(xy [..., 2])`
    says for world points whether they are on the road (dipa.data.lanes.DrivableArea)."""
    def world(p: np.ndarray) -> np.ndarray:
        shape = (-1,) + (1,) * (p.ndim - 2)
        return from_frame(p, np.cos(yaw).reshape(shape), np.sin(yaw).reshape(shape)) + origin.reshape(shape + (2,))

    mass = metrics.offroad_mass(on_road(world(np.asarray(mu, float))), np.asarray(weights, float))
    left = ~on_road(world(np.asarray(future, float))) & np.asarray(mask, bool)
    return np.asarray(mass), left.any(-1)


def instance_offroad(tp: TargetPredictions, origin: np.ndarray, yaw: np.ndarray, scene: np.ndarray,
                     areas: dict[str, Callable[[np.ndarray], np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """offroad_scores of each instance of `tp` [N] (mass NaN and realised False where its
    scene has no area in `areas`; a challenge case 'rec/000/case7' takes its recording's
    'rec/000'); origin [N, 2], yaw [N] and scene [N] of the instances in `tp`'s order."""
    mass, realised = np.full(len(scene), np.nan), np.zeros(len(scene), bool)
    for name, on_road in areas.items():
        rows = np.flatnonzero([s == name or s.startswith(name + "/case") for s in scene])
        if len(rows):
            part = tp.subset(torch.from_numpy(rows))
            mass[rows], realised[rows] = offroad_scores(part.mu.numpy(), part.weights.numpy(), part.gt.numpy(),
                                                        part.mask.numpy(), origin[rows], yaw[rows], on_road)
    return mass, realised


def time_block_clusters(scene: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """[N] each instance's bootstrap cluster offline: its recording and its block of
    OFFLINE_CLUSTER_S seconds ('scene@block'); scene [N], frame [N] (10 Hz frame index)."""
    block = np.asarray(frame, np.int64) // round(OFFLINE_CLUSTER_S / FRAME_DT_S)
    return np.array([f"{s}@{b}" for s, b in zip(scene, block)], dtype=object)


def horizon_steps(future_frames: int) -> dict[str, int]:
    """Whole seconds of horizon -> step index, e.g. {'1.0': 9, '2.0': 19, '3.0': 29}."""
    per_s = round(1.0 / FRAME_DT_S)
    return {f"{float(s):.1f}": s * per_s - 1 for s in range(1, future_frames // per_s + 1)}
