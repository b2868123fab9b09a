"""`dipa-sumo simulate`: predict in the SUMO loop and score against the realised futures."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from dipa.errors import UserInputError
from dipa.io.atomic import exclusive_output, refuse_overwrite
from dipa.predictors import PREDICTOR_SCHEMES
from dipa.predictors.specs import labelled_specs
from dipa.runtime.seeding import check_seed
from dipa_sumo.commands import COMMANDS
from dipa_sumo.commands.compute import ONLINE_THREADS, add_compute_options, apply_device, apply_threads
from dipa_sumo.commands.run_length import add_force_option, check_run_length
from dipa_sumo.shipped import SHIPPED_CV, with_shipped_model
from sumo_scenarios.catalog import get_scenario

if TYPE_CHECKING:
    import torch

    from dipa.data.instances import WindowConfig


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help=COMMANDS["simulate"],
                       description="Simulate a scenario; every --predict-every seconds each predictor "
                                   "predicts every vehicle with a full history, and each prediction is "
                                   "scored once SUMO has realised its horizon.")
    p.add_argument("--scenario", required=True, help="scenario name (see `dipa-sumo scenarios`)")
    p.add_argument("--predictor", action="append", required=True,
                   help=f"repeatable, scored on the same instances (the first is the reference of the paired "
                        f"differences): {' | '.join(PREDICTOR_SCHEMES)}")
    p.add_argument("--minutes", type=float, default=3.0, help="recorded minutes (after warm-up)")
    p.add_argument("--warmup", type=float, default=60.0, help="seconds simulated before recording")
    p.add_argument("--seed", type=int, default=0, help="seeds demand, SUMO, Python, numpy and torch")
    p.add_argument("--predict-every", type=float, default=1.0, help="seconds between predictions")
    p.add_argument("--fit", help="data spec the cv baseline fits its covariance growth on (default: the "
                                 "shipped fit on synthetic SUMO traffic, for a 3 s horizon)")
    p.add_argument("--out", type=Path, help="run directory (default: runs/SCENARIO_seedS)")
    p.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")
    add_compute_options(p, threads_default=f"{ONLINE_THREADS}, as the online loop's scenes are too small to share")
    add_force_option(p)
    p.add_argument("--in-process", action="store_true",
                   help="predict and score in the simulation's process (default: in a second process beside "
                        "it, so that SUMO steps while the predictors work, where that can be forked: on Linux, "
                        "with two cores or more, on the CPU and with one torch thread)")
    p.add_argument("--conflicts", action="store_true",
                   help="also score each predictor's conflict risk for pairs of agents against the conflicts "
                        "SUMO realises: footprints within 0.5 m, and SUMO's surrogate-safety device (TTC < 1.5 s, "
                        "DRAC > 3.4 m/s^2, PET < 1.0 s); a conflicts block in online_metrics.json, conflicts.parquet")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> None:
    scenario = get_scenario(args.scenario)
    args.out = args.out or Path("runs") / f"{scenario.name}_seed{args.seed}"
    refuse_overwrite(args.out / "online_metrics.json", args.overwrite)
    check_run_length(args)
    check_seed(args.seed)
    labelled_specs(args.predictor)
    if not (math.isfinite(args.predict_every) and args.predict_every > 0):
        raise UserInputError(f"--predict-every {args.predict_every:g}: must be a positive number of seconds")
    # after the checks: a mistake is refused before torch and libsumo load
    from cosim.interrupts import terminated
    from cosim.memory_reuse import keep_freed_memory
    from cosim.online_run import PredictorFailed, RunInterrupted, run_online
    from cosim.prediction_worker import WorkerDied
    from cosim.simulation import SumoSimulation
    from dipa.runtime.seeding import seed_everything

    seed_everything(args.seed)
    apply_threads(args, default=ONLINE_THREADS)
    keep_freed_memory()
    predictors, windows, sources = build_predictors(args.predictor, args.fit, apply_device(args))
    with exclusive_output(args.out), SumoSimulation(scenario, args.minutes, warmup_s=args.warmup,
                                                    ssm=args.conflicts) as sim:
        try:
            result = run_online(sim, predictors, windows, args.seed, args.out, args.predict_every,
                                predictor_sources=sources, conflicts=args.conflicts,
                                worker=False if args.in_process else None)
        except PredictorFailed as exc:
            raise UserInputError(f"{exc}; what was scored so far is in {args.out}") from None
        except WorkerDied as exc:
            if exc.worker_traceback is not None:    # a fault of the code, not of the machine: its traceback
                raise
            raise UserInputError(str(exc)) from None
        except RunInterrupted as exc:
            print(f"dipa-sumo simulate: {exc}; written to {args.out} (online_metrics.json run.stopped_early)",
                  file=sys.stderr)
            raise SystemExit(143 if terminated() else 130) from None
    print_summary(result.metrics)
    spent = ", ".join(f"{name} {sec:.1f} s" for name, sec in result.predict_seconds.items())
    print(f"{result.steps} steps in {result.wall_seconds:.1f} s ({result.steps / result.wall_seconds:.0f} steps/s); "
          f"prediction took {spent}, the bridge {result.bridge_seconds:.1f} s, scoring {result.scoring_seconds:.1f} s"
          + (" (in a second process, while SUMO stepped)" if result.worker else ""))
    written = ["online_metrics.json", "predictions.parquet", *(["conflicts.parquet"] if args.conflicts else [])]
    print(f"wrote {args.out}/{', '.join(written)} and tracks/")


def build_predictors(specs: list[str], fit: str | None, device: torch.device | str = "cpu"
                     ) -> tuple[dict, WindowConfig, dict[str, dict]]:
    """The command line's predictors under short labels, the window they share, and what
    the outputs record of each: a bare `dipa` is the shipped model, and a plain `cv`
    without --fit the shipped cv parameters; LABEL=SPEC labels a predictor itself."""
    from dipa.predictors.registry import load_predictors

    loaded = load_predictors({label: with_shipped_model(spec) for label, spec in labelled_specs(specs).items()}, fit,
                             device, plain_cv=str(SHIPPED_CV))
    return loaded.predictors, loaded.window.windowing(), loaded.sources


def print_summary(metrics: dict) -> None:
    from dipa.eval.conflict_scoring import conflict_line
    from dipa.eval.summary import MetricsSummary, format_paired, format_table

    scored = metrics["predictors"]
    if not scored:
        print("no prediction was scored: run longer than the horizon")
        return
    print(format_table({k: MetricsSummary.from_json(v) for k, v in scored.items()}))
    if "paired" in metrics:
        print(format_paired(metrics["paired"]))
    for name, m in scored.items():
        print(f"{name}: {m['n_instances']} predictions scored, {m['n_censored']} censored")
    for name, c in metrics.get("conflicts", {}).items():
        if name != "definition":
            print(conflict_line(name, c))
