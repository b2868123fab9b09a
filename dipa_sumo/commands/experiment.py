"""`dipa-sumo experiment NAME`: experiments that train and measure, written to an out folder."""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

from dipa.atomic_io import refuse_overwrite, write_json_atomic, write_text_atomic
from dipa.model.config import VARIANTS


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
    fork.set_defaults(run=run_toy_fork)


def run_toy_fork(args: argparse.Namespace) -> None:
    from dipa.experiments.toy_fork import LEFT_SHARE, run_fork

    refuse_overwrite(args.out / "results.json", args.overwrite)
    outcomes = [run_fork(v, args.out / "runs" / v, epochs=args.epochs, seed=args.seed) for v in VARIANTS]
    lines = ["| variant | min ADE to left branch (m) | min ADE to right branch (m) | W_o on left modes "
             f"(data: {LEFT_SHARE}) |", "|---|---|---|---|"]
    lines += [f"| {o.variant} | {o.left_ade_m:.2f} | {o.right_ade_m:.2f} | {o.left_mass:.2f} |" for o in outcomes]
    table = "\n".join(lines)
    write_json_atomic(args.out / "results.json", {"outcomes": [asdict(o) for o in outcomes],
                                                  "epochs": args.epochs, "seed": args.seed})
    write_text_atomic(args.out / "table.md", table + "\n")
    print(table)
