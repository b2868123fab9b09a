"""Train DiPA into a run directory: config.json, last.pt, best.pt, history.json; resumable.

The recipe around the paper's losses (docs/training.md): AdamW, a linear
warm-up then cosine decay of the learning rate, gradient-norm clipping, and an
exponential moving average (EMA) of the weights, which is what validation scores and what
checkpoints hold for prediction.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
from collections import deque
from dataclasses import asdict, dataclass, field, replace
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
from dipa.model.config import MFP_VARIANT, OFFROAD_LOSS_WEIGHT, DiPAConfig
from dipa.model.losses import LossTerms, batch_loss
from dipa.model.network import PLAN_PARAMETERS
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
    # max global gradient norm; 0 turns clipping off. At the norms the losses give (30-140
    # over the recipe's epochs) a norm of 10 rescales every step to 10, which with AdamW
    # weighs each step's direction alike; grad_clip_spike clips only spikes instead.
    grad_clip_norm: float = 10.0
    # > 0: clip at this multiple of the median norm of the last SPIKE_WINDOW steps, in
    # place of grad_clip_norm (the first step, with no norm before it, is not clipped)
    grad_clip_spike: float = 0.0
    ema_decay: float = 0.999             # 0: no averaging, checkpoints hold the raw weights
    bucket_batches: bool = False         # each batch in groups of similar agent counts (width_groups)
    # share of training instances whose lanes are masked, so that a map-aware model also
    # serves recordings without a map (ignored by a map-free model)
    lane_dropout: float = 0.2
    # weight of a map-aware DiPA network's off-road term (dipa.model.losses.offroad_loss);
    # 0 trains on the paper's loss alone
    offroad_weight: float = OFFROAD_LOSS_WEIGHT
    # an ego-conditioned model's share of training instances given no plan, so that it also
    # predicts without one (ignored by a model without plans)
    plan_dropout: float = 0.3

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
            ("--clip-spikes", self.grad_clip_spike, math.isfinite(self.grad_clip_spike)
             and (self.grad_clip_spike == 0 or self.grad_clip_spike >= 1), "0 (off) or at least 1"),
            ("EMA decay", self.ema_decay, 0 <= self.ema_decay < 1, "in [0, 1)"),
            ("--lane-dropout", self.lane_dropout, 0 <= self.lane_dropout <= 1, "in [0, 1]"),
            ("--plan-dropout", self.plan_dropout, 0 <= self.plan_dropout <= 1, "in [0, 1]"),
            ("--offroad-loss", self.offroad_weight, math.isfinite(self.offroad_weight) and self.offroad_weight >= 0,
             "0 (off) or more"),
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
    run = _Run(run_dir, model_cfg, train_cfg, config, runtime, data or {}, model, net, opt, average, group, device,
               BatchSampler(sources, train_cfg.batch_size, shares, train_cfg.steps_per_epoch), val,
               progress and main)
    start_epoch = _resume(run)
    if start_epoch >= train_cfg.epochs:
        if main:
            log.info("%s: already trained for %d epochs; nothing to do", run_dir, start_epoch)
        return run.history[-1]["val"] if run.history else {}
    if main:
        if start_epoch:
            log.info("%s: resuming after epoch %d", run_dir, start_epoch)
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(run_dir / "config.json", {**config, "runtime": runtime})
    if run.progress and len(val) < SMALL_VALIDATION:
        log.warning("note: %d validation instances rank epochs noisily; %d+ are advised "
                    "(e.g. a denser validation spec, ?hz=10)", len(val), SMALL_VALIDATION)
    # the heads' gradients turn denormal late in training, which slows every step (denormals.py)
    with denormals_flushed():
        for epoch in range(start_epoch, train_cfg.epochs):
            epoch_log = _train_epoch(run, epoch)
            if main:           # rank 0 validates and writes; the others wait for it
                _validate_and_checkpoint(run, epoch, epoch_log)
            if group is not None:
                group.barrier()
    return run.history[-1]["val"] if main else {}


@dataclass
class _Run:
    """What one training run's steps share: its settings, the network and its optimiser
    state, the data, and the history so far."""

    run_dir: Path
    model_cfg: DiPAConfig
    train_cfg: TrainConfig
    config: dict
    runtime: dict
    data: dict
    model: torch.nn.Module
    net: torch.nn.Module                  # the model, or its DDP wrapper under torchrun
    opt: torch.optim.Optimizer
    average: WeightAverage
    group: object | None                  # the process group under torchrun
    device: torch.device
    sampler: BatchSampler
    val: InstanceSet
    progress: bool
    history: list[dict] = field(default_factory=list)
    grad_norms: deque = field(default_factory=lambda: deque(maxlen=SPIKE_WINDOW))

    @property
    def best(self) -> float:
        return min((h["val"]["minFDE"] for h in self.history), default=float("inf"))


# how many recent steps' gradient norms the spike threshold's median is taken over
SPIKE_WINDOW = 100


def _resume(run: _Run) -> int:
    """The first epoch to train: after the last one run_dir/last.pt holds (its weights,
    average, optimiser state and history restored), or 0 for a new run."""
    last = run.run_dir / "last.pt"
    if not last.exists():
        return 0
    state = read_checkpoint(last)
    _check_same_run(run.run_dir, state.get("run_config", {}), run.config)
    run.model.load_state_dict(state["train_state"]["weights"])
    run.average.load_state_dict(state["train_state"]["average"])
    run.opt.load_state_dict(state["train_state"]["optimizer"])
    run.history = json.loads(state["history"])
    run.grad_norms.extend(state["train_state"].get("recent_grad_norms", []))
    return int(state["epoch"]) + 1


def clip_threshold(train_cfg: TrainConfig, recent_norms: deque) -> float:
    """The gradient norm a step is clipped to: the fixed grad_clip_norm, or with
    grad_clip_spike a multiple of the recent steps' median norm (inf: no clipping)."""
    if train_cfg.grad_clip_spike:
        return train_cfg.grad_clip_spike * float(np.median(recent_norms)) if recent_norms else math.inf
    return train_cfg.grad_clip_norm or math.inf


def _train_epoch(run: _Run, epoch: int) -> _EpochLog:
    """One epoch of optimiser steps on the sampler's batches."""
    cfg, group, sampler = run.train_cfg, run.group, run.sampler
    total_steps = len(sampler) * cfg.epochs
    run.model.train()
    bar = ProgressBar(sampler.epoch(cfg.seed, epoch), total=len(sampler), disable=None if run.progress else True,
                      desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="batch", leave=False)
    epoch_log = _EpochLog()
    for i, drawn in enumerate(bar):
        factor = learning_rate_factor(epoch * len(sampler) + i, total_steps, cfg.warmup_fraction,
                                      cfg.final_lr_fraction)
        for params in run.opt.param_groups:
            params["lr"] = cfg.learning_rate * factor
        part, weight = (drawn, 1.0) if group is None else group.share(drawn)
        if run.model_cfg.lanes and cfg.lane_dropout:
            part = drop_lanes(part, cfg.lane_dropout, np.random.default_rng([cfg.seed, epoch, i]))
        if run.model_cfg.plan:
            part = choose_egos(part, cfg.plan_dropout, np.random.default_rng([cfg.seed, epoch, i, 1]))
        run.opt.zero_grad()
        terms = backpropagate_batch(run.net, part, run.model_cfg, run.device, weight, cfg.bucket_batches,
                                    group is not None, cfg.offroad_weight)
        if group is not None:      # the global batch's loss terms, the same on every process
            terms = LossTerms(*group.mean(torch.stack([getattr(terms, name) for name in LossTerms.NAMES]) * weight))
        if not torch.isfinite(terms.total):
            raise UserInputError(f"{run.run_dir}: training loss became {terms.total.item()} at epoch {epoch + 1}, "
                                 f"batch {i + 1}; check the data for extreme values or lower --lr")
        threshold = clip_threshold(cfg, run.grad_norms)
        grad_norm = float(torch.nn.utils.clip_grad_norm_(run.model.parameters(), threshold))
        run.grad_norms.append(grad_norm)
        run.opt.step()
        run.average.update(run.model)
        epoch_log.add(terms, grad_norm, threshold)
        bar.set_postfix(loss=f"{epoch_log.mean('total'):.3f}")
    epoch_log.learning_rate = cfg.learning_rate * factor
    return epoch_log


def _validate_and_checkpoint(run: _Run, epoch: int, epoch_log: _EpochLog) -> None:
    """Score the averaged weights on the validation instances, append the epoch to the
    history, and write last.pt, best.pt (a new lowest minFDE) and history.json."""
    best = run.best
    val_metrics = summarise(predict_targets(DiPAPredictor(run.average.model, device=run.device), run.val))
    run.history.append({"epoch": epoch + 1, "train_loss": epoch_log.mean("total"), **epoch_log.summary(),
                        "learning_rate": epoch_log.learning_rate, "val": val_metrics.to_json()})
    extra = {"run_config": run.config, "epoch": epoch, "history": json.dumps(run.history),
             "provenance": {**run.runtime, "seed": run.train_cfg.seed, "data": run.data},
             "train_state": {"weights": run.model.state_dict(), "average": run.average.state_dict(),
                             "optimizer": run.opt.state_dict(), "recent_grad_norms": list(run.grad_norms)}}
    if val_metrics.min_fde < best:
        save_checkpoint(run.run_dir / "best.pt", run.average.model, **extra)
    save_checkpoint(run.run_dir / "last.pt", run.average.model, **extra)
    write_json_atomic(run.run_dir / "history.json", {"epochs": run.history, "val_instances": len(run.val)})
    if run.progress:
        last_s = max(val_metrics.nll)
        log.info(f"epoch {epoch + 1}/{run.train_cfg.epochs}: loss {epoch_log.mean('total'):.3f}  val minADE "
                 f"{val_metrics.min_ade:.3f} m  minFDE {val_metrics.min_fde:.3f} m  "
                 f"NLL@{last_s:.1f}s {val_metrics.nll[last_s]:.3f}")


def drop_lanes(part: InstanceSet, share: float, rng: np.random.Generator) -> InstanceSet:
    """The instances with every lane masked in a random `share` of them (all their agents)."""
    drop = rng.random(len(part)) < share
    return replace(part, lanes=np.where(drop[:, None, None], -1, part.lanes))


def choose_egos(part: InstanceSet, dropout: float, rng: np.random.Generator) -> InstanceSet:
    """The instances with the ego whose plan an ego-conditioned network reads: a branch's
    recorded ego where it is an agent other than the target, else an agent other than the
    target chosen at random among those with a whole recorded future (its realised future
    serves as the plan); no plan in a random `dropout` share of instances, or where no agent
    qualifies. A recorded ego given no plan keeps its future out of the loss (it is a plan
    it was held to, not how it drives); one that is the target stays marked, and gives no
    plan (dipa.model.network.plan_given)."""
    drop = rng.random(len(part)) < dropout
    ego, future_mask = part.ego.copy(), part.future_mask
    recorded = ego.any(1)
    unplanned = ego & (drop & ~ego[:, 0])[:, None]
    if unplanned.any():
        future_mask = future_mask & ~unplanned[..., None]
        ego &= ~unplanned
    whole = part.agent_mask & part.future_mask.all(-1)
    whole[:, 0] = False
    draw = np.where(whole, rng.random(whole.shape), -1.0)
    pick = ~recorded & ~drop & whole.any(1)
    ego[np.flatnonzero(pick), draw[pick].argmax(1)] = True
    return replace(part, ego=ego, future_mask=future_mask)


def make_optimizer(model: torch.nn.Module, train_cfg: TrainConfig) -> torch.optim.AdamW:
    """The recipe's AdamW for the model's parameters (on the device they are on), fused:
    one kernel updates every tensor, where the loop over DiPA's 28 tensors costs 8x more
    time, about 4 % of a training step at 10 agents on a 2-core CPU. It computes the same
    update up to float rounding."""
    return torch.optim.AdamW(model.parameters(), lr=train_cfg.learning_rate, weight_decay=train_cfg.weight_decay,
                             fused=True)


def backpropagate_batch(net: torch.nn.Module, part: InstanceSet, cfg: DiPAConfig, device: torch.device,
                        weight: float, by_width: bool, distributed: bool, offroad_weight: float = 0.0) -> LossTerms:
    """Backpropagate the batch's loss (times `weight`, this process's share under DDP; with
    `offroad_weight` times the off-road term, dipa.model.losses.offroad_loss) into the
    gradients, and return its loss terms. `by_width`: in groups of similar agent counts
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
            terms = batch_loss(net, collate(part, index).to(device), cfg, offroad_weight)
            loss = terms.total if share == 1.0 and weight == 1.0 else terms.total * (share * weight)
            loss.backward()
        parts.append((share, terms))
    return LossTerms(*(sum(share * getattr(terms, name).detach() for share, terms in parts)
                       for name in LossTerms.NAMES))


class _EpochLog:
    """Per-term loss means and gradient-norm statistics of one epoch, for history.json."""

    def __init__(self) -> None:
        self.terms: dict[str, list[float]] = {name: [] for name in LossTerms.NAMES}
        self.grad_norms: list[float] = []
        self.clipped = 0
        self.learning_rate = float("nan")      # at the epoch's last step

    def add(self, terms, grad_norm: float, threshold: float) -> None:
        for name, values in self.terms.items():
            values.append(float(getattr(terms, name).detach()))
        self.grad_norms.append(grad_norm)
        self.clipped += grad_norm > threshold

    def mean(self, name: str) -> float:
        return float(np.mean(self.terms[name])) if self.terms[name] else float("nan")

    def summary(self) -> dict:
        g = np.asarray(self.grad_norms)
        return {"loss_terms": {k: self.mean(k) for k in LossTerms.NAMES[1:]},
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
    if ours["plan"] and not theirs["plan"]:
        # a network without plans fine-tuned into one with them: the plan's layers start afresh
        weights = {**{k: v for k, v in model.state_dict().items() if k.startswith(PLAN_PARAMETERS)}, **weights}
    load_weights(model, weights, path)


# What runs written before a training option existed did, so that they still resume.
# (lane dropout: those runs were map-free, which ignores it whatever its value)
_BEFORE_OPTION_EXISTED = {"bucket_batches": False, "lane_dropout": TrainConfig.lane_dropout, "grad_clip_spike": 0.0,
                          "offroad_weight": 0.0, "plan_dropout": TrainConfig.plan_dropout}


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
