"""`dipa-sumo evaluate`: offline metrics of one or more predictors on a data spec."""

from __future__ import annotations

import argparse
import contextlib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.pool import BACKENDS
from dipa import __version__
from dipa.errors import UserInputError
from dipa.io.atomic import atomic_output, exclusive_output, refuse_overwrite, write_json_atomic
from dipa.predictors import PREDICTOR_SCHEMES, refuse_repeated
from dipa_sumo.commands import COMMANDS
from dipa_sumo.commands.compute import add_compute_options, apply_device, apply_threads, check_workers, usable_cores
from dipa_sumo.shipped import with_shipped_model

if TYPE_CHECKING:
    from dipa.data.instances import InstanceSet
    from dipa.data.specs import DataSpec
    from dipa.eval.evaluation import Predictor, TargetPredictions


# Parts per worker: several, so that one slow part does not leave the other workers idle.
PARTS_PER_WORKER = 4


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
    from dipa.data.datasets import drivable_areas, load_instances
    from dipa.eval.conflict_scoring import CONFLICT_DEFINITION, conflict_line, score_conflicts, summarise_conflicts
    from dipa.eval.evaluation import instance_offroad
    from dipa.eval.summary import format_table, summarise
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
        write_predictions(predictions_path(args.out), blocks, spec, instances)
        write_json_atomic(args.out, payload)
        print(f"wrote {args.out} and {predictions_path(args.out)}")


@dataclass(frozen=True)
class _Part:
    predictor: Predictor
    label: str
    instances: InstanceSet
    keep_blocks: bool
    threads: int


def predict_and_keep(predictor: Predictor, label: str, instances: InstanceSet, keep_blocks: bool,
                     progress: bool = False) -> tuple[TargetPredictions, list[dict]]:
    """The instances' target predictions and, if kept, their world-frame blocks."""
    from dipa.eval.evaluation import predict_targets
    from dipa.io.prediction_file import world_block

    blocks: list[dict] = []
    keep = (lambda i, b, p: blocks.append(world_block(label, i, instances, b, p))) if keep_blocks else None
    return predict_targets(predictor, instances, progress=progress, on_batch=keep, who=label), blocks


def _predict_part(part: _Part) -> tuple[TargetPredictions, list[dict]]:
    """One worker's share, with its share of the cores."""
    import torch

    torch.set_num_threads(part.threads)
    return predict_and_keep(part.predictor, part.label, part.instances, part.keep_blocks)


def predict_in_parallel(predictor: Predictor, label: str, instances: InstanceSet, keep_blocks: bool, workers: int,
                        backend: str) -> tuple[TargetPredictions, list[dict]]:
    """predict_targets over `workers` processes (local or Ray), each on contiguous parts of
    the instances (which are ordered by recording); the parts' predictions are joined in
    instance order. Local workers share the cores: cores // workers torch threads each."""
    import numpy as np

    from cosim.pool import run_tasks
    from dipa.eval.evaluation import TargetPredictions
    from dipa.runtime.progress import ProgressBar

    parts = [p for p in np.array_split(np.arange(len(instances)), min(len(instances), workers * PARTS_PER_WORKER))
             if len(p)]
    threads = max(1, usable_cores() // workers)
    tasks = [_Part(predictor, label, instances.subset(p), keep_blocks, threads) for p in parts]
    bar = ProgressBar(total=len(tasks), desc=f"predicting {label}", unit="part", disable=None, leave=False)
    done = run_tasks(_predict_part, tasks, backend=backend, workers=workers, on_result=lambda _: bar.update())
    bar.close()
    joined = TargetPredictions.concat([tp for tp, _ in done])
    return joined, [b for _, blocks in done for b in blocks]


def predictions_path(metrics_file: Path) -> Path:
    """Where evaluate keeps the predictions behind a metrics file: metrics.json ->
    metrics.predictions.parquet."""
    from dipa.io.prediction_file import PREDICTIONS_SUFFIX

    return metrics_file.with_name(metrics_file.stem + PREDICTIONS_SUFFIX)


def write_predictions(path: Path, blocks: list[dict], spec: DataSpec, instances: InstanceSet) -> None:
    """The predictions, with the data spec and each recording's lanelet2 map (when the
    recording has one) in the metadata, written through a temporary name."""
    import pyarrow.parquet as pq

    from dipa.data.interaction import load_interaction_file, scene_maps
    from dipa.data.tracks import FRAME_DT_S
    from dipa.io.prediction_file import predictions_table

    maps = {}
    if spec.source.load_file is load_interaction_file:
        maps = {scene: str(osm) for scene, osm in scene_maps(spec.source.files(spec.path)).items()}
    meta = {"data": str(replace(spec, path=spec.path.resolve())), "frame_dt_s": FRAME_DT_S,
            "history_frames": int(instances.history.shape[2]),
            "future_frames": int(instances.future.shape[2]), "maps": maps, "package_version": __version__,
            "coordinates": "world: the recording's metres"}
    with atomic_output(path) as tmp:
        pq.write_table(predictions_table(blocks, meta), tmp)
