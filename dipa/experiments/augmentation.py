"""Does synthetic SUMO traffic help a model trained on real data? Train with one budget and
seed on real only, synthetic only, and real + synthetic at several synthetic shares of each
batch, then evaluate every model on the same real validation set."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dipa.data.instances import InstanceSet
from dipa.evaluation import predict_targets, summarise
from dipa.model.checkpoint import load_model
from dipa.model.config import DiPAConfig
from dipa.model.predictor import DiPAPredictor
from dipa.data.batch import collate
from dipa.predictors.constant_velocity import ConstantVelocity
from dipa.training.trainer import TrainConfig, train

DEFAULT_SHARES = (0.0, 0.25, 0.5, 0.75, 1.0)


@dataclass
class Arm:
    name: str
    synthetic_share: float


def arms(shares: tuple[float, ...] = DEFAULT_SHARES) -> list[Arm]:
    def name(s: float) -> str:
        return "real only" if s == 0 else "synthetic only" if s == 1 else f"real + {s:.0%} synthetic"
    return [Arm(name(s), s) for s in shares]


def source_shares(real: list[InstanceSet], synthetic_share: float) -> list[float]:
    """Per-source batch shares: the real share split among real sources by size, then synthetic."""
    total = sum(len(r) for r in real)
    return [(1.0 - synthetic_share) * len(r) / total for r in real] + [synthetic_share]


def run_augmentation(real: list[InstanceSet], synthetic: InstanceSet, val: InstanceSet, out: Path,
                     budget_steps: int, seed: int, model_cfg: DiPAConfig, epochs: int = 5,
                     shares: tuple[float, ...] = DEFAULT_SHARES, batch_size: int = 64) -> list[dict]:
    """Train and evaluate every arm; each arm's run folder resumes if interrupted.

    Returns one row per arm (and a cv reference fitted on the real training data) with the
    evaluate metrics on `val`, computed from each arm's last checkpoint.
    """
    train_cfg = TrainConfig(epochs=epochs, batch_size=batch_size, seed=seed,
                            steps_per_epoch=max(1, budget_steps // epochs))
    cv = ConstantVelocity(val.future.shape[2]).fit(collate(InstanceSet.concat(real)))
    rows = [{"arm": "cv (fitted on real)", "synthetic_share": None, "metrics": summarise(predict_targets(cv, val))}]
    for arm in arms(shares):
        run_dir = out / "runs" / arm.name.replace(" ", "_").replace("%", "pct").replace("+", "plus")
        print(f"{arm.name}: training {train_cfg.epochs * train_cfg.steps_per_epoch} steps")
        train(run_dir, model_cfg, train_cfg, real + [synthetic], val, shares=source_shares(real, arm.synthetic_share),
              data={"arm": arm.name})
        model = DiPAPredictor(load_model(run_dir / "last.pt"))
        rows.append({"arm": arm.name, "synthetic_share": arm.synthetic_share,
                     "metrics": summarise(predict_targets(model, val))})
    return rows
