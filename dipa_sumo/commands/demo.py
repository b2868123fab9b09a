"""`dipa-sumo demo`: the main job. Simulates the default roundabout with the shipped DiPA
model and the constant-velocity baseline scored online side by side, then writes the report."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.online_run import run_online
from cosim.simulation import SumoSimulation
from dipa.atomic_io import refuse_overwrite
from dipa.seeding import seed_everything
from dipa_sumo.commands.simulate import build_predictors, print_summary

DEFAULT_SCENARIO = "roundabout_1lane"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the main job: shipped DiPA vs cv, scored online in SUMO, with a report",
                       description="Simulate the default roundabout with the shipped DiPA checkpoint (trained "
                                   "on synthetic SUMO traffic only) and the constant-velocity baseline, score "
                                   "both online on the same instances, and write a report with plots.")
    p.add_argument("--out", type=Path, default=Path("dipa-sumo-demo"), help="output folder (default: %(default)s)")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="scenario (default: %(default)s)")
    p.add_argument("--minutes", type=float, default=3.0, help="simulated minutes after warm-up (default: 3)")
    p.add_argument("--seed", type=int, default=100, help="seed (default 100: not a seed the model was trained on)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier demo in --out")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> None:
    from analysis.report import build_report

    run_dir, report_dir = args.out / "run", args.out / "report"
    refuse_overwrite(report_dir / "report.md", args.overwrite)
    refuse_overwrite(run_dir / "online_metrics.json", args.overwrite)
    seed_everything(args.seed)
    # bare names: the shipped DiPA checkpoint and the shipped fitted cv parameters
    predictors, window = build_predictors(["dipa", "cv"], None)
    print(f"simulating {args.scenario} for {args.minutes:g} min (seed {args.seed}) with the shipped DiPA and cv")
    with SumoSimulation(args.scenario, args.minutes) as sim:
        result = run_online(sim, predictors, window, args.seed, run_dir)
    print_summary(result.metrics)
    report = build_report([run_dir], report_dir)
    print(f"report: {report}")
