"""`dipa-sumo train`: train DiPA (or an ablation) on one or more data specs."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from pathlib import Path

from dipa.errors import UserInputError
from dipa.io.atomic import exclusive_output
from dipa.model.config import OFFROAD_LOSS_WEIGHT, VARIANTS, DiPAConfig
from dipa_sumo.commands import COMMANDS
from dipa_sumo.commands.compute import add_compute_options, apply_device, apply_threads


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help=COMMANDS["train"],
                       description="Train DiPA on data specs, validating every epoch. Rerunning with the "
                                   "same --out resumes after the last completed epoch.")
    p.add_argument("--data", action="append", required=True, help="training data spec, repeatable")
    p.add_argument("--val", required=True, help="validation data spec")
    p.add_argument("--out", type=Path, required=True, help="run directory (config, checkpoints, history)")
    p.add_argument("--variant", choices=VARIANTS, default="dipa",
                   help="DiPA's training regime or one of its ablations, or mfp-general: the paper's MFP "
                        "baseline, with its neighbour grid on the lanes (default: dipa)")
    p.add_argument("--mix", action="append", default=[], metavar="SCHEME=SHARE",
                   help="share of each batch drawn from the sources of a scheme, e.g. sumo=0.5")
    p.add_argument("--epochs", type=int, default=10,
                   help="epochs to train; each validates and may keep a checkpoint")
    p.add_argument("--batch-size", type=int, default=64, help="instances per optimiser step")
    p.add_argument("--steps-per-epoch", type=int, default=None, metavar="N",
                   help="optimiser steps per epoch (a fixed budget; default: one pass over the data)")
    p.add_argument("--lr", type=float, default=1e-3, help="peak AdamW learning rate (warm-up, then cosine decay)")
    p.add_argument("--modes", type=int, default=None, help="K, number of mixture modes (default 6, or --init's)")
    p.add_argument("--hidden", type=int, default=None, help="width of the network (default 64, or --init's)")
    p.add_argument("--init", type=Path, default=None, metavar="CKPT",
                   help="start from this checkpoint's weights (e.g. pre-trained on synthetic data) and fine-tune")
    p.add_argument("--map", choices=("auto", "none"), default="auto",
                   help="auto: lane context from each recording's lanelet2 map wherever one is found (with "
                        "--init, as the checkpoint was trained); none: the paper's map-free network")
    p.add_argument("--lane-dropout", type=float, default=0.2, metavar="SHARE",
                   help="share of training instances whose lanes are masked, so that the model also serves "
                        "recordings without a map (default 0.2)")
    p.add_argument("--ego-plan", action="store_true",
                   help="ego-conditioned: the ego's planned future is an input to every other agent's encoding; "
                        "an intervention branch's held vehicle is the ego, elsewhere an agent's realised future "
                        "serves as the plan (docs/conflicts-whatif.md; with --init, also kept from a "
                        "checkpoint trained so)")
    p.add_argument("--plan-dropout", type=float, default=0.3, metavar="SHARE",
                   help="share of training instances an ego-conditioned model is given no plan, so that it also "
                        "predicts without one (default 0.3)")
    p.add_argument("--offroad-loss", type=float, default=OFFROAD_LOSS_WEIGHT, metavar="WEIGHT",
                   help="weight of a map-aware network's off-road term: the weight its modes whose mean paths "
                        "leave the lanes it is given by more than 0.5 m carry, where those lanes are known "
                        f"(docs/maps.md); 0 trains on the paper's loss alone (default {OFFROAD_LOSS_WEIGHT:g})")
    p.add_argument("--bucket", action="store_true",
                   help="compute each random batch in groups of similar agent counts, each padded to its own "
                        "widest instance, instead of padding the whole batch to its widest (about 2x faster: "
                        "time follows the real neighbour count); the same gradients up to float rounding, so "
                        "off by default only because the shipped model was trained without it")
    p.add_argument("--clip-spikes", type=float, default=0.0, metavar="K",
                   help="clip only gradient spikes, at K times the median norm of the last 100 steps, in place "
                        "of the recipe's fixed norm of 10, which rescales nearly every step (docs/training.md)")
    p.add_argument("--seed", type=int, default=0, help="seeds Python, numpy, torch and batch sampling")
    add_compute_options(p)
    p.set_defaults(run=run)



def run(args: argparse.Namespace) -> None:
    """One run at a time on an output (dipa.io.atomic.exclusive_output)."""
    with exclusive_output(args.out) if os.environ.get("RANK", "0") == "0" else contextlib.nullcontext():
        _run(args)


def _run(args: argparse.Namespace) -> None:
    from dipa.data.datasets import load_instances, store_instances
    from dipa.data.specs import parse_spec

    specs = [parse_spec(t) for t in args.data]
    val_spec = parse_spec(args.val)
    # after the specs' check: a mistyped one is refused before torch loads
    from dipa.io.provenance import file_digests
    from dipa.model.checkpoint import checkpoint_parts
    from dipa.training.diagnostics import overconfidence_note
    from dipa.training.sampling import mix_shares
    from dipa.training.trainer import TrainConfig, train

    apply_threads(args)
    device = apply_device(args)
    train_cfg = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, learning_rate=args.lr,
                            seed=args.seed, steps_per_epoch=args.steps_per_epoch, bucket_batches=args.bucket,
                            lane_dropout=args.lane_dropout, grad_clip_spike=args.clip_spikes,
                            offroad_weight=args.offroad_loss, plan_dropout=args.plan_dropout)
    # training data memory-mapped from the cache (built once per data and windowing), read a
    # batch at a time: a dataset of millions of instances trains in bounded memory
    sources = [store_instances(s) for s in specs]
    val = load_instances(val_spec)
    shapes = {s.frames for s in sources + [val]}
    if len(shapes) > 1:
        raise UserInputError(f"data specs window to different history/future lengths {sorted(shapes)}; "
                             "train on sources of one kind (INTERACTION and SUMO share 1 s / 3 s)")
    (th, tf), = shapes
    shares = mix_shares(args.mix, [s.scheme for s in specs])
    sizes = checkpoint_parts(args.init)[0] if args.init else DiPAConfig()
    with_lanes = sum(int(s.has_lanes.sum()) for s in sources)
    if args.map == "none":
        lanes = False
    else:
        lanes = sizes.lanes if args.init else with_lanes > 0
    model_cfg = DiPAConfig(history_frames=th, future_frames=tf, modes=_or(args.modes, sizes.modes),
                           hidden=_or(args.hidden, sizes.hidden), variant=args.variant, lanes=lanes,
                           plan=args.ego_plan or bool(args.init and sizes.plan))
    main = os.environ.get("RANK", "0") == "0"     # under torchrun only the first process reports
    if main:
        total = sum(map(len, sources))
        if args.map == "auto" and not args.init and not lanes:
            print("note: no training recording has a lanelet2 map; training map-free, as with --map none")
        kind = ("map-aware" if lanes else "map-free") + (", ego-conditioned" if model_cfg.plan else "")
        print(f"training {kind} {args.variant} on {total} instances ({with_lanes} with lanes), "
              f"validating on {len(val)}")
    train(args.out, model_cfg, train_cfg, sources, val, shares=shares, init=args.init, device=device,
          data={"train": [str(s) for s in specs], "val": str(val_spec),
                "files": file_digests(_data_files(specs + [val_spec]))})
    if main:
        if note := overconfidence_note(json.loads((args.out / "history.json").read_text())["epochs"]):
            print(note)
        print(f"checkpoints in {args.out} (best.pt, last.pt)")


def _data_files(specs: list) -> list[Path]:
    """Every track file the specs read, and the maps their lanes came from."""
    from dipa.data.datasets import recording_maps

    files = []
    for spec in specs:
        tracks = spec.source.files(spec.path)
        files += tracks + sorted(set(recording_maps(spec, tracks).values()))
    return list(dict.fromkeys(files))


def _or(value: int | None, default: int) -> int:
    return default if value is None else value
