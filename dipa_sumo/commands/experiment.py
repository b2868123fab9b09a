"""`dipa-sumo experiment NAME`: experiments that train and measure, written to an out folder."""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import asdict, replace
from pathlib import Path

from dipa.data.time_blocks import FOLDS
from dipa.errors import UserInputError
from dipa.experiments.arms import ARM_SLUGS, MAP_SUFFIX
from dipa.io.atomic import exclusive_output, refuse_overwrite, write_json_atomic, write_text_atomic
from dipa.model.config import OFFROAD_LOSS_WEIGHT, VARIANTS
from dipa_sumo.commands import COMMANDS
from dipa_sumo.commands.compute import ENV as THREADS_ENV
from dipa_sumo.commands.compute import add_compute_options, apply_device, apply_threads, usable_cores
from dipa_sumo.commands.study import add_study_options, checked_study, refuse_failed

# realised conflicts per scenario that make a figure on hundreds of positives, not a handful
DEFAULT_CONFLICT_TARGET = 300


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help=COMMANDS["experiment"])
    exp = p.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    fork = exp.add_parser("toy-fork", help="paper Fig. 3: modes and weights on a 70/30 fork, every variant",
                          description="Train every training variant on a toy fork where 70 % of agents "
                                      "go left, and report mode coverage and W_o mass per branch.")
    fork.add_argument("--out", type=Path, required=True, help="folder for results.json and table.md")
    fork.add_argument("--epochs", type=int, default=40)
    fork.add_argument("--seed", type=int, default=0)
    fork.add_argument("--overwrite", action="store_true", help="replace an existing results.json")
    add_compute_options(fork, device=False)
    fork.set_defaults(run=run_toy_fork)
    aug = exp.add_parser("augmentation", help="real only vs mix vs pre-train + fine-tune vs synthetic only",
                         description="Train DiPA with the same step budget on real data only, a real + "
                                     "synthetic mix, synthetic pre-training then real fine-tuning, and "
                                     "synthetic only, over several seeds; select epochs on the real validation "
                                     "set and report mean ± std on the real evaluation set (--test, else --val). "
                                     "Writes results.json, table.md and augmentation.png; resumable.")
    _augmentation_options(aug)
    aug.set_defaults(run=run_augmentation_cmd)
    paper = exp.add_parser("paper-tables", help="the paper's INTERACTION tables in form: DiPA, its training "
                                                "ablations and MFP-general, map-free and map-aware, pre-trained on "
                                                "SUMO then fine-tuned",
                           description="The augmentation experiment's synthetic-only and pretrain + fine-tune arms "
                                       "for every training variant (MFP-general included), map-free and map-aware "
                                       "(+map), cross-validated "
                                       "over the time-block folds; paper_table.md holds predRMS and NLL at 1, 2 and "
                                       "3 s, minADE6, minFDE6, MR6 and the off-road rate, mean ± std, and which of "
                                       "the paper's relations hold. Resumable; each run as in `augmentation`.")
    _augmentation_options(paper)
    paper.set_defaults(run=run_augmentation_cmd, arms="synthetic_only,pretrain_finetune", folds="0,1,2,3,4",
                       variants=",".join(v + m for m in ("", MAP_SUFFIX) for v in VARIANTS))


    plans = exp.add_parser("plans", help="an ego-conditioned predictor on intervention branches, with the ego's "
                                         "plan and with it masked",
                           description="Predict every target that an intervention branch gives a plan (the held ego "
                                       "among its agents; data from `generate --interventions`) with the plan and "
                                       "with it masked, on the same instances; report minADE, minFDE, MR and NLL of "
                                       "both and their paired differences (95 % bootstrap intervals over decisions) "
                                       "for targets that can react to the ego within the horizon, for those that "
                                       "cannot, and for those that did (the plans moved their realised final "
                                       "positions by more than 0.1 m); how far the plan moves each group's "
                                       "predictions, and how far the plans moved what it did. Writes plans.json.")
    plans.add_argument("--data", required=True, help="data spec of held-out branches, e.g. sumo:data/int_test")
    plans.add_argument("--predictor", required=True, help="an ego-conditioned predictor, e.g. dipa:RUN/best.pt "
                                                          "(trained with train --ego-plan)")
    plans.add_argument("--out", type=Path, required=True, help="folder for plans.json")
    plans.add_argument("--seed", type=int, default=0, help="seed for the bootstrap, Python, numpy and torch")
    plans.add_argument("--overwrite", action="store_true", help="replace an existing plans.json")
    add_compute_options(plans)
    plans.set_defaults(run=run_plans_cmd)

    conflicts = exp.add_parser("conflicts", help="conflict risk scored on seeds added until every scenario has "
                                                 "enough realised conflicts",
                               description="Run `study --conflicts` a batch of seeds at a time (in parallel, "
                                           "resumable) until every scenario holds --target realised conflicts or "
                                           "--seeds run out; then Brier, ROC AUC, AUPRC and ECE per predictor and "
                                           "scenario, against the realised footprint conflicts and SUMO's SSM "
                                           "conflicts, with 95 % intervals over seeds x minutes and the counts of "
                                           "positives. Writes OUT/conflict_experiment.json, OUT/conflicts.md, and each "
                                           "scenario's study in OUT/SCENARIO/ (study_metrics.json, study.md with "
                                           "its figures).")
    add_study_options(conflicts, "the seeds it may use, in the order it adds them: 0-63, 0,2,5 or 0-3,8",
                      "experiment folder: conflict_experiment.json, conflicts.md, a study per scenario",
                      seeds_default="0-63")
    conflicts.add_argument("--target", type=int, default=DEFAULT_CONFLICT_TARGET,
                           help="realised conflicts each scenario needs before it stops")
    conflicts.add_argument("--batch", type=int, default=None,
                           help="seeds added per round (default: twice the workers)")
    conflicts.set_defaults(run=run_conflicts_cmd)


def run_conflicts_cmd(args: argparse.Namespace) -> None:
    scenarios, seeds, workers = checked_study(args)
    batch = args.batch if args.batch is not None else 2 * workers
    from analysis.study_report import write_conflict_experiment_report, write_study_report
    from cosim.conflict_experiment import RESULT_FILE, run_conflict_experiment
    from cosim.study import StudyPlan, study_pairs

    plan = StudyPlan(scenarios, seeds, args.minutes, tuple(args.predictor), args.warmup, args.predict_every, args.fit,
                     conflicts=True)

    def said(entry: dict) -> None:
        counts = ", ".join(f"{s} {n} ({entry['seeds'][s]} seeds)" for s, n in entry["realised"].items())
        print(f"realised conflicts: {counts}; target {args.target}", flush=True)

    with exclusive_output(args.out):
        result, metrics = run_conflict_experiment(plan, args.out, args.target, batch, workers, args.backend,
                                                  args.overwrite, args.threads, args.seed, said)
        for scenario, m in metrics.items():
            study = replace(plan, scenarios=(scenario,), seeds=tuple(result["seeds_used"][scenario]))
            write_study_report(m, args.out / scenario, study_pairs(args.out / scenario, study))
        report = write_conflict_experiment_report(result, args.out)
    print(f"report: {report}; scores: {args.out / RESULT_FILE}")
    refuse_failed([Path(f) for f in result["rounds"][-1]["failed"]])
    short = [s for s, ok in result["reached"].items() if not ok]
    if short:
        print(f"not reached on {', '.join(short)}: give more --seeds or --minutes to go on from here")


def run_plans_cmd(args: argparse.Namespace) -> None:
    from dipa.data.specs import parse_spec
    from dipa.runtime.seeding import check_seed

    check_seed(args.seed)
    spec = parse_spec(args.data)
    refuse_overwrite(args.out / "plans.json", args.overwrite)
    # after the checks: a mistake is refused before torch loads
    from dipa.data.datasets import load_instances
    from dipa.experiments.plans import plan_experiment, plan_lines
    from dipa.predictors.registry import load_predictor
    from dipa.runtime.seeding import seed_everything
    from dipa_sumo.shipped import with_shipped_model

    seed_everything(args.seed)
    apply_threads(args)
    predictor = load_predictor(with_shipped_model(args.predictor), device=apply_device(args))
    if not getattr(predictor, "reads_plans", False):
        raise UserInputError(f"--predictor {args.predictor}: reads no plan, so with and without one are the same; "
                             "give a checkpoint trained with `dipa-sumo train --ego-plan`")
    instances = load_instances(spec, predictor.window.windowing())
    if not (instances.ego & instances.agent_mask)[:, 1:].any():
        raise UserInputError(f"--data {args.data}: no instance has an ego among its agents; give intervention "
                             "branches (`dipa-sumo generate --interventions N`), read whole (no ?split=)")
    with exclusive_output(args.out):
        result = plan_experiment(instances, predictor, args.seed) | {"data": args.data, "predictor": args.predictor,
                                                                     "seed": args.seed}
        write_json_atomic(args.out / "plans.json", result)
    for line in plan_lines(result):
        print(line)
    print(f"wrote {args.out / 'plans.json'}")


def _augmentation_options(aug: argparse.ArgumentParser) -> None:
    """The options of the augmentation experiment (and of paper-tables, its preset)."""
    aug.add_argument("--real", action="append", required=True, help="real training data spec, repeatable")
    aug.add_argument("--val", required=True, help="real validation data spec (epoch selection)")
    aug.add_argument("--test", default=None, help="real evaluation data spec (default: --val)")
    aug.add_argument("--synthetic", action="append", required=True, help="synthetic data spec, repeatable")
    aug.add_argument("--out", type=Path, required=True)
    aug.add_argument("--budget", type=int, default=2000, help="optimiser steps per arm and seed")
    aug.add_argument("--pretrain-budget", type=int, default=None, metavar="STEPS",
                     help="optimiser steps of the synthetic-only run, which pre-training + fine-tuning starts "
                          "from (default: --budget); every arm still sees the same real instances")
    aug.add_argument("--epochs", type=int, default=5, help="epochs the budget is split into (validation points)")
    aug.add_argument("--seeds", default="0,1,2", help="comma-separated training seeds")
    aug.add_argument("--folds", default=None, metavar="K,...",
                     help="cross-validate over time blocks: run every arm and seed in each of these folds "
                          f"(0-{FOLDS - 1}; fold=K on every real spec with a split), e.g. 0,1,2,3,4 "
                          "(default: the specs' own split)")
    aug.add_argument("--mix-share", type=float, default=0.5, help="synthetic share of each batch in the mix arm")
    aug.add_argument("--variants", default="dipa",
                     help=f"comma-separated training variants to run every arm with ({', '.join(VARIANTS)}); "
                          "a variant with +map (dipa+map) is its map-aware network, paired in the summary with "
                          "the map-free one")
    aug.add_argument("--arms", default=",".join(ARM_SLUGS),
                     help="comma-separated arms to run (default: all; pretrain_finetune needs synthetic_only)")
    aug.add_argument("--offroad-loss", type=float, default=OFFROAD_LOSS_WEIGHT, metavar="WEIGHT",
                     help="weight of the map-aware networks' off-road term, as train's; 0 trains them on the "
                          f"paper's loss alone (default {OFFROAD_LOSS_WEIGHT:g})")
    aug.add_argument("--jobs", type=int, default=1, metavar="N",
                     help="train N seeds (or folds) at once in worker processes, each with cores / N torch "
                          "threads unless --threads says otherwise; with the same --threads, the runs are those "
                          "of one process (default: 1)")
    aug.add_argument("--overwrite", action="store_true", help="replace an existing results.json")
    add_compute_options(aug, device=False)


def run_toy_fork(args: argparse.Namespace) -> None:
    from analysis.tables import toy_fork_table
    from dipa.experiments.toy_fork import LEFT_SHARE, run_fork

    refuse_overwrite(args.out / "results.json", args.overwrite)
    threads = apply_threads(args)
    with exclusive_output(args.out):   # one run at a time on a folder
        outcomes = []
        for i, variant in enumerate(VARIANTS):
            print(f"[{i + 1}/{len(VARIANTS)}] training {variant} on the fork ({args.epochs} epochs)", flush=True)
            outcomes.append(run_fork(variant, args.out / "runs" / variant, epochs=args.epochs, seed=args.seed))
        table = toy_fork_table([asdict(o) for o in outcomes], LEFT_SHARE)
        write_json_atomic(args.out / "results.json", {"outcomes": [asdict(o) for o in outcomes],
                                                      "left_share": LEFT_SHARE, "epochs": args.epochs,
                                                      "seed": args.seed, "threads": threads})
        write_text_atomic(args.out / "table.md", table + "\n")
        print(table)


def run_augmentation_cmd(args: argparse.Namespace) -> None:
    refuse_overwrite(args.out / "results.json", args.overwrite)
    seeds = _int_list(args.seeds, "--seeds")
    folds: tuple[int | None, ...] = (None,) if args.folds is None else _int_list(args.folds, "--folds")
    if any(f is not None and f >= FOLDS for f in folds):
        raise UserInputError(f"--folds {args.folds!r}: folds are 0 to {FOLDS - 1}")
    variants = tuple(v for v in args.variants.split(",") if v)
    unknown = [v for v in variants if v.removesuffix(MAP_SUFFIX) not in VARIANTS]
    if unknown or not variants:
        raise UserInputError(f"--variants {args.variants!r}: expected comma-separated names from {', '.join(VARIANTS)}"
                             f", each optionally with {MAP_SUFFIX}")
    arms = tuple(a for a in args.arms.split(",") if a)
    if not arms or set(arms) - set(ARM_SLUGS):
        raise UserInputError(f"--arms {args.arms!r}: expected comma-separated arms from {', '.join(ARM_SLUGS)}")
    if "pretrain_finetune" in arms and "synthetic_only" not in arms:
        raise UserInputError("--arms: pretrain_finetune fine-tunes the synthetic_only model; add synthetic_only")
    if args.jobs < 1:
        raise UserInputError(f"--jobs {args.jobs}: expected a whole number of at least 1")
    if not (math.isfinite(args.offroad_loss) and args.offroad_loss >= 0):
        raise UserInputError(f"--offroad-loss {args.offroad_loss}: must be 0 (off) or a positive weight")
    if not 0.0 < args.mix_share < 1.0:
        raise UserInputError(f"--mix-share {args.mix_share}: must be strictly between 0 and 1")
    if args.budget < args.epochs or args.epochs < 1:
        raise UserInputError(f"--budget {args.budget} / --epochs {args.epochs}: need at least one step per epoch")
    if args.pretrain_budget is not None and args.pretrain_budget < args.epochs:
        raise UserInputError(f"--pretrain-budget {args.pretrain_budget}: need at least one step per epoch")
    # after the checks: a mistake is refused before torch and matplotlib load
    from analysis.plots import plot_augmentation
    from cosim.pool import run_tasks
    from dipa.data.specs import parse_spec
    from dipa.experiments.augmentation import (
        AugmentationPlan,
        ExperimentSpecs,
        SeedTask,
        cv_row,
        paper_table,
        release_loaded_synthetic,
        run_augmentation,
        run_seed_task,
        summarise_arms,
        summary_table,
        variant_config,
    )
    from dipa.io.provenance import file_digests
    from dipa.model.config import DiPAConfig

    threads = apply_threads(args)
    with exclusive_output(args.out):   # one run at a time on a folder
        plan = AugmentationPlan(budget_steps=args.budget, pretrain_steps=args.pretrain_budget, seeds=seeds,
                                mix_share=args.mix_share, epochs=args.epochs,
                                variants=variants, arms=arms, offroad_weight=args.offroad_loss)
        specs = ExperimentSpecs(tuple(args.real), tuple(args.synthetic), args.val, args.test)
        parsed = [parse_spec(t) for t in args.real + args.synthetic + [args.val] + ([args.test] if args.test else [])]
        files = file_digests(sorted({f for s in parsed for f in s.source.files(s.path)}))
        jobs = args.jobs
        if jobs > 1 and args.threads is None and THREADS_ENV not in os.environ:
            threads = apply_threads(argparse.Namespace(threads=max(1, usable_cores() // jobs)))
        rows, tasks, evaluated = [], [], 0
        for fold in folds:
            real, synthetic, val, evaluation = specs.load(fold)
            windows = {(i.history.shape[2], i.future.shape[2]) for i in real + [synthetic, val, evaluation]}
            if len(windows) > 1:
                raise UserInputError(f"real, synthetic and validation data window differently {sorted(windows)}")
            (th, tf), = windows
            print(("" if fold is None else f"fold {fold}: ") + f"real {sum(map(len, real))} instances, synthetic "
                  f"{len(synthetic)}, validation {len(val)}, evaluation {len(evaluation)} ({specs.in_fold(fold)[2]})",
                  flush=True)
            data = {"real": args.real, "synthetic": args.synthetic, "val": args.val, "test": args.test, "files": files,
                    **({} if fold is None else {"fold": fold})}
            model_cfg = DiPAConfig(history_frames=th, future_frames=tf)
            evaluated += len(evaluation)
            if jobs == 1:
                rows += run_augmentation(real, synthetic, val, evaluation, args.out, plan, model_cfg, data=data,
                                         fold=fold, areas=specs.areas(fold))
                continue
            rows.append(cv_row(real, evaluation, fold, specs.areas(fold)))   # the seeds' rows follow from the workers
            tasks += [SeedTask(specs, fold, seed, str(args.out), plan, variant_config(model_cfg, v), data, threads)
                      for v in plan.variants for seed in plan.seeds]
        if tasks:
            release_loaded_synthetic()   # each worker loads its own copy from the instance cache
            print(f"{len(tasks)} seeds' runs in {jobs} worker processes (torch threads: {threads} each)", flush=True)
            done = run_tasks(run_seed_task, tasks, backend="process", workers=jobs)
            # in the one-process order: per fold its cv row, then variant by variant, seed by seed
            rows = [r for cv in rows
                    for r in [cv] + [x for t, xs in zip(tasks, done) if t.fold == cv["fold"] for x in xs]]
        summary = summarise_arms(rows)
        table = summary_table(summary, evaluated)
        paper = paper_table(rows)
        write_json_atomic(args.out / "results.json", {
            "rows": rows, "summary": summary, "plan": asdict(plan), "folds": list(folds) if args.folds else None,
            "real": args.real, "synthetic": args.synthetic,
            "val": args.val, "test": args.test or args.val, "threads": threads, "table_md": table})
        write_text_atomic(args.out / "table.md", table + "\n")
        write_text_atomic(args.out / "paper_table.md", paper + "\n")
        plot_augmentation(summary, args.out / "augmentation.png", rows)
        print(table)
        print()
        print(paper)
        print(f"wrote {args.out}/results.json, table.md, paper_table.md and augmentation.png")


def _int_list(text: str, flag: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        values = ()
    if not values or any(v < 0 for v in values):
        raise UserInputError(f"{flag} {text!r}: expected comma-separated whole numbers, e.g. 0,1,2")
    return values
