"""`dipa-sumo simulate`: predict in the SUMO loop and score against the realised futures."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from cosim.online_run import PredictorFailed, RunInterrupted, run_online
from cosim.simulation import SumoSimulation
from dipa.atomic_io import refuse_overwrite
from dipa.data.datasets import load_instances
from dipa.data.instances import WindowConfig
from dipa.data.specs import parse_spec
from dipa.errors import UserInputError
from dipa.predictors.registry import PREDICTOR_SCHEMES, load_predictor
from dipa.provenance import file_sha256
from dipa.seeding import seed_everything
from dipa_sumo.commands.compute import add_compute_options, apply_device, apply_threads
from dipa_sumo.shipped import SHIPPED_CV, with_shipped_model
from sumo_scenarios.catalog import get_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="co-simulate with SUMO, predicting and scoring online",
                       description="Simulate a scenario; every --predict-every seconds each predictor "
                                   "predicts every vehicle with a full history, and each prediction is "
                                   "scored once SUMO has realised its horizon.")
    p.add_argument("--scenario", required=True, help="scenario name (see `dipa-sumo scenarios`)")
    p.add_argument("--predictor", action="append", required=True,
                   help=f"repeatable, scored on the same instances: {' | '.join(PREDICTOR_SCHEMES)}")
    p.add_argument("--minutes", type=float, default=3.0, help="recorded minutes (after warm-up)")
    p.add_argument("--warmup", type=float, default=60.0, help="seconds simulated before recording")
    p.add_argument("--seed", type=int, default=0, help="seeds demand, SUMO, Python, numpy and torch")
    p.add_argument("--predict-every", type=float, default=1.0, help="seconds between predictions")
    p.add_argument("--fit", help="data spec the cv baseline fits its covariance growth on (default: the "
                                 "shipped fit on synthetic SUMO traffic, for a 3 s horizon)")
    p.add_argument("--out", type=Path, help="run directory (default: runs/SCENARIO_seedS)")
    p.add_argument("--overwrite", action="store_true", help="replace the results of an earlier run in --out")
    add_compute_options(p)
    p.add_argument("--conflicts", action="store_true",
                   help="also score each predictor's conflict risk for pairs of agents against the conflicts "
                        "SUMO realises: footprints within 0.5 m, and SUMO's surrogate-safety device (TTC < 1.5 s, "
                        "DRAC > 3.4 m/s^2, PET < 1.0 s); a conflicts block in online_metrics.json, conflicts.parquet")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> None:
    scenario = get_scenario(args.scenario)
    args.out = args.out or Path("runs") / f"{scenario.name}_seed{args.seed}"
    refuse_overwrite(args.out / "online_metrics.json", args.overwrite)
    if args.minutes <= 0 or args.predict_every <= 0:
        raise UserInputError("--minutes and --predict-every must be positive")
    seed_everything(args.seed)
    apply_threads(args)
    predictors, windows, sources = build_predictors(args.predictor, args.fit, apply_device(args))
    with SumoSimulation(scenario, args.minutes, warmup_s=args.warmup, ssm=args.conflicts) as sim:
        try:
            result = run_online(sim, predictors, windows, args.seed, args.out, args.predict_every,
                                predictor_sources=sources, conflicts=args.conflicts)
        except PredictorFailed as exc:
            raise UserInputError(f"{exc}; what was scored so far is in {args.out}") from None
        except RunInterrupted as exc:
            print(f"dipa-sumo simulate: {exc}; written to {args.out} (online_metrics.json run.stopped_early)",
                  file=sys.stderr)
            raise SystemExit(130) from None
    print_summary(result.metrics)
    spent = ", ".join(f"{name} {sec:.1f} s" for name, sec in result.predict_seconds.items())
    print(f"{result.steps} steps in {result.wall_seconds:.1f} s ({result.steps / result.wall_seconds:.0f} steps/s); "
          f"prediction took {spent}")
    print(f"wrote {args.out}/online_metrics.json, predictions.parquet and tracks/")


def build_predictors(specs: list[str], fit: str | None, device: torch.device | str = "cpu"
                     ) -> tuple[dict, WindowConfig, dict[str, dict]]:
    """Load the predictors under short labels; DiPA checkpoints fix the window lengths, which
    must agree. Also returns each label's full spec and file sha256, for the outputs."""
    from dipa.model.checkpoint import read_checkpoint

    labels = predictor_labels(specs)
    specs = [with_shipped_model(t) for t in specs]
    windows = set()
    for text in specs:
        if text.startswith("dipa:"):
            cfg = read_checkpoint(Path(text.partition(":")[2]))["config"]
            windows.add((cfg["history_frames"], cfg["future_frames"]))
    if len(windows) > 1:
        raise UserInputError(f"the DiPA checkpoints use different history/future lengths {sorted(windows)}")
    th, tf = windows.pop() if windows else (WindowConfig.history_frames, WindowConfig.future_frames)
    cfg = WindowConfig(history_frames=th, future_frames=tf)
    fit_on = load_instances(parse_spec(fit), cfg) if fit else None
    def spec_for(text: str) -> str:  # plain cv with nothing to fit on: the shipped parameters
        return f"cv:{SHIPPED_CV}" if text == "cv" and fit_on is None and tf == 30 else text

    predictors = {label: load_predictor(spec_for(text), th, tf, fit_on=fit_on, device=device)
                  for label, text in zip(labels, specs)}
    sources = {}
    for label, text in zip(labels, specs):
        file = Path(spec_for(text).partition(":")[2])
        sources[label] = {"spec": spec_for(text), "fit_on": fit, "sha256": file_sha256(file) if file.is_file() else None,
                          "k_n": getattr(predictors[label], "k_n", None)}
    return predictors, cfg, sources


def predictor_labels(specs: list[str]) -> list[str]:
    """Short names for outputs: `dipa` and `cv` for the shipped ones, else scheme:file-stem
    (scheme:folder/stem where two stems clash)."""
    def label(text: str, parents: int) -> str:
        scheme, _, rest = text.partition(":")
        if not rest:
            return scheme
        path = Path(rest)
        return f"{scheme}:" + "/".join([*path.parent.parts[len(path.parent.parts) - parents:], path.stem])

    for parents in range(0, 8):
        labels = [label(t, parents) for t in specs]
        if len(set(labels)) == len(labels):
            return labels
    return specs


def print_summary(metrics: dict) -> None:
    from dipa.conflict_scoring import conflict_line
    from dipa.evaluation import format_table

    scored = {k: v for k, v in metrics["predictors"].items()}
    if not scored:
        print("no prediction was scored: run longer than the horizon")
        return
    print(format_table(scored))
    for name, m in scored.items():
        print(f"{name}: {m['n_instances']} predictions scored, {m['n_censored']} censored")
    for name, c in metrics.get("conflicts", {}).items():
        if name != "definition":
            print(conflict_line(name, c))
