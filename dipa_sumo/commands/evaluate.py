"""`dipa-sumo evaluate`: offline metrics of one or more predictors on a data spec."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from cosim.pool import BACKENDS
from dipa.errors import UserInputError
from dipa.io.atomic import atomic_output, exclusive_output, refuse_overwrite, write_json_atomic
from dipa.predictors import PREDICTOR_SCHEMES, refuse_repeated
from dipa_sumo.commands import COMMANDS
from dipa_sumo.commands.compute import add_compute_options, apply_device, apply_threads, check_workers
from dipa_sumo.shipped import with_shipped_model


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help=COMMANDS["evaluate"],
                       description="Score predictors on instances of a data spec and print a paper-style table.")
    p.add_argument("--predictor", action="append", required=True,
                   help=f"predictor spec, repeatable: {' | '.join(PREDICTOR_SCHEMES)}")
    p.add_argument("--data", required=True, help="SCHEME:PATH[?split=train|val|test], e.g. interaction:data/")
    p.add_argument("--fit", help="data spec the cv baseline fits its covariance growth on "
                                 "(default: the evaluated data itself)")
    p.add_argument("--k-n", type=float, default=None, help="re-blend DiPA's W_o with this k_n in [0, 1]")
    p.add_argument("--out", type=Path, help="write metrics JSON here (one predictor) or per predictor, and "
                                            "the world-frame predictions beside it (OUT.predictions.parquet), "
                                            "which `report` draws on the recording's map")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    add_compute_options(p)
    p.add_argument("--conflicts", action="store_true",
                   help="also score conflict risk for pairs of agents predicted at the same time against the "
                        "recording's realised futures (a conflicts block in --out, OUT.conflicts.parquet)")
    p.add_argument("--seed", type=int, default=0, help="seed for Python, numpy and torch")
    p.add_argument("--workers", type=int, default=1,
                   help="parallel prediction processes over parts of the data (many recordings); each "
                        "takes an equal share of the cores")
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="where parts run with --workers > 1: local processes or a Ray cluster")
    p.set_defaults(run=run)



def run(args: argparse.Namespace) -> None:
    """One run at a time on an output (dipa.io.atomic.exclusive_output)."""
    with exclusive_output(args.out, file=True) if args.out is not None else contextlib.nullcontext():
        _run(args)


def _run(args: argparse.Namespace) -> None:
    if args.k_n is not None and not 0.0 <= args.k_n <= 1.0:
        raise UserInputError(f"--k-n {args.k_n}: must be in [0, 1] (W_o = (1 - k_n) W_s + k_n W_n)")
    check_workers(args.workers, args.backend)
    if args.out:
        # the metrics file is written last: without it, the files beside it are an unfinished run's
        refuse_overwrite(args.out, args.overwrite)
    from dipa.data.specs import load_spec, parse_spec
    from dipa.runtime.seeding import check_seed

    refuse_repeated(args.predictor)
    check_seed(args.seed)
    spec = parse_spec(args.data)
    # after the checks: a mistake is refused before torch loads
    from cosim.parallel_evaluation import predict_and_keep, predict_in_parallel
    from dipa.data.datasets import drivable_areas, load_instances
    from dipa.eval.conflict_scoring import CONFLICT_DEFINITION, conflict_line, score_conflicts, summarise_conflicts
    from dipa.eval.evaluation import instance_offroad
    from dipa.eval.summary import format_table, summarise
    from dipa.io.prediction_file import predictions_path, write_evaluation_predictions
    from dipa.predictors.registry import load_predictor
    from dipa.runtime.seeding import seed_everything

    seed_everything(args.seed)
    apply_threads(args)
    device = apply_device(args)
    instances = load_instances(spec)
    fit_on = load_instances(parse_spec(args.fit)) if args.fit else instances
    results, blocks = {}, []
    keep_blocks = bool(args.out) or args.conflicts
    areas = drivable_areas(spec)
    for text in args.predictor:
        predictor = load_predictor(with_shipped_model(text), fit_on=fit_on, device=device)
        predictor.window.require(instances.history.shape[2], instances.future.shape[2], f"predictor {text!r}")
        if args.k_n is not None and hasattr(predictor, "k_n"):
            predictor.k_n = args.k_n
        unmapped = int((~instances.has_lanes).sum())
        if getattr(predictor, "reads_lanes", False) and unmapped:
            print(f"note: {unmapped} of {len(instances)} instances have no lanelet2 map (maps/<scene>.osm or a "
                  f"shard's map.osm); the map-aware {text!r} predicts them with its lane input masked")
        if args.workers == 1:
            predictions, kept = predict_and_keep(predictor, text, instances, keep_blocks, progress=True)
        else:
            predictions, kept = predict_in_parallel(predictor, text, instances, keep_blocks, args.workers,
                                                    args.backend)
        blocks += kept
        results[text] = summarise(predictions, instance_offroad(predictions, instances.origin, instances.yaw,
                                                                instances.scene, areas) if areas else None)
    print(f"{len(instances)} instances from {spec}" + ("" if areas else "; no lanelet2 map found for it, so no "
                                                       "off-road rates (maps/<scene>.osm or a shard's map.osm)"))
    print(format_table(results))
    conflicts = None
    if args.conflicts:
        conflicts = score_conflicts(blocks, load_spec(spec)[0], seed=args.seed)
        summary = summarise_conflicts(conflicts)
        for name, c in summary.items():
            print(conflict_line(name, c))
    if args.out:
        payload = (next(iter(results.values())).to_json() if len(results) == 1
                   else {k: v.to_json() for k, v in results.items()})
        if conflicts is not None:
            payload = payload | {"conflicts": summarise_conflicts(conflicts) | {"definition": CONFLICT_DEFINITION}}
            with atomic_output(args.out.with_name(args.out.stem + ".conflicts.parquet")) as tmp:
                conflicts.to_parquet(tmp, index=False)
        write_evaluation_predictions(predictions_path(args.out), blocks, spec, instances)
        write_json_atomic(args.out, payload)
        print(f"wrote {args.out} and {predictions_path(args.out)}")
