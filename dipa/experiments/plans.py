"""How much the ego's plan helps an ego-conditioned predictor: its predictions of the targets
given a plan (an intervention branch's held ego among their agents, dipa.model.network.
plan_given), with the plan and with it masked, on the same instances, for the targets that
can react to the ego within the horizon, for those that cannot (dipa.eval.reaction), and
for those that reacted (realised_spread).

The bootstrap clusters are decisions: the branches of one decision share their history.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from dipa.data.batch import AgentBatch
from dipa.data.features import HISTORY_FEATURES
from dipa.data.instances import InstanceSet
from dipa.data.interaction import branch_decision
from dipa.eval.evaluation import Predictor, predict_targets
from dipa.eval.reaction import CAUSALITY_DEFINITION, cannot_react
from dipa.eval.summary import MetricsAccumulator, paired_differences
from dipa.prediction import GMMPrediction

GROUPS = ("can_react", "cannot_react", "reacted")
# a target whose realised final position the plans moved by more than this (realised_spread)
# reacted; most targets' final positions do not move at all with the plan
REACTED_M = 0.1
VARIANTS = ("plan_masked", "with_plan")      # the reference first: differences are with_plan - plan_masked


@dataclass
class PlanMasked:
    """`predictor` given no plan: every batch's ego marks removed."""

    predictor: Predictor

    def __post_init__(self) -> None:
        self.k, self.window = self.predictor.k, self.predictor.window

    def predict(self, batch: AgentBatch, targets_only: bool = False) -> GMMPrediction:
        return self.predictor.predict(replace(batch, ego=torch.zeros_like(batch.ego)), targets_only)


def planned_instances(instances: InstanceSet) -> tuple[InstanceSet, np.ndarray]:
    """The instances that give their target a plan whose every step is known, and [M] bool
    whether each target cannot react to it (dipa.eval.reaction.cannot_react, in the
    target's frame: the ego's last observed pose and its future as the path)."""
    ego = instances.ego & instances.agent_mask
    slot = ego.argmax(1)
    n = np.arange(len(instances))
    whole = instances.future_mask[n, slot].all(-1)
    keep = np.flatnonzero(ego[:, 1:].any(1) & ~ego[:, 0] & whole)
    sub, slot = instances.subset(keep), slot[keep]
    m = np.arange(len(sub))
    x, y, c, s, speed = (HISTORY_FEATURES.index(f) for f in ("x", "y", "cos_yaw", "sin_yaw", "speed"))
    last = sub.history[m, slot, -1].astype(np.float64)                                     # [M, F]
    target_speed = sub.history[:, 0, -1, speed].astype(np.float64)
    unable = np.array([cannot_react(sub.future[i, slot[i]].astype(np.float64), last[i, [x, y]],
                                    float(np.arctan2(last[i, s], last[i, c])), np.zeros((1, 2)), np.zeros(1),
                                    target_speed[i:i + 1])[0] for i in m], bool)
    return sub, unable


def _expected_positions(pred) -> np.ndarray:
    """[N, T, 2] the W_o-weighted mean position of each target prediction (m)."""
    return torch.einsum("nk,nktc->ntc", pred.weights, pred.mu).numpy()


def realised_spread(instances: InstanceSet, clusters: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """How far the plan moved what each target did: for each target seen at the same time in
    two or more branches of one decision (clusters [N]), the mean distance (m) of its
    realised final positions (world frame) from their mean over those branches. Returns the
    spread [G] of each such target and the instances' row [N] of it (-1 where the target's
    final position is unknown or it is in one branch only). A predictor that knew the plan
    could move its final position by about this much, no more, so it bounds what the plan
    buys in minFDE."""
    c, s = np.cos(instances.yaw), np.sin(instances.yaw)
    end = instances.future[:, 0, -1].astype(np.float64)
    world = instances.origin + np.stack([c * end[:, 0] - s * end[:, 1], s * end[:, 0] + c * end[:, 1]], -1)
    known = np.flatnonzero(instances.future_mask[:, 0, -1])
    keys = np.array([f"{d}|{f}|{t}" for d, f, t in zip(clusters[known], instances.frame[known],
                                                         instances.track_ids[known, 0])])
    _, key, size = np.unique(keys, return_inverse=True, return_counts=True)
    mean = np.stack([np.bincount(key, world[known, axis]) for axis in (0, 1)], -1) / size[:, None]
    off = np.hypot(*(world[known] - mean[key]).T)
    several = size >= 2
    row = np.full(len(instances), -1)
    row[known] = np.where(several[key], np.cumsum(several)[key] - 1, -1)
    return (np.bincount(key, off) / size)[several], row


def plan_experiment(instances: InstanceSet, predictor: Predictor, seed: int = 0) -> dict:
    """Per group (GROUPS: the targets that can react to the ego, those that cannot, and those
    that reacted, whose realised final position the plans moved by more than REACTED_M),
    the metrics of `predictor` with the plan and with it masked (VARIANTS) and their paired
    differences, and how far the plans moved each group's realised final positions
    (realised_spread); and the causality check: how far the plan moves the expected
    positions of the targets that cannot react, against those that can."""
    sub, unable = planned_instances(instances)
    clusters = np.array([branch_decision(str(s)) for s in sub.scene], dtype=object)
    spread, spread_row = realised_spread(sub, clusters)
    out: dict = {"instances": len(sub), "clusters": int(len(set(clusters))), "causality_definition":
                 CAUSALITY_DEFINITION, "groups": {}}
    moved = {}
    reacted, several = np.zeros(len(sub), bool), spread_row >= 0
    reacted[several] = spread[spread_row[several]] > REACTED_M
    for group, members in (("can_react", ~unable), ("cannot_react", unable), ("reacted", reacted)):
        index = np.flatnonzero(members)
        if len(index) == 0:
            out["groups"][group] = {"instances": 0}
            continue
        part = sub.subset(index)
        sums, predictions = {}, {}
        for variant in VARIANTS:
            acc = MetricsAccumulator()
            predictions[variant] = predict_targets(PlanMasked(predictor) if variant == "plan_masked" else predictor,
                                                   part)
            acc.add(predictions[variant], clusters[index])
            sums[variant] = acc
        rows = np.unique(spread_row[index][spread_row[index] >= 0])
        out["groups"][group] = {"instances": len(index),
                                "realised_spread_m": float(spread[rows].mean()) if len(rows) else None,
                                "targets_in_several_branches": int(len(rows)),
                                "targets_reacted": int((spread[rows] > REACTED_M).sum()),
                                **{v: acc.result(seed).to_json() for v, acc in sums.items()},
                                "paired": paired_differences({v: acc.sums for v, acc in sums.items()}, seed)}
        gap = _expected_positions(predictions["with_plan"]) - _expected_positions(predictions["plan_masked"])
        moved[group] = float(np.hypot(gap[..., 0], gap[..., 1]).mean())
    out["causality"] = {f"{g}_change_m": moved.get(g) for g in ("can_react", "cannot_react")} | {
        "ratio": (moved["cannot_react"] / moved["can_react"]
                  if moved.get("can_react") and moved.get("cannot_react") is not None else None)}
    return out


def plan_lines(result: dict) -> list[str]:
    """Readable lines of plan_experiment's result: minADE / minFDE with and without the plan
    per group, the relative change with its 95 % interval, and the causality check."""
    lines = [f"{result['instances']} targets given a plan, {result['clusters']} decisions (bootstrap clusters)"]
    for group in GROUPS:
        block = result["groups"][group]
        if not block["instances"]:
            lines.append(f"{group}: no targets")
            continue
        diff = block["paired"]["differences"]["with_plan"]
        parts = []
        for metric in ("minADE", "minFDE"):
            base, d = block["plan_masked"][metric], diff.get(metric)
            if d is None or base is None:
                continue
            lo, hi = d["ci95"] or (float("nan"), float("nan"))
            parts.append(f"{metric} {block['with_plan'][metric]:.3f} m with the plan vs {base:.3f} m masked "
                         f"({100 * d['difference'] / base:+.1f} %, 95 % interval {100 * lo / base:+.1f} to "
                         f"{100 * hi / base:+.1f} %)")
        if block["realised_spread_m"] is not None:
            parts.append(f"the plans move their realised final positions {block['realised_spread_m']:.3f} m "
                         f"(of {block['targets_in_several_branches']} targets in several branches, "
                         f"{block['targets_reacted']} by more than {REACTED_M:g} m)")
        lines.append(f"{group} ({block['instances']} targets): " + "; ".join(parts))
    c = result["causality"]
    if c["can_react_change_m"] is not None and c["cannot_react_change_m"] is not None:
        lines.append(f"causality check: the plan moves the expected positions of targets that cannot react "
                     f"{c['cannot_react_change_m']:.3f} m, of those that can {c['can_react_change_m']:.3f} m "
                     f"(ratio {c['ratio']:.2f})")
    return lines
