"""Does synthetic SUMO traffic help a model trained on real data?

Four recipes ("arms"), each trained with the same number of optimiser steps and over
several seeds, every model evaluated on the same real data:

- real only;
- a mix: each batch draws `mix_share` of its instances from the synthetic data;
- synthetic pre-training, then real fine-tuning: the synthetic-only model of the same seed
  is fine-tuned on real data for the same budget (so it sees as many real instances as
  real only, after its synthetic steps);
- synthetic only.

The synthetic-only run (the pre-trained model) may have a budget of its own
(`pretrain_steps`): synthetic steps are cheap, and every arm still sees the same number of
real instances.

Epochs are selected on the real validation set (best.pt); figures are reported on the
evaluation set (a separate real test split when given). Every run folder resumes.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dipa.data.batch import collate
from dipa.data.instances import InstanceSet
from dipa.evaluation import predict_targets
from dipa.metrics_summary import summarise
from dipa.model.checkpoint import load_model
from dipa.model.config import DiPAConfig
from dipa.model.predictor import DiPAPredictor
from dipa.predictors.constant_velocity import ConstantVelocity
from dipa.training.trainer import TrainConfig, train

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Arm:
    name: str
    slug: str                        # its run folders: runs/<slug>-<variant>-seed<N>
    synthetic_share: float | None    # of each batch; None: the plan's mix share
    pretrained: bool = False         # starts from the synthetic-only model of its seed


# Synthetic only comes first: it is the pre-trained model that fine-tuning starts from.
ARMS: tuple[Arm, ...] = (
    Arm("synthetic only", "synthetic_only", 1.0),
    Arm("real only", "real_only", 0.0),
    Arm("mix", "mix", None),
    Arm("pretrain + fine-tune", "pretrain_finetune", 0.0, pretrained=True),
)
CV_ROW = "cv (fitted on real)"
# Summary columns: key in the evaluate metrics, and the seconds for per-horizon ones.
SUMMARY_METRICS: tuple[str, ...] = ("minADE", "minFDE", "MR", "NLL@3.0")


@dataclass(frozen=True)
class AugmentationPlan:
    """What to train: the budget per arm (optimiser steps over `epochs`), the seeds, the
    synthetic share of the mix arm, and the training variants (DiPA and its ablations)."""

    budget_steps: int
    seeds: tuple[int, ...] = (0, 1, 2)
    mix_share: float = 0.5
    epochs: int = 5
    batch_size: int = 64
    variants: tuple[str, ...] = ("dipa",)
    pretrain_steps: int | None = None   # steps of the synthetic-only run; None: budget_steps


def source_shares(real: list[InstanceSet], synthetic_share: float) -> list[float]:
    """Per-source batch shares: the real share split among real sources by size, then synthetic."""
    total = sum(len(r) for r in real)
    return [(1.0 - synthetic_share) * len(r) / total for r in real] + [synthetic_share]


def run_augmentation(real: list[InstanceSet], synthetic: InstanceSet, val: InstanceSet, evaluation: InstanceSet,
                     out: Path, plan: AugmentationPlan, model_cfg: DiPAConfig, data: dict | None = None) -> list[dict]:
    """Train and evaluate every arm, variant and seed. Returns one row per run (arm,
    variant, seed, metrics on `evaluation`) and a cv reference row fitted on the real data.
    `data` (specs, file digests) is recorded in every run's config and checkpoints."""
    steps = max(1, plan.budget_steps // plan.epochs)
    cv = ConstantVelocity(evaluation.future.shape[2]).fit(collate(InstanceSet.concat(real)))
    rows = [{"arm": CV_ROW, "variant": "cv", "seed": None, "metrics": summarise(predict_targets(cv, evaluation)).to_json()}]
    sources = real + [synthetic]
    total = len(plan.variants) * len(plan.seeds) * len(ARMS)
    done = 0
    for variant in plan.variants:
        cfg = replace(model_cfg, variant=variant)
        for seed in plan.seeds:
            for arm in ARMS:
                done += 1
                arm_steps = max(1, plan.pretrain_steps // plan.epochs) if plan.pretrain_steps and arm is ARMS[0] else steps
                train_cfg = TrainConfig(epochs=plan.epochs, batch_size=plan.batch_size, seed=seed,
                                        steps_per_epoch=arm_steps)
                run_dir = out / "runs" / f"{arm.slug}-{variant}-seed{seed}"
                log.info("[%d/%d] %s, %s, seed %d: %d steps", done, total, arm.name, variant, seed,
                         plan.epochs * arm_steps)
                share = plan.mix_share if arm.synthetic_share is None else arm.synthetic_share
                init = out / "runs" / f"{ARMS[0].slug}-{variant}-seed{seed}" / "best.pt" if arm.pretrained else None
                train(run_dir, cfg, train_cfg, sources, val, shares=source_shares(real, share),
                      data={**(data or {}), "arm": arm.name}, init=init)
                model = DiPAPredictor(load_model(run_dir / "best.pt"))
                rows.append({"arm": arm.name, "variant": variant, "seed": seed, "synthetic_share": share,
                             "metrics": summarise(predict_targets(model, evaluation)).to_json()})
    return rows


def metric_value(metrics: dict, name: str) -> float:
    """One SUMMARY_METRICS value from evaluate metrics ('NLL@3.0' reads NLL at 3.0 s)."""
    key, _, seconds = name.partition("@")
    return float(metrics[key][seconds] if seconds else metrics[key])


def summarise_arms(rows: list[dict]) -> list[dict]:
    """Mean and sample standard deviation over seeds per (arm, variant):
    {"arm", "variant", "n_seeds", "mean": {metric: v}, "std": {metric: v}}."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["arm"], r["variant"]), []).append(r["metrics"])
    out = []
    for (arm, variant), ms in groups.items():
        values = {m: np.array([metric_value(x, m) for x in ms]) for m in SUMMARY_METRICS}
        out.append({"arm": arm, "variant": variant, "n_seeds": len(ms),
                    "mean": {m: float(v.mean()) for m, v in values.items()},
                    "std": {m: float(v.std(ddof=1)) if len(v) > 1 else 0.0 for m, v in values.items()}})
    return out


def summary_table(summary: list[dict], n_instances: int) -> str:
    """Markdown: one row per arm and variant, mean ± std over seeds, units in the header;
    the last column compares minFDE with real only (same variant): negative is better."""
    real_only = {s["variant"]: s["mean"]["minFDE"] for s in summary if s["arm"] == "real only"}
    head = ["arm", "variant", "seeds", "minADE (m)", "minFDE (m)", "MR (>2 m)", "NLL@3s (ln m^-2)",
            "minFDE vs real only"]
    lines = [f"Evaluated on {n_instances} real instances; mean ± std over seeds.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in summary:
        cells = [s["arm"], s["variant"], str(s["n_seeds"])]
        cells += [f"{s['mean'][m]:.3f} ± {s['std'][m]:.3f}" for m in SUMMARY_METRICS]
        base = real_only.get(s["variant"])
        cells.append(f"{100 * (s['mean']['minFDE'] / base - 1):+.1f} %" if base and s["arm"] != CV_ROW else "")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
