"""`dipa-sumo evaluate`: offline metrics of one or more predictors on a data spec."""

from __future__ import annotations

import argparse
from pathlib import Path

from dipa.atomic_io import refuse_overwrite, write_json_atomic
from dipa.data.datasets import load_instances
from dipa.data.specs import parse_spec
from dipa.errors import UserInputError
from dipa.evaluation import format_table, predict_targets, summarise
from dipa.predictors.registry import PREDICTOR_SCHEMES, load_predictor
from dipa.seeding import seed_everything
from dipa_sumo.shipped import with_shipped_model


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="score predictors on a dataset; print a table, write JSON",
                       description="Score predictors on instances of a data spec and print a paper-style table.")
    p.add_argument("--predictor", action="append", required=True,
                   help=f"predictor spec, repeatable: {' | '.join(PREDICTOR_SCHEMES)}")
    p.add_argument("--data", required=True, help="SCHEME:PATH[?split=train|val|test], e.g. interaction:data/")
    p.add_argument("--fit", help="data spec the cv baseline fits its covariance growth on "
                                 "(default: the evaluated data itself)")
    p.add_argument("--k-n", type=float, default=None, help="re-blend DiPA's W_o with this k_n in [0, 1]")
    p.add_argument("--out", type=Path, help="write metrics JSON here (one predictor) or per predictor")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--seed", type=int, default=0, help="seed for Python, numpy and torch")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> None:
    seed_everything(args.seed)
    if args.k_n is not None and not 0.0 <= args.k_n <= 1.0:
        raise UserInputError(f"--k-n {args.k_n}: must be in [0, 1] (W_o = (1 - k_n) W_s + k_n W_n)")
    if args.out:
        refuse_overwrite(args.out, args.overwrite)
    spec = parse_spec(args.data)
    instances = load_instances(spec)
    fit_on = load_instances(parse_spec(args.fit)) if args.fit else instances
    results = {}
    for text in args.predictor:
        th, tf = instances.history.shape[2], instances.future.shape[2]
        predictor = load_predictor(with_shipped_model(text), th, tf, fit_on=fit_on)
        if args.k_n is not None and hasattr(predictor, "k_n"):
            predictor.k_n = args.k_n
        results[text] = summarise(predict_targets(predictor, instances, progress=True))
    print(f"{len(instances)} instances from {spec}")
    print(format_table(results))
    if args.out:
        payload = next(iter(results.values())) if len(results) == 1 else results
        write_json_atomic(args.out, payload)
        print(f"wrote {args.out}")
