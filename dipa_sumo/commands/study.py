"""`dipa-sumo study`: simulate runs over scenarios x seeds, pooled with intervals."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from cosim.pool import BACKENDS
from dipa.errors import UserInputError
from dipa.io.atomic import exclusive_output
from dipa.predictors import PREDICTOR_SCHEMES
from dipa.predictors.specs import labelled_specs
from dipa.runtime.seeding import check_seed
from dipa_sumo.commands import COMMANDS
from dipa_sumo.commands.compute import check_workers
from dipa_sumo.commands.run_length import check_run_length
from sumo_scenarios.catalog import get_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help=COMMANDS["study"],
                       description="Run `simulate` for every scenario x seed with the same predictors (in parallel, "
                                   "resumable: a rerun does the runs not yet done), then pool them: metrics with 95 % "
                                   "cluster-bootstrap intervals (clusters: simulated minutes of each seed), paired "
                                   "differences from the first predictor, and a ranking, per scenario and pooled; "
                                   "OUT/study.md with its figures.")
    add_study_options(p, "seeds as a range and/or list: 0-7, 0,2,5 or 0-3,8",
                      "study folder: runs/, study_metrics.json, study.md")
    p.add_argument("--conflicts", action="store_true",
                   help="score conflict risk too (simulate --conflicts), pooled with intervals over seeds x minutes")
    p.set_defaults(run=run)


def add_study_options(p: argparse.ArgumentParser, seeds_help: str, out_help: str, seeds_default: str = "0-7") -> None:
    """The options of a study (and of the conflict experiment, which runs studies)."""
    p.add_argument("--scenario", action="append", required=True, help="repeatable (see `dipa-sumo scenarios`)")
    p.add_argument("--seeds", default=seeds_default, help=seeds_help)
    p.add_argument("--minutes", type=float, default=2.0, help="recorded minutes per run (after warm-up)")
    p.add_argument("--warmup", type=float, default=60.0, help="seconds simulated before recording")
    p.add_argument("--predict-every", type=float, default=1.0, help="seconds between predictions")
    p.add_argument("--predictor", action="append", required=True,
                   help=f"repeatable; the first is the reference of the paired differences: "
                        f"{' | '.join(PREDICTOR_SCHEMES)}")
    p.add_argument("--fit", help="data spec a plain cv fits its spreads on (default: the shipped parameters)")
    p.add_argument("--out", type=Path, required=True, help=out_help)
    p.add_argument("--workers", type=int, default=None,
                   help="runs at a time, each in a process of its own (default: one per usable core)")
    p.add_argument("--backend", choices=[b for b in BACKENDS if b != "sequential"], default="process",
                   help="where runs go with --workers > 1: local processes or a Ray cluster (whose nodes share --out)")
    p.add_argument("--threads", type=int, default=1, help="torch threads of each run (default: 1)")
    p.add_argument("--overwrite", action="store_true", help="rerun every run, and replace another plan's study")
    p.add_argument("--seed", type=int, default=0, help="seed of the intervals' bootstrap")


def parse_seeds(text: str) -> tuple[int, ...]:
    """'0-7' -> 0..7; '0,2,5'; '0-3,8'. One UserInputError for anything else."""
    seeds: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        lo, dash, hi = part.partition("-")
        try:
            values = range(int(lo), int(hi) + 1) if dash else [int(part)]
        except ValueError:
            raise UserInputError(f"--seeds {text!r}: {part!r} is not a seed or a range like 0-7") from None
        if dash and not values:
            raise UserInputError(f"--seeds {text!r}: the range {part!r} is empty")
        seeds += [check_seed(s, "--seeds") for s in values]
    if not seeds or len(set(seeds)) != len(seeds):
        raise UserInputError(f"--seeds {text!r}: give each seed once, at least one")
    return tuple(seeds)


def checked_study(args: argparse.Namespace) -> tuple[tuple[str, ...], tuple[int, ...], int]:
    """The scenarios, seeds and workers of a study's options, each mistake one line, the
    predictors loaded once (a spec that cannot load is one line now, not in every run's log)."""
    scenarios = tuple(get_scenario(name).name for name in args.scenario)
    if len(set(scenarios)) != len(scenarios):
        raise UserInputError("--scenario: a scenario is named twice; name each once")
    seeds = parse_seeds(args.seeds)
    check_run_length(args)
    check_seed(args.seed)
    labelled_specs(args.predictor)
    if not (math.isfinite(args.predict_every) and args.predict_every > 0):
        raise UserInputError(f"--predict-every {args.predict_every:g}: must be a positive number of seconds")
    from dipa.runtime.cpu import usable_cores

    workers = args.workers if args.workers is not None else max(1, usable_cores())
    check_workers(workers, args.backend)
    from dipa_sumo.commands.simulate import build_predictors

    build_predictors(args.predictor, args.fit)
    return scenarios, seeds, workers


def run(args: argparse.Namespace) -> None:
    scenarios, seeds, workers = checked_study(args)
    from analysis.study_report import write_study_report
    from cosim.study import StudyPlan, aggregate, run_study, study_pairs

    plan = StudyPlan(scenarios, seeds, args.minutes, tuple(args.predictor), args.warmup, args.predict_every, args.fit,
                     args.conflicts)
    with exclusive_output(args.out):
        failed = run_study(plan, args.out, workers, args.backend, args.overwrite, args.threads)
        metrics = aggregate(args.out, plan, args.seed)
        report = write_study_report(metrics, args.out, study_pairs(args.out, plan) if args.conflicts else None)
    print(f"{metrics['runs_done']} of {metrics['runs']} runs done; report: {report}")
    refuse_failed(failed)


def refuse_failed(failed: list[Path]) -> None:
    """One line for runs that failed, which a rerun of the same command retries."""
    if failed:
        raise UserInputError(f"{len(failed)} run(s) failed, e.g. {failed[0]} (see its simulate.log); rerun the same "
                             "command to retry them")
