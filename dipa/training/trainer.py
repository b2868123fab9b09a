"""Train DiPA into a run directory: config.json, last.pt, best.pt, history.json; resumable.

The recipe around the paper's losses (see README, "Training recipe"): AdamW, a linear
warm-up then cosine decay of the learning rate, gradient-norm clipping, and an
exponential moving average (EMA) of the weights, which is what validation scores and what
checkpoints hold for prediction.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel

from dipa.data.batch import collate
from dipa.data.instance_store import InstanceStore
from dipa.data.instances import InstanceSet
from dipa.errors import UserInputError
from dipa.eval.evaluation import predict_targets
from dipa.eval.summary import summarise
from dipa.io.atomic import write_json_atomic
from dipa.io.provenance import code_commit, file_sha256
from dipa.model.build import build_network
from dipa.model.checkpoint import checkpoint_parts, load_weights, read_checkpoint, save_checkpoint
from dipa.model.config import MFP_VARIANT, DiPAConfig
from dipa.model.losses import LossTerms, batch_loss
from dipa.model.predictor import DiPAPredictor
from dipa.runtime.progress import ProgressBar
from dipa.runtime.seeding import SEED_MAX, seed_everything
from dipa.training.denormals import denormals_flushed
from dipa.training.distributed import process_group
from dipa.training.memory import check_batch_fits
from dipa.training.sampling import BatchSampler, loss_agents, width_groups
from dipa.training.schedule import WeightAverage, learning_rate_factor

log = logging.getLogger(__name__)

# Fewer validation instances than this rank epochs by noise more than by quality.
SMALL_VALIDATION = 500


@dataclass(frozen=True)
class TrainConfig:
    """One training run; the defaults are the shipped recipe."""

    epochs: int = 10
    batch_size: int = 64
    learning_rate: float = 1e-3
    seed: int = 0
    steps_per_epoch: int | None = None   # None: one pass over the data
    weight_decay: float = 1e-4           # AdamW, decoupled
    warmup_fraction: float = 0.05        # of all steps, linear from 0
    final_lr_fraction: float = 0.05      # the cosine decay ends at this share of learning_rate
    grad_clip_norm: float = 10.0         # max global gradient norm; 0 turns clipping off
    ema_decay: float = 0.999             # 0: no averaging, checkpoints hold the raw weights
    bucket_batches: bool = False         # each batch in groups of similar agent counts (width_groups)
    # share of training instances whose lanes are masked, so that a map-aware model also
    # serves recordings without a map (ignored by a map-free model)
    lane_dropout: float = 0.2

    def __post_init__(self) -> None:
        checks = [
            ("--epochs", self.epochs, self.epochs >= 1, "at least 1"),
            ("--batch-size", self.batch_size, self.batch_size >= 1, "at least 1"),
            ("--lr", self.learning_rate, math.isfinite(self.learning_rate) and self.learning_rate > 0, "positive"),
            ("steps per epoch", self.steps_per_epoch, self.steps_per_epoch is None or self.steps_per_epoch >= 1,
             "at least 1"),
            ("weight decay", self.weight_decay, math.isfinite(self.weight_decay) and self.weight_decay >= 0,
             "0 or more"),
            ("warm-up fraction", self.warmup_fraction, 0 <= self.warmup_fraction < 1, "in [0, 1)"),
            ("final learning-rate fraction", self.final_lr_fraction, 0 <= self.final_lr_fraction <= 1, "in [0, 1]"),
            ("gradient clip norm", self.grad_clip_norm, math.isfinite(self.grad_clip_norm) and self.grad_clip_norm >= 0,
             "0 or more"),
            ("EMA decay", self.ema_decay, 0 <= self.ema_decay < 1, "in [0, 1)"),
            ("--lane-dropout", self.lane_dropout, 0 <= self.lane_dropout <= 1, "in [0, 1]"),
            ("--seed", self.seed, 0 <= self.seed <= SEED_MAX, f"a whole number from 0 to {SEED_MAX}"),
        ]
        for name, value, ok, want in checks:
            if not ok:
                raise UserInputError(f"training {name} {value}: must be {want}")


def train(run_dir: Path, model_cfg: DiPAConfig, train_cfg: TrainConfig, sources: list[InstanceSet | InstanceStore],
          val: InstanceSet, shares: list[float] | None = None, data: dict | None = None,
          progress: bool = True, init: Path | None = None, device: torch.device | str = "cpu") -> dict:
    """Train, validating the averaged weights each epoch; resumes from run_dir/last.pt when
    its config matches (the learning-rate schedule spans all epochs, so a longer run is a
    new run). `init`: a checkpoint whose weights the run starts from (pre-training, then
    fine-tuning); its network sizes must match `model_cfg`. `device`: where the network
    trains (checkpoints load on any device).

    The best checkpoint is the epoch with the lowest validation minFDE. Returns the last
    epoch's validation metrics.
    """
    config = {"model": model_cfg.to_dict(), "train": asdict(train_cfg), "data": data or {}, "mix": shares,
              "init": None if init is None else {"path": str(init), "sha256": file_sha256(init)}}
    check_batch_fits(model_cfg, train_cfg.batch_size, max(s.width for s in sources))
    device = torch.device(device)
    group = process_group(device)          # several processes under torchrun, else None
    if group is not None:
        device = group.device
    main = group is None or group.is_main
    runtime = {"threads": torch.get_num_threads(), "torch": str(torch.__version__), "commit": code_commit(),
               "device": str(device), "processes": 1 if group is None else group.world}
    seed_everything(train_cfg.seed)
    model = build_network(model_cfg)
    if init is not None:
        _load_initial_weights(model, init)
    model.to(device)
    net = model if group is None else DistributedDataParallel(model)
    opt = make_optimizer(model, train_cfg)
    average = WeightAverage(model, train_cfg.ema_decay)
    history: list[dict] = []
    start_epoch = 0
    last = run_dir / "last.pt"
    if last.exists():
        state = read_checkpoint(last)
        _check_same_run(run_dir, state.get("run_config", {}), config)
        model.load_state_dict(state["train_state"]["weights"])
        average.load_state_dict(state["train_state"]["average"])
        opt.load_state_dict(state["train_state"]["optimizer"])
        history = json.loads(state["history"])
        start_epoch = int(state["epoch"]) + 1
        if start_epoch >= train_cfg.epochs:
            if main:
                log.info("%s: already trained for %d epochs; nothing to do", run_dir, start_epoch)
            return history[-1]["val"] if history else {}
        if main:
            log.info("%s: resuming after epoch %d", run_dir, start_epoch)
    progress = progress and main
    if main:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(run_dir / "config.json", {**config, "runtime": runtime})
    if progress and len(val) < SMALL_VALIDATION:
        log.warning("note: %d validation instances rank epochs noisily; %d+ are advised "
                    "(e.g. a denser validation spec, ?hz=10)", len(val), SMALL_VALIDATION)
    sampler = BatchSampler(sources, train_cfg.batch_size, shares, train_cfg.steps_per_epoch)
    total_steps = len(sampler) * train_cfg.epochs
    best = min((h["val"]["minFDE"] for h in history), default=float("inf"))
    # the heads' gradients turn denormal late in training, which slows every step (denormals.py)
    with denormals_flushed():
        for epoch in range(start_epoch, train_cfg.epochs):
            model.train()
            bar = ProgressBar(sampler.epoch(train_cfg.seed, epoch), total=len(sampler),
                              disable=None if progress else True, desc=f"epoch {epoch + 1}/{train_cfg.epochs}",
                              unit="batch", leave=False)
            epoch_log = _EpochLog()
            for i, drawn in enumerate(bar):
                factor = learning_rate_factor(epoch * len(sampler) + i, total_steps, train_cfg.warmup_fraction,
                                              train_cfg.final_lr_fraction)
                for params in opt.param_groups:
                    params["lr"] = train_cfg.learning_rate * factor
                part, weight = (drawn, 1.0) if group is None else group.share(drawn)
                if model_cfg.lanes and train_cfg.lane_dropout:
                    part = drop_lanes(part, train_cfg.lane_dropout, np.random.default_rng([train_cfg.seed, epoch, i]))
                opt.zero_grad()
                terms = backpropagate_batch(net, part, model_cfg, device, weight, train_cfg.bucket_batches,
                                            group is not None)
                if group is not None:      # the global batch's loss terms, the same on every process
                    terms = LossTerms(*group.mean(torch.stack(
                        [terms.total, terms.spatial, terms.mse, terms.dist]) * weight))
                if not torch.isfinite(terms.total):
                    raise UserInputError(f"{run_dir}: training loss became {terms.total.item()} at epoch {epoch + 1}, "
                                         f"batch {i + 1}; check the data for extreme values or lower --lr")
                grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), train_cfg.grad_clip_norm or math.inf)
                opt.step()
                average.update(model)
                epoch_log.add(terms, float(grad_norm), train_cfg.grad_clip_norm)
                bar.set_postfix(loss=f"{epoch_log.mean('total'):.3f}")
            if not main:           # rank 0 validates and writes; the others wait for it
                group.barrier()
                continue
            val_metrics = summarise(predict_targets(DiPAPredictor(average.model, device=device), val))
            history.append({"epoch": epoch + 1, "train_loss": epoch_log.mean("total"), **epoch_log.summary(),
                            "learning_rate": train_cfg.learning_rate * factor, "val": val_metrics.to_json()})
            extra = {"run_config": config, "epoch": epoch, "history": json.dumps(history),
                     "provenance": {**runtime, "seed": train_cfg.seed, "data": data or {}},
                     "train_state": {"weights": model.state_dict(), "average": average.state_dict(),
                                     "optimizer": opt.state_dict()}}
            if val_metrics.min_fde < best:
                best = val_metrics.min_fde
                save_checkpoint(run_dir / "best.pt", average.model, **extra)
            save_checkpoint(last, average.model, **extra)
            write_json_atomic(run_dir / "history.json", {"epochs": history, "val_instances": len(val)})
            if progress:
                last_s = max(val_metrics.nll)
                log.info(f"epoch {epoch + 1}/{train_cfg.epochs}: loss {epoch_log.mean('total'):.3f}  val minADE "
                         f"{val_metrics.min_ade:.3f} m  minFDE {val_metrics.min_fde:.3f} m  "
                         f"NLL@{last_s:.1f}s {val_metrics.nll[last_s]:.3f}")
            if group is not None:
                group.barrier()
    return history[-1]["val"] if main else {}


def drop_lanes(part: InstanceSet, share: float, rng: np.random.Generator) -> InstanceSet:
    """The instances with every lane masked in a random `share` of them (all their agents)."""
    drop = rng.random(len(part)) < share
    return replace(part, lanes=np.where(drop[:, None, None], -1, part.lanes))


def make_optimizer(model: torch.nn.Module, train_cfg: TrainConfig) -> torch.optim.AdamW:
    """The recipe's AdamW for the model's parameters (on the device they are on), fused:
    one kernel updates every tensor, where the loop over DiPA's 28 tensors costs 8x more
    time, about 4 % of a training step at 10 agents on a 2-core CPU. It computes the same
    update up to float rounding."""
    return torch.optim.AdamW(model.parameters(), lr=train_cfg.learning_rate, weight_decay=train_cfg.weight_decay,
                             fused=True)


def backpropagate_batch(net: torch.nn.Module, part: InstanceSet, cfg: DiPAConfig, device: torch.device,
                        weight: float, by_width: bool, distributed: bool) -> LossTerms:
    """Backpropagate the batch's loss (times `weight`, this process's share under DDP) into
    the gradients, and return its loss terms. `by_width`: in groups of similar agent counts
    (width_groups), each group's loss weighted by its share of the batch's loss agents, so
    that the gradients are the whole batch's, each group padded only to its own widest
    instance. Under DDP the gradients are all-reduced once, with the last group."""
    groups = width_groups(part) if by_width else [None]
    agents = loss_agents(part)
    total = max(int(agents.sum()), 1)
    parts: list[tuple[float, LossTerms]] = []
    for n, index in enumerate(groups):
        share = 1.0 if index is None else int(agents[index].sum()) / total
        quiet = distributed and n < len(groups) - 1
        with net.no_sync() if quiet else contextlib.nullcontext():
            terms = batch_loss(net, collate(part, index).to(device), cfg)
            loss = terms.total if share == 1.0 and weight == 1.0 else terms.total * (share * weight)
            loss.backward()
        parts.append((share, terms))
    return LossTerms(*(sum(share * getattr(terms, name).detach() for share, terms in parts)
                       for name in ("total", "spatial", "mse", "dist")))


class _EpochLog:
    """Per-term loss means and gradient-norm statistics of one epoch, for history.json."""

    def __init__(self) -> None:
        self.terms: dict[str, list[float]] = {"total": [], "spatial": [], "mse": [], "dist": []}
        self.grad_norms: list[float] = []
        self.clipped = 0

    def add(self, terms, grad_norm: float, clip: float) -> None:
        for name, values in self.terms.items():
            values.append(float(getattr(terms, name).detach()))
        self.grad_norms.append(grad_norm)
        self.clipped += bool(clip) and grad_norm > clip

    def mean(self, name: str) -> float:
        return float(np.mean(self.terms[name])) if self.terms[name] else float("nan")

    def summary(self) -> dict:
        g = np.asarray(self.grad_norms)
        return {"loss_terms": {k: self.mean(k) for k in ("spatial", "mse", "dist")},
                "grad_norm": {"median": float(np.median(g)), "max": float(g.max())},
                "clipped_fraction": self.clipped / max(len(g), 1)}


def _load_initial_weights(model: torch.nn.Module, path: Path) -> None:
    config, weights = checkpoint_parts(path)
    sizes = ("history_frames", "future_frames", "history_features", "attribute_features", "modes", "hidden", "lanes")
    theirs, ours = config.to_dict(), model.cfg.to_dict()
    differ = [f"{k} {theirs[k]} vs {ours[k]}" for k in sizes if theirs[k] != ours[k]]
    if (theirs["variant"] == MFP_VARIANT) != (ours["variant"] == MFP_VARIANT):     # another network altogether
        differ.insert(0, f"variant {theirs['variant']} vs {ours['variant']}")
    if differ:
        raise UserInputError(f"--init {path}: its network differs from this run's ({', '.join(differ)}); "
                             "fine-tune with the same --variant network, --modes, --hidden, --map and windowing")
    load_weights(model, weights, path)


# What runs written before a training option existed did, so that they still resume.
# (lane dropout: those runs were map-free, which ignores it whatever its value)
_BEFORE_OPTION_EXISTED = {"bucket_batches": False, "lane_dropout": TrainConfig.lane_dropout}


def _check_same_run(run_dir: Path, stored: dict, current: dict) -> None:
    for part in ("model", "train", "data", "mix", "init"):
        a, b = stored.get(part), current.get(part)
        if part == "train" and a is not None:
            a = {**_BEFORE_OPTION_EXISTED, **a}
        if part == "init" and a is not None and b is not None:
            # the same initial weights wherever their file now lies: a run folder moved or
            # copied with its pre-training still resumes
            a, b = a.get("sha256"), b.get("sha256")
        if a != b:
            raise UserInputError(f"{run_dir} holds a run with another {part} config ({a} vs {b}); "
                                 "choose a new --out to start a different run")
