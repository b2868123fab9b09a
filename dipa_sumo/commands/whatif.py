"""`dipa-sumo whatif`: an ego's candidate plans at decision points, predicted risk against
what SUMO realises when the ego is held to each plan."""

from __future__ import annotations

import argparse
from pathlib import Path

from dipa.errors import UserInputError
from dipa.io.atomic import exclusive_output, refuse_overwrite, write_json_atomic
from dipa.predictors import PREDICTOR_SCHEMES
from dipa.runtime.seeding import check_seed
from dipa_sumo.commands import COMMANDS
from dipa_sumo.commands.compute import add_compute_options, apply_device, apply_threads
from dipa_sumo.commands.run_length import add_force_option, check_run_length
from sumo_scenarios.catalog import get_scenario


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("whatif", help=COMMANDS["whatif"],
                       description="Simulate a scenario; at decision points (an ego approaching the junction) "
                                   "score each candidate plan (SUMO's own driving, stop, slow, keep speed, go "
                                   "at the limit) by its predicted conflict risk against the other agents' "
                                   "predicted mixtures, then rerun the same seed to the decision with the ego "
                                   "held to each plan and record the realised least footprint distance. With an "
                                   "ego-conditioned predictor (train --ego-plan) the others are predicted with "
                                   "each plan as the ego's, and without one. Writes whatif.json with each "
                                   "decision's candidates and the rank agreement, conditioned and unconditioned, "
                                   "with 95 % bootstrap intervals.")
    p.add_argument("--scenario", required=True, help="scenario name (see `dipa-sumo scenarios`)")
    p.add_argument("--seed", type=int, default=0, help="seeds demand, SUMO, Python, numpy and torch")
    p.add_argument("--predictor", default="dipa", help=f"predictor spec: {' | '.join(PREDICTOR_SCHEMES)}")
    p.add_argument("--ego", default="auto", help="SUMO id of the ego vehicle, or auto: each vehicle that "
                                                 "reaches a decision point in turn")
    p.add_argument("--decisions", type=int, default=5, help="decision points to query")
    p.add_argument("--minutes", type=float, default=3.0, help="longest simulated time searched (after warm-up)")
    p.add_argument("--warmup", type=float, default=60.0, help="seconds simulated before recording")
    add_force_option(p)
    add_compute_options(p)
    p.add_argument("--out", type=Path, required=True, help="output folder for whatif.json")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier whatif.json")
    p.set_defaults(run=run)



def run(args: argparse.Namespace) -> None:
    """One run at a time on an output (dipa.io.atomic.exclusive_output)."""
    with exclusive_output(args.out):
        _run(args)


def _run(args: argparse.Namespace) -> None:
    check_run_length(args)
    if args.decisions < 1:
        raise UserInputError(f"--decisions {args.decisions}: must be at least 1")
    check_seed(args.seed)
    scenario = get_scenario(args.scenario)
    refuse_overwrite(args.out / "whatif.json", args.overwrite)
    # after the checks: a mistake is refused before torch and libsumo load
    from cosim.memory_reuse import keep_freed_memory
    from cosim.simulation import SumoSimulation
    from cosim.whatif import WHATIF_DEFINITION, find_decisions, predicted_severity, score_decisions, summarise_whatif
    from dipa.data.tracks import FRAME_DT_S
    from dipa.eval.conflicts import DEFAULT_MARGIN_M
    from dipa.runtime.seeding import seed_everything
    from dipa_sumo.commands.simulate import build_predictors

    seed_everything(args.seed)
    apply_threads(args)
    keep_freed_memory()      # each plan's risk allocates and frees MB of samples
    predictors, window, sources = build_predictors([args.predictor], None, apply_device(args))
    (label, predictor), = predictors.items()
    ego = None if args.ego == "auto" else args.ego
    with SumoSimulation(scenario, args.minutes, warmup_s=args.warmup) as sim:
        decisions = find_decisions(sim, predictor, window, args.seed, args.decisions, ego)
        drove = set(sim.tracks()["track_id"]) if ego is not None and not decisions else set()
    if ego is not None and not decisions and ego not in drove:
        example = f" (for example {sorted(drove)[0]!r})" if drove else ""
        raise UserInputError(f"--ego {ego!r}: no vehicle of that id drove in {args.minutes:g} min of {scenario.name} "
                             f"(seed {args.seed}); give a SUMO vehicle id{example}, the sumo_id column of "
                             "simulate's tracks, or --ego auto")
    if not decisions:
        raise UserInputError(f"no decision point found in {args.minutes:g} min of {scenario.name}"
                             + (f" for vehicle {ego!r}" if ego else "") + "; run longer or pick another --ego")
    def said(n: int, d: dict, plans: int) -> None:
        print(f"[{n}/{len(decisions)}] ego {d['ego']} at t = {d['frame'] * FRAME_DT_S:.1f} s, "
              f"{float(d['speed'][d['ego_index']]):.1f} m/s: {plans} plans", flush=True)

    out = score_decisions(decisions, scenario, args.minutes, args.warmup, args.seed, window.future_frames,
                          on_decision=said)
    reads_plans = bool(getattr(predictor, "reads_plans", False))
    result = {"scenario": scenario.name, "seed": args.seed, "predictor": label, "predictor_source": sources[label],
              "reads_plans": reads_plans, "margin_m": DEFAULT_MARGIN_M,
              "horizon_s": window.future_frames * FRAME_DT_S, "definition": WHATIF_DEFINITION, "decisions": out,
              **summarise_whatif(out, args.seed)}
    write_json_atomic(args.out / "whatif.json", result)
    for d in out:
        best = min(d["candidates"], key=predicted_severity)     # the ranking's own tie-break
        print(f"ego {d['ego']}: safest predicted plan {best['plan']} (risk {best['predicted_risk']:.2f}); "
              f"rank agreement {_agreement(d['rank_agreement']['conditioned'])}")
    for kind in ("conditioned", "unconditioned"):
        ci = result["rank_agreement_ci95"][kind]
        print(f"mean rank agreement, {kind}: {_agreement(result['rank_agreement'][kind])}"
              + ("" if ci is None else f" [{ci[0]:.2f}, {ci[1]:.2f}]")
              + f" over {result['decisions_with_agreement'][kind]} decisions")
    if not reads_plans:
        print(f"note: {label} reads no plan, so its conditioned and unconditioned predictions are the same")
    if "causality" in result:
        c = result["causality"]
        print(f"causality check: predictions of agents that cannot react moved {c['cannot_react_change_m']:.3f} m, "
              f"of those that can {c['can_react_change_m']:.3f} m")
    print(f"wrote {args.out / 'whatif.json'}")


def _agreement(value: float | None) -> str:
    return "n/a (the plans' risks or outcomes all equal)" if value is None else f"{value:.2f}"
