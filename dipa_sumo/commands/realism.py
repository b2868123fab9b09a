"""`dipa-sumo realism`: how close synthetic traffic moves to real traffic."""

from __future__ import annotations

import argparse
from pathlib import Path

from dipa.io.atomic import exclusive_output, refuse_overwrite, write_json_atomic
from dipa_sumo.commands import COMMANDS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("realism", help=COMMANDS["realism"],
                       description="Compare speed, accelerations, jerk, yaw rate and headway to the leader "
                                   "between real and synthetic tracks (1-Wasserstein per quantity; score = sum "
                                   "of distance / real standard deviation, lower is better) and check the "
                                   "exported motion for consistency. Writes realism.json and realism_ecdf.png.")
    p.add_argument("--real", action="append", required=True, help="real data spec, repeatable")
    p.add_argument("--synthetic", action="append", required=True, help="synthetic data spec, repeatable")
    p.add_argument("--out", type=Path, required=True, help="folder for realism.json and realism_ecdf.png")
    p.add_argument("--overwrite", action="store_true", help="replace an existing realism.json")
    p.set_defaults(run=run)



def run(args: argparse.Namespace) -> None:
    """One run at a time on an output (dipa.io.atomic.exclusive_output)."""
    with exclusive_output(args.out):
        _run(args)


def _run(args: argparse.Namespace) -> None:
    refuse_overwrite(args.out / "realism.json", args.overwrite)
    from dipa.data.specs import load_split_rows

    real, synthetic = load_split_rows(args.real), load_split_rows(args.synthetic)
    from analysis.plots import plot_realism  # after the data's checks: matplotlib
    from analysis.tables import realism_table
    from dipa.eval.realism import compare

    result = compare(real, synthetic)
    result.update(real=args.real, synthetic=args.synthetic)
    write_json_atomic(args.out / "realism.json", result)
    plot_realism(result, args.out / "realism_ecdf.png")
    print(realism_table(result))
    print(f"realism score {result['score']:.3f} (sum over {result['score_quantities']} quantities of "
          f"W1 / real std; lower is better); wrote {args.out}/realism.json and realism_ecdf.png")
