"""`dipa-sumo fit-cv`: fit the constant-velocity baseline's spread growth and save it."""

from __future__ import annotations

import argparse
from pathlib import Path

from dipa.io.atomic import exclusive_output, refuse_overwrite, write_json_atomic
from dipa_sumo.commands import COMMANDS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fit-cv", help=COMMANDS["fit-cv"],
                       description="Fit the per-step spreads of the constant-velocity baseline by maximum "
                                   "likelihood; use the file as --predictor cv:FILE.")
    p.add_argument("--data", required=True, help="data spec to fit on")
    p.add_argument("--out", type=Path, required=True, help="JSON file to write")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(run=run)



def run(args: argparse.Namespace) -> None:
    """One run at a time on an output (dipa.io.atomic.exclusive_output)."""
    with exclusive_output(args.out, file=True):
        _run(args)


def _run(args: argparse.Namespace) -> None:
    from dipa.data.datasets import load_instances
    from dipa.data.specs import parse_spec

    refuse_overwrite(args.out, args.overwrite)
    spec = parse_spec(args.data)
    # after the checks: a mistake is refused before torch loads
    from dipa.data.batch import collate
    from dipa.data.tracks import FRAME_DT_S
    from dipa.predictors.constant_velocity import ConstantVelocity

    instances = load_instances(spec)
    cv = ConstantVelocity(instances.future.shape[2]).fit(collate(instances, lanes=False))
    write_json_atomic(args.out, cv.to_json())
    last = cv.to_json()
    print(f"fitted on {len(instances)} instances: sigma at {cv.future_frames * FRAME_DT_S:.1f} s = "
          f"{last['sigma_lon_m'][-1]:.2f} m along, {last['sigma_lat_m'][-1]:.2f} m across; wrote {args.out}")
