"""`dipa-sumo demo`: the main job. Simulates the default roundabout with the shipped DiPA
model and the constant-velocity baseline scored online side by side, then writes the report."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dipa.io.atomic import exclusive_output, refuse_overwrite
from dipa.runtime.seeding import check_seed
from dipa_sumo.commands import COMMANDS
from dipa_sumo.commands.run_length import add_force_option, check_run_length
from sumo_scenarios.catalog import get_scenario

DEFAULT_SCENARIO = "roundabout_1lane"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help=COMMANDS["demo"],
                       description="Simulate the default roundabout with the shipped DiPA checkpoint (trained "
                                   "on synthetic SUMO traffic only) and the constant-velocity baseline, score "
                                   "both online on the same instances, and write a report with plots.")
    p.add_argument("--out", type=Path, default=Path("dipa-sumo-demo"), help="output folder (default: %(default)s)")
    p.add_argument("--scenario", default=DEFAULT_SCENARIO, help="scenario (default: %(default)s)")
    p.add_argument("--minutes", type=float, default=3.0, help="simulated minutes after warm-up (default: 3)")
    p.add_argument("--seed", type=int, default=100, help="seed (default 100: not a seed the model was trained on)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier demo in --out")
    add_force_option(p)
    p.set_defaults(run=run)



def run(args: argparse.Namespace) -> None:
    """One run at a time on an output (dipa.io.atomic.exclusive_output)."""
    with exclusive_output(args.out):
        _run(args)


def _run(args: argparse.Namespace) -> None:
    check_run_length(args)
    check_seed(args.seed)
    get_scenario(args.scenario)     # an unknown name is refused before the work's imports
    from analysis.report import build_report

    run_dir, report_dir = args.out / "run", args.out / "report"
    if not args.overwrite and _same_demo_done(run_dir, args):
        # deterministic: the same settings would write the same files again
        report = report_dir / "report.md"
        if not report.is_file():
            report = build_report([run_dir], report_dir)
        print(f"{args.out} already holds this demo (same scenario, minutes and seed); report: {report}")
        return
    refuse_overwrite(report_dir / "report.md", args.overwrite)
    refuse_overwrite(run_dir / "online_metrics.json", args.overwrite)
    from cosim.memory_reuse import keep_freed_memory
    from cosim.online_run import run_online
    from cosim.simulation import SumoSimulation
    from dipa.runtime.seeding import seed_everything
    from dipa_sumo.commands.compute import ONLINE_THREADS, apply_threads
    from dipa_sumo.commands.simulate import build_predictors, print_summary

    seed_everything(args.seed)
    apply_threads(args, default=ONLINE_THREADS)    # $DIPA_SUMO_THREADS, else the online loop's
    keep_freed_memory()
    # bare names: the shipped DiPA checkpoint and the shipped fitted cv parameters
    predictors, window, sources = build_predictors(["dipa", "cv"], None)
    print(f"simulating {args.scenario} for {args.minutes:g} min (seed {args.seed}) with the shipped DiPA and cv")
    with SumoSimulation(args.scenario, args.minutes) as sim:
        result = run_online(sim, predictors, window, args.seed, run_dir, predictor_sources=sources)
    print_summary(result.metrics)
    report = build_report([run_dir], report_dir)
    print(f"report: {report}")


def _same_demo_done(run_dir: Path, args: argparse.Namespace) -> bool:
    try:
        run = json.loads((run_dir / "online_metrics.json").read_text())["run"]
    except (OSError, ValueError, KeyError):
        return False
    return (run.get("scenario"), run.get("seed"), run.get("minutes")) == (
        get_scenario(args.scenario).name, args.seed, args.minutes)
