"""Offline evaluation split over worker processes or Ray (cosim.pool): `evaluate --workers`.

Each worker predicts contiguous parts of the instances (which are ordered by recording);
the parts' predictions are joined in instance order, so the result is what one process
predicts (tests/dipa_sumo/test_evaluate_command.py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.pool import run_tasks
from dipa.data.instances import InstanceSet
from dipa.eval.evaluation import Predictor, TargetPredictions, predict_targets
from dipa.io.prediction_file import PredictionArrays, world_block
from dipa.runtime.cpu import usable_cores
from dipa.runtime.progress import ProgressBar

# Parts per worker: several, so that one slow part does not leave the other workers idle.
PARTS_PER_WORKER = 4


def predict_and_keep(predictor: Predictor, label: str, instances: InstanceSet, keep_blocks: bool,
                     progress: bool = False) -> tuple[TargetPredictions, list[PredictionArrays]]:
    """The instances' target predictions and, if kept, their world-frame blocks."""
    blocks: list[PredictionArrays] = []
    keep = (lambda i, b, p: blocks.append(world_block(label, i, instances, b, p))) if keep_blocks else None
    return predict_targets(predictor, instances, progress=progress, on_batch=keep, who=label), blocks


@dataclass(frozen=True)
class _Part:
    predictor: Predictor
    label: str
    instances: InstanceSet
    keep_blocks: bool
    threads: int


def _predict_part(part: _Part) -> tuple[TargetPredictions, list[PredictionArrays]]:
    """One worker's share, with its share of the cores."""
    import torch

    torch.set_num_threads(part.threads)
    return predict_and_keep(part.predictor, part.label, part.instances, part.keep_blocks)


def predict_in_parallel(predictor: Predictor, label: str, instances: InstanceSet, keep_blocks: bool, workers: int,
                        backend: str) -> tuple[TargetPredictions, list[PredictionArrays]]:
    """predict_and_keep over `workers` processes (local or Ray). Local workers share the
    cores: cores // workers torch threads each."""
    parts = [p for p in np.array_split(np.arange(len(instances)), min(len(instances), workers * PARTS_PER_WORKER))
             if len(p)]
    threads = max(1, usable_cores() // workers)
    tasks = [_Part(predictor, label, instances.subset(p), keep_blocks, threads) for p in parts]
    bar = ProgressBar(total=len(tasks), desc=f"predicting {label}", unit="part", disable=None, leave=False)
    done = run_tasks(_predict_part, tasks, backend=backend, workers=workers, on_result=lambda _: bar.update())
    bar.close()
    return TargetPredictions.concat([tp for tp, _ in done]), [b for _, blocks in done for b in blocks]
