"""Train DiPA into a run directory: config.json, last.pt, best.pt, history.json; resumable."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tqdm import tqdm

from dipa.atomic_io import write_json_atomic
from dipa.data.batch import collate
from dipa.data.instances import InstanceSet
from dipa.errors import UserInputError
from dipa.evaluation import predict_targets, summarise
from dipa.model.checkpoint import read_checkpoint, save_checkpoint
from dipa.model.config import DiPAConfig
from dipa.model.losses import dipa_loss
from dipa.model.network import DiPA
from dipa.model.predictor import DiPAPredictor
from dipa.seeding import seed_everything
from dipa.training.sampling import BatchSampler


@dataclass(frozen=True)
class TrainConfig:
    epochs: int = 10
    batch_size: int = 64
    learning_rate: float = 1e-3
    seed: int = 0
    steps_per_epoch: int | None = None   # None: one pass over the data


def train(run_dir: Path, model_cfg: DiPAConfig, train_cfg: TrainConfig, sources: list[InstanceSet],
          val: InstanceSet, shares: list[float] | None = None, data: dict | None = None,
          progress: bool = True) -> dict:
    """Train, validating each epoch; resumes from run_dir/last.pt when its config matches.

    The best checkpoint is the epoch with the lowest validation minFDE. Returns the last
    epoch's validation metrics.
    """
    config = {"model": model_cfg.to_dict(), "train": asdict(train_cfg), "data": data or {}, "mix": shares}
    seed_everything(train_cfg.seed)
    model = DiPA(model_cfg)
    opt = torch.optim.Adam(model.parameters(), lr=train_cfg.learning_rate)
    history: list[dict] = []
    start_epoch = 0
    last = run_dir / "last.pt"
    if last.exists():
        state = read_checkpoint(last)
        _check_same_run(run_dir, state["run_config"], config)
        model.load_state_dict(state["state_dict"])
        opt.load_state_dict(state["optimizer"])
        history = json.loads(state["history"])
        start_epoch = int(state["epoch"]) + 1
        if start_epoch >= train_cfg.epochs:
            print(f"{run_dir}: already trained for {start_epoch} epochs; nothing to do")
            return history[-1]["val"] if history else {}
        print(f"{run_dir}: resuming after epoch {start_epoch}")
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(run_dir / "config.json", config)
    sampler = BatchSampler(sources, train_cfg.batch_size, shares, train_cfg.steps_per_epoch)
    best = min((h["val"]["minFDE"] for h in history), default=float("inf"))
    for epoch in range(start_epoch, train_cfg.epochs):
        model.train()
        bar = tqdm(sampler.epoch(train_cfg.seed, epoch), total=len(sampler), disable=not progress,
                   desc=f"epoch {epoch + 1}/{train_cfg.epochs}", unit="batch", leave=False)
        total, n = 0.0, 0
        for part in bar:
            batch = collate(part)
            terms = dipa_loss(model(batch), batch.future, batch.future_mask, model_cfg)
            opt.zero_grad()
            terms.total.backward()
            opt.step()
            total, n = total + terms.total.item(), n + 1
            bar.set_postfix(loss=f"{total / n:.3f}")
        val_metrics = summarise(predict_targets(DiPAPredictor(model), val))
        history.append({"epoch": epoch + 1, "train_loss": total / max(n, 1), "val": val_metrics})
        extra = {"run_config": config, "epoch": epoch, "history": json.dumps(history),
                 "optimizer": opt.state_dict()}
        if val_metrics["minFDE"] < best:
            best = val_metrics["minFDE"]
            save_checkpoint(run_dir / "best.pt", model, **extra)
        save_checkpoint(last, model, **extra)
        write_json_atomic(run_dir / "history.json", {"epochs": history})
        if progress:
            print(f"epoch {epoch + 1}/{train_cfg.epochs}: loss {total / max(n, 1):.3f}  val minADE "
                  f"{val_metrics['minADE']:.3f} m  minFDE {val_metrics['minFDE']:.3f} m  "
                  f"NLL@{list(val_metrics['NLL'])[-1]}s {list(val_metrics['NLL'].values())[-1]:.3f}")
    return history[-1]["val"]


def _check_same_run(run_dir: Path, stored: dict, current: dict) -> None:
    for part in ("model", "train", "data", "mix"):
        a, b = stored.get(part), current.get(part)
        if part == "train":  # more epochs may be asked for on resume
            a = {k: v for k, v in (a or {}).items() if k != "epochs"}
            b = {k: v for k, v in (b or {}).items() if k != "epochs"}
        if a != b:
            raise UserInputError(f"{run_dir} holds a run with another {part} config ({a} vs {b}); "
                                 "choose a new --out to start a different run")
