"""`dipa-sumo experiment NAME`: experiments that train and measure, written to an out folder."""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

from dipa.atomic_io import refuse_overwrite, write_json_atomic, write_text_atomic
from dipa.model.config import VARIANTS
from dipa_sumo.commands.threads import add_threads_option, apply_threads


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="run an experiment (toy-fork, augmentation)")
    exp = p.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    fork = exp.add_parser("toy-fork", help="paper Fig. 3: modes and weights on a 70/30 fork, every variant",
                          description="Train every training variant on a toy fork where 70 %% of agents "
                                      "go left, and report mode coverage and W_o mass per branch.")
    fork.add_argument("--out", type=Path, required=True, help="folder for results.json and table.md")
    fork.add_argument("--epochs", type=int, default=40)
    fork.add_argument("--seed", type=int, default=0)
    fork.add_argument("--overwrite", action="store_true", help="replace an existing results.json")
    add_threads_option(fork)
    fork.set_defaults(run=run_toy_fork)
    aug = exp.add_parser("augmentation", help="real only vs synthetic only vs mixes, evaluated on real data",
                         description="Train DiPA with one budget and seed on real data only, synthetic data "
                                     "only, and real + synthetic at several shares of each batch; evaluate each "
                                     "on the real validation set; write results.json, table.md and a plot.")
    aug.add_argument("--real", action="append", required=True, help="real training data spec, repeatable")
    aug.add_argument("--val", required=True, help="real validation data spec")
    aug.add_argument("--synthetic", action="append", required=True, help="synthetic data spec, repeatable")
    aug.add_argument("--out", type=Path, required=True)
    aug.add_argument("--budget", type=int, default=2000, help="training steps per arm (batches of 64)")
    aug.add_argument("--shares", default="0,0.25,0.5,0.75,1", help="synthetic shares to train, comma-separated")
    aug.add_argument("--seed", type=int, default=0)
    aug.add_argument("--overwrite", action="store_true", help="replace an existing results.json")
    add_threads_option(aug)
    aug.set_defaults(run=run_augmentation_cmd)


def run_toy_fork(args: argparse.Namespace) -> None:
    from dipa.experiments.toy_fork import LEFT_SHARE, run_fork

    refuse_overwrite(args.out / "results.json", args.overwrite)
    threads = apply_threads(args)
    outcomes = []
    for i, variant in enumerate(VARIANTS):
        print(f"[{i + 1}/{len(VARIANTS)}] training {variant} on the fork ({args.epochs} epochs)", flush=True)
        outcomes.append(run_fork(variant, args.out / "runs" / variant, epochs=args.epochs, seed=args.seed))
    lines = ["| variant | min ADE to left branch (m) | min ADE to right branch (m) | W_o on left modes "
             f"| test agents going left (nominal {LEFT_SHARE}) |", "|---|---|---|---|---|"]
    lines += [f"| {o.variant} | {o.left_ade_m:.2f} | {o.right_ade_m:.2f} | {o.left_mass:.2f} | "
              f"{o.data_left_share:.2f} |" for o in outcomes]
    table = "\n".join(lines)
    write_json_atomic(args.out / "results.json", {"outcomes": [asdict(o) for o in outcomes],
                                                  "epochs": args.epochs, "seed": args.seed, "threads": threads})
    write_text_atomic(args.out / "table.md", table + "\n")
    print(table)


def run_augmentation_cmd(args: argparse.Namespace) -> None:
    from analysis.plots import plot_augmentation
    from dipa.data.datasets import load_instances
    from dipa.data.instances import InstanceSet
    from dipa.data.specs import parse_spec
    from dipa.errors import UserInputError
    from dipa.evaluation import format_table
    from dipa.experiments.augmentation import run_augmentation
    from dipa.model.config import DiPAConfig

    refuse_overwrite(args.out / "results.json", args.overwrite)
    apply_threads(args)
    try:
        shares = tuple(float(s) for s in args.shares.split(","))
    except ValueError:
        shares = ()
    if not shares or not all(0.0 <= s <= 1.0 for s in shares):
        raise UserInputError(f"--shares {args.shares!r}: expected comma-separated shares in [0, 1]")
    real = [load_instances(parse_spec(t)) for t in args.real]
    synthetic = InstanceSet.concat([load_instances(parse_spec(t)) for t in args.synthetic])
    val = load_instances(parse_spec(args.val))
    windows = {(i.history.shape[2], i.future.shape[2]) for i in real + [synthetic, val]}
    if len(windows) > 1:
        raise UserInputError(f"real, synthetic and validation data window differently {sorted(windows)}")
    (th, tf), = windows
    print(f"real {sum(map(len, real))} instances, synthetic {len(synthetic)}, validation {len(val)}")
    rows = run_augmentation(real, synthetic, val, args.out, args.budget, args.seed,
                            DiPAConfig(history_frames=th, future_frames=tf), shares=shares)
    table = format_table({r["arm"]: r["metrics"] for r in rows})
    write_json_atomic(args.out / "results.json", {"rows": rows, "budget_steps": args.budget, "seed": args.seed,
                                                  "real": args.real, "synthetic": args.synthetic, "val": args.val,
                                                  "table_md": table})
    write_text_atomic(args.out / "table.md", table + "\n")
    plot_augmentation(rows, args.out / "augmentation.png")
    print(table)
    print(f"wrote {args.out}/results.json, table.md and augmentation.png")
