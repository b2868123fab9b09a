"""`dipa-sumo evaluate`: offline metrics of one or more predictors on a data spec."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from cosim.pool import BACKENDS
from dipa.errors import UserInputError
from dipa.io.atomic import atomic_output, exclusive_output, refuse_overwrite, write_json_atomic
from dipa.predictors import PREDICTOR_SCHEMES
from dipa_sumo.commands import COMMANDS
from dipa_sumo.commands.compute import add_compute_options, apply_device, apply_threads, check_workers
from dipa_sumo.shipped import SHIPPED_CV, with_shipped_model


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help=COMMANDS["evaluate"],
                       description="Score predictors on instances of a data spec and print a paper-style table.")
    p.add_argument("--predictor", action="append", required=True,
                   help=f"predictor spec, repeatable (the first is the reference of the paired differences): "
                        f"{' | '.join(PREDICTOR_SCHEMES)}")
    p.add_argument("--data", required=True, help="SCHEME:PATH[?split=train|val|test], e.g. interaction:data/")
    p.add_argument("--fit", help="data spec a plain cv fits its spreads on (default: the shipped parameters, "
                                 "fitted on synthetic SUMO traffic); naming the evaluated data itself is warned of")
    p.add_argument("--k-n", type=float, default=None, help="re-blend DiPA's W_o with this k_n in [0, 1]")
    p.add_argument("--out", type=Path, help="write the metrics JSON here (per predictor, with 95 %% intervals and, "
                                            "for two or more, paired differences), the world-frame predictions "
                                            "beside it (OUT.predictions.parquet), which `report` draws on the "
                                            "recording's map, and the cluster sums (OUT.clusters.parquet)")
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
    from dipa.predictors.specs import labelled_specs
    from dipa.runtime.seeding import check_seed

    specs = labelled_specs(args.predictor)
    check_seed(args.seed)
    spec = parse_spec(args.data)
    fit_spec = parse_spec(args.fit) if args.fit else None
    # after the checks: a mistake is refused before torch loads
    from cosim.parallel_evaluation import predict_and_keep, predict_in_parallel
    from dipa.data.datasets import drivable_areas, load_instances
    from dipa.data.instances import WindowConfig
    from dipa.eval.conflict_scoring import CONFLICT_DEFINITION, conflict_line, score_conflicts, summarise_conflicts
    from dipa.eval.evaluation import instance_offroad, time_block_clusters
    from dipa.eval.intervals import CLUSTER_RULE
    from dipa.eval.summary import MetricsAccumulator, format_paired, format_table, paired_differences
    from dipa.io.cluster_sums import cluster_sums_path, write_cluster_sums
    from dipa.io.prediction_file import predictions_path, write_evaluation_predictions
    from dipa.predictors.registry import load_predictors
    from dipa.runtime.seeding import seed_everything

    seed_everything(args.seed)
    apply_threads(args)
    device = apply_device(args)
    plain_cv = [label for label, text in specs.items() if text == "cv"]
    if plain_cv and fit_spec is not None and fit_spec == spec:
        print(f"warning: --fit names the evaluated data itself: {', '.join(plain_cv)} is fitted on the instances "
              "it is scored on, so its NLL is optimistic (fit on a train split instead)")
    loaded = load_predictors({label: with_shipped_model(text) for label, text in specs.items()}, args.fit, device,
                             plain_cv=str(SHIPPED_CV))
    for label in plain_cv if fit_spec is None else ():
        if loaded.sources[label]["spec"] == "cv":       # no shipped parameters for this horizon
            print(f"note: {label} predicts with untuned spreads: the shipped parameters are for a "
                  f"{WindowConfig.future_frames}-frame horizon; --fit SPEC fits them")
        else:
            print(f"note: {label} uses the shipped constant-velocity parameters, fitted on synthetic SUMO traffic "
                  f"({SHIPPED_CV.name}); --fit SPEC fits them on other data")
    instances = load_instances(spec, loaded.window.windowing())
    clusters = time_block_clusters(instances.scene, instances.frame)
    accumulators: dict[str, MetricsAccumulator] = {}
    blocks = []
    keep_blocks = bool(args.out) or args.conflicts
    areas = drivable_areas(spec)
    unmapped = int((~instances.has_lanes).sum())
    for label, predictor in loaded.predictors.items():
        predictor.window.require(instances.history.shape[2], instances.future.shape[2], f"predictor {label!r}")
        if args.k_n is not None and hasattr(predictor, "k_n"):
            predictor.k_n = args.k_n
        if getattr(predictor, "reads_lanes", False) and unmapped:
            print(f"note: {unmapped} of {len(instances)} instances have no lanelet2 map (maps/<scene>.osm or a "
                  f"shard's map.osm); the map-aware {label!r} predicts them with its lane input masked")
        if args.workers == 1:
            predictions, kept = predict_and_keep(predictor, label, instances, keep_blocks, progress=True)
        else:
            predictions, kept = predict_in_parallel(predictor, label, instances, keep_blocks, args.workers,
                                                    args.backend)
        blocks += kept
        acc = accumulators[label] = MetricsAccumulator()
        acc.add(predictions, clusters)
        if areas:
            acc.add_offroad(*instance_offroad(predictions, instances.origin, instances.yaw, instances.scene, areas),
                            clusters)
    results = {label: acc.result(args.seed) for label, acc in accumulators.items()}
    paired = (paired_differences({label: acc.sums for label, acc in accumulators.items()}, args.seed)
              if len(results) > 1 else None)
    print(f"{len(instances)} instances from {spec}, in {results[next(iter(results))].n_clusters} clusters "
          f"({CLUSTER_RULE['offline']}) for the 95 % intervals" + ("" if areas else "; no lanelet2 map found for "
                                                                  "it, so no off-road rates (maps/<scene>.osm or a "
                                                                  "shard's map.osm)"))
    print(format_table(results))
    if paired is not None:
        print(format_paired(paired))
    conflicts = None
    if args.conflicts:
        conflicts = score_conflicts(blocks, load_spec(spec)[0], seed=args.seed)
        conflict_summary = summarise_conflicts(
            conflicts, clusters=lambda g: time_block_clusters(g["scene"].to_numpy(), g["frame"].to_numpy()),
            seed=args.seed)
        for name, c in conflict_summary.items():
            print(conflict_line(name, c))
    if args.out:
        payload = {"predictors": {label: r.to_json() | {"source": loaded.sources[label]}
                                  for label, r in results.items()},
                   "data": args.data, "fit": args.fit, "seed": args.seed, "cluster_rule": CLUSTER_RULE["offline"]}
        if paired is not None:
            payload["paired"] = paired
        if conflicts is not None:
            payload["conflicts"] = conflict_summary | {"definition": CONFLICT_DEFINITION}
            with atomic_output(args.out.with_name(args.out.stem + ".conflicts.parquet")) as tmp:
                conflicts.to_parquet(tmp, index=False)
        write_cluster_sums(cluster_sums_path(args.out), {label: acc.sums for label, acc in accumulators.items()},
                           {label: acc.k for label, acc in accumulators.items()})
        write_evaluation_predictions(predictions_path(args.out), blocks, spec, instances)
        write_json_atomic(args.out, payload)
        print(f"wrote {args.out}, {predictions_path(args.out)} and {cluster_sums_path(args.out)}")
