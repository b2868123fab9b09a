"""Offline evaluation: run a predictor over instances and summarise the metrics per horizon."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np
import torch
from tqdm import tqdm

from dipa import metrics
from dipa.data.batch import AgentBatch, collate
from dipa.data.instances import InstanceSet
from dipa.data.scenes import SceneBatch
from dipa.data.tracks import FRAME_DT_S
from dipa.prediction import GMMPrediction

UNITS = {
    "minADE": "m", "minFDE": "m", "MR": "fraction of instances with minFDE > 2 m",
    "MR_interpret": "fraction of instances missed under the INTERPRET rule",
    "brier_minFDE": "m", "predRMS": "m", "NLL": "ln m^-2 (density capped at sigma = 0.1 m)",
    "NLL_raw": "ln m^-2",
}


class Predictor(Protocol):
    """Predicts the agents of a batch of instances, or the targets of a scene (the online
    form of the same instances, dipa.data.scenes), in the batch / each target's frame."""

    k: int

    def predict(self, batch: AgentBatch, targets_only: bool = False) -> GMMPrediction: ...

    def predict_scene(self, scene: SceneBatch) -> GMMPrediction: ...


@dataclass
class TargetPredictions:
    """Target-agent predictions and ground truth, stacked over instances, target frame.

    mu [N, K, T, 2], sigma [N, K, T, 2], rho [N, K, T], weights [N, K], gt [N, T, 2],
    mask [N, T]."""

    mu: torch.Tensor
    sigma: torch.Tensor
    rho: torch.Tensor
    weights: torch.Tensor
    gt: torch.Tensor
    mask: torch.Tensor


def predict_targets(predictor: Predictor, instances: InstanceSet, batch_size: int = 256,
                    progress: bool = False,
                    on_batch: Callable[[np.ndarray, AgentBatch, GMMPrediction], None] | None = None
                    ) -> TargetPredictions:
    """Predict every instance's target agent in batches; `on_batch(index, batch, prediction)`
    sees each batch (e.g. to keep world-frame predictions)."""
    parts: list[tuple[torch.Tensor, ...]] = []
    starts = range(0, len(instances), batch_size)
    # transient bars only on a terminal (None): in a log they leave escape codes
    bar = tqdm(starts, desc="predicting", unit="batch", disable=None if progress else True, leave=False)
    for start in bar:
        index = np.arange(start, min(start + batch_size, len(instances)))
        batch = collate(instances, index)
        with torch.no_grad():
            p = predictor.predict(batch, targets_only=True)
        if on_batch is not None:
            on_batch(index, batch, p)
        parts.append((p.means[:, 0], p.scales[:, 0], p.rho[:, 0], p.weights[:, 0],
                      batch.future[:, 0], batch.future_mask[:, 0]))
    cols = [torch.cat([p[i] for p in parts]).double() for i in range(5)]
    return TargetPredictions(*cols, mask=torch.cat([p[5] for p in parts]))


def horizon_steps(future_frames: int) -> dict[str, int]:
    """Whole seconds of horizon -> step index, e.g. {'1.0': 9, '2.0': 19, '3.0': 29}."""
    per_s = round(1.0 / FRAME_DT_S)
    return {f"{float(s):.1f}": s * per_s - 1 for s in range(1, future_frames // per_s + 1)}


# Instances scored at a time: the metrics' float64 intermediates are [N, K, T, 2]; whole
# they took GBs for an hour of a busy junction.
SUMMARY_CHUNK = 4096


def summarise(tp: TargetPredictions) -> dict:
    """The evaluate JSON: n_instances, K, minADE, minFDE, MR, brier_minFDE (means over
    fully observed instances) and predRMS, NLL, NLL_raw per whole second of horizon.

    Computed over chunks of SUMMARY_CHUNK instances (in float64), so memory does not grow
    with the number of instances beyond the predictions themselves."""
    steps = horizon_steps(tp.gt.shape[1])
    n_full = 0
    sums = {k: 0.0 for k in ("minADE", "minFDE", "MR", "MR_interpret", "brier_minFDE")}
    per_step = {k: torch.zeros(tp.gt.shape[1], dtype=torch.float64) for k in ("sq", "nll", "nll_raw")}
    known = torch.zeros(tp.gt.shape[1], dtype=torch.float64)
    for start in range(0, int(tp.mu.shape[0]), SUMMARY_CHUNK):
        part = slice(start, start + SUMMARY_CHUNK)
        mu_all, gt_all, w_all = tp.mu[part].double(), tp.gt[part].double(), tp.weights[part].double()
        sigma, rho, mask = tp.sigma[part].double(), tp.rho[part].double(), tp.mask[part].bool()
        m = mask.double()
        known += m.sum(0)
        per_step["sq"] += (metrics.best_mode_sq_error(mu_all, w_all, gt_all) * m).sum(0)
        per_step["nll"] += (metrics.nll_per_instance(mu_all, sigma, rho, w_all, gt_all) * m).sum(0)
        per_step["nll_raw"] += (metrics.nll_per_instance(mu_all, sigma, rho, w_all, gt_all, thresholded=False)
                                * m).sum(0)
        full = mask.all(1)
        n = int(full.sum())
        if n == 0:
            continue
        mu, w, gt = mu_all[full], w_all[full], gt_all[full]
        # the ground truth's heading and speed at the end, from its last step of motion
        last_step = gt[:, -1] - gt[:, -2] if gt.shape[1] > 1 else torch.zeros_like(gt[:, -1])
        gt_yaw = torch.atan2(last_step[:, 1], last_step[:, 0])
        gt_speed = torch.linalg.vector_norm(last_step, dim=-1) / FRAME_DT_S
        n_full += n
        sums["minADE"] += float(metrics.min_ade(mu, gt).sum())
        sums["minFDE"] += float(metrics.min_fde(mu, gt).sum())
        sums["MR"] += metrics.miss_rate(mu, gt) * n
        sums["MR_interpret"] += metrics.miss_rate_interpret(mu, gt, gt_yaw, gt_speed) * n
        sums["brier_minFDE"] += float(metrics.brier_min_fde(mu, w, gt).sum())
    rms = (per_step["sq"] / known).sqrt()
    nll, nll_raw = per_step["nll"] / known, per_step["nll_raw"] / known
    return {
        "n_instances": int(tp.mu.shape[0]),
        "K": int(tp.mu.shape[1]),
        **{k: (v / n_full if n_full else None) for k, v in sums.items()},
        "predRMS": {s: float(rms[i]) for s, i in steps.items()},
        "NLL": {s: float(nll[i]) for s, i in steps.items()},
        "NLL_raw": {s: float(nll_raw[i]) for s, i in steps.items()},
        "units": UNITS,
    }


def format_table(results: dict[str, dict]) -> str:
    """A paper-style markdown table, one row per method: predRMS and NLL per second, then
    minADE, minFDE, MR, with units in the header."""
    first = next(iter(results.values()))
    secs = list(first["predRMS"])
    head = (["method", "N", "K"] + [f"predRMS@{s}s (m)" for s in secs] + [f"NLL@{s}s (ln m^-2)" for s in secs]
            + ["minADE (m)", "minFDE (m)", "MR (>2 m)"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in results.items():
        cells = [name, str(r["n_instances"]), str(r["K"])]
        cells += [_fmt(r["predRMS"][s]) for s in secs] + [_fmt(r["NLL"][s]) for s in secs]
        cells += [_fmt(r["minADE"]), _fmt(r["minFDE"]), _fmt(r["MR"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f}"
