"""`dipa-sumo generate`: synthetic interaction data from SUMO, one shard per scenario and seed."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from cosim.generation import (
    LAYOUTS,
    MANIFEST,
    PLANS_PER_DECISION,
    ShardTask,
    check_same_settings,
    read_calibration,
    shard_complete,
)
from cosim.pool import BACKENDS
from dipa.errors import UserInputError
from dipa.io.atomic import check_writable, exclusive_output
from dipa.runtime.seeding import SEED_MAX
from dipa_sumo.commands import COMMANDS
from dipa_sumo.commands.compute import check_workers, usable_cores
from dipa_sumo.commands.run_length import check_run_length
from sumo_scenarios.catalog import get_scenario
from sumo_scenarios.demand import DriverBehaviour


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("generate", help=COMMANDS["generate"],
                       description="Simulate each scenario for each seed and write OUT/SCENARIO/seed_NNNN/ "
                                   "with the tracks in INTERACTION's layout (vehicle_tracks_000.csv, "
                                   "pedestrian_tracks_000.csv if any; or, with --layout challenge, the "
                                   "prediction challenge's train/ and val/ case files), the map (network.net.xml "
                                   "and a lanelet2 map.osm) and manifest.json. Complete shards are skipped, so "
                                   "a rerun resumes. With --interventions N, each shard also holds "
                                   "branches/NAME/ for every candidate plan at N decision points: the same "
                                   "layout, with branch.json naming the ego and its plan.")
    p.add_argument("--scenario", action="append", required=True, help="scenario name, repeatable "
                                                                      "(see `dipa-sumo scenarios`)")
    p.add_argument("--seeds", default="0", help="seeds: 0-7, 3, or 0-3,8 (default 0)")
    p.add_argument("--minutes", type=float, default=10.0, help="recorded minutes per shard (after warm-up)")
    p.add_argument("--warmup", type=float, default=60.0, help="seconds simulated before recording starts")
    p.add_argument("--rate-scale", type=float, default=1.0, help="multiplies the scenario's traffic rates")
    p.add_argument("--calibration", type=Path, default=None, metavar="CALIB.json",
                   help="driver behaviour, rate scale and view radius found by `dipa-sumo calibrate`")
    p.add_argument("--view-radius", type=float, default=None, metavar="M",
                   help="record only agents within M metres of the junction centre, like a drone's view "
                        "(default: the whole network, or the calibration's)")
    p.add_argument("--layout", choices=LAYOUTS, default="recording",
                   help="recording: INTERACTION recording files, which `sumo:` data specs read; challenge: "
                        "40-frame cases with case_id (train/, val/), which trajdata reads")
    p.add_argument("--interventions", type=int, default=0, metavar="N",
                   help="at N decision points per shard (an ego approaching the junction, found as whatif finds "
                        "them), branch the run once per candidate plan (SUMO's own, stop, slow, keep, go): the "
                        "same seed is rerun to the decision and the ego held to the plan for the 3 s horizon; "
                        "every agent's reaction is recorded (0: no branches)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--workers", type=int, default=usable_cores(),
                   help="parallel simulations (default: the cores this process may run on)")
    p.add_argument("--backend", choices=BACKENDS, default="process", help="where shards run")
    p.add_argument("--force", action="store_true", help=f"start even when the request is larger than "
                                                        f"{LARGE_REQUEST_MIN / 60:.0f} simulated hours in all")
    p.set_defaults(run=run)


MAX_SEEDS = 10_000
# Measured on the built-in scenarios (benchmarks/bench_generate.py): about 0.9 MB of csv per
# simulated shard-minute, and at least 266 simulated seconds per wall second per worker.
MB_PER_SHARD_MINUTE = 0.9
SIMULATED_S_PER_WALL_S = 266.0
LARGE_REQUEST_MIN = 24 * 60.0
BRANCH_WINDOW_MIN = 4.0 / 60.0      # a branch records the 1 s history and the 3 s horizon


def request_estimate(tasks: list[ShardTask], workers: int) -> tuple[float, float, float]:
    """(simulated minutes, disk MB, wall hours at worst) of generating the shards of `tasks`:
    every minute simulated after warm-up, branches' reruns included; on disk, the recorded
    minutes and each branch's window; in wall time also each branch rerun's warm-up, which
    with a few minutes per shard is much of the time."""
    total = sum(t.simulated_s for t in tasks) / 60.0
    recorded = sum(t.minutes + t.interventions * PLANS_PER_DECISION * BRANCH_WINDOW_MIN for t in tasks)
    rerun_warmups_s = sum(t.warmup_s * t.interventions * PLANS_PER_DECISION for t in tasks)
    wall_s = (total * 60.0 + rerun_warmups_s) / SIMULATED_S_PER_WALL_S / max(workers, 1)
    return total, recorded * MB_PER_SHARD_MINUTE, wall_s / 3600.0


def parse_seeds(text: str) -> list[int]:
    """'0-3,8' -> [0, 1, 2, 3, 8]; one clear error otherwise (also past MAX_SEEDS seeds)."""
    seeds: set[int] = set()
    try:
        for part in text.split(","):
            lo, sep, hi = part.strip().partition("-")
            a, b = int(lo), int(hi) if sep else int(lo)
            if b < a or a < 0:
                raise ValueError
            if b - a + 1 + len(seeds) > MAX_SEEDS:
                raise UserInputError(f"--seeds {text!r}: more than {MAX_SEEDS} seeds; generate in smaller ranges")
            if b > SEED_MAX:
                raise UserInputError(f"--seeds {text!r}: seeds go up to {SEED_MAX} (SUMO's seed range)")
            seeds.update(range(a, b + 1))
    except ValueError:
        raise UserInputError(f"--seeds {text!r}: expected non-negative seeds like 0-7, 3 or 0-3,8") from None
    return sorted(seeds)


def run(args: argparse.Namespace) -> None:
    """One run at a time on an output (dipa.io.atomic.exclusive_output)."""
    check_writable(args.out)
    with exclusive_output(args.out):
        _run(args)


def _run(args: argparse.Namespace) -> None:
    scenarios = [get_scenario(name).name for name in args.scenario]
    seeds = parse_seeds(args.seeds)
    check_run_length(args, refuse_long=False)    # the request's estimate below covers every shard
    if not (math.isfinite(args.rate_scale) and args.rate_scale > 0):
        raise UserInputError(f"--rate-scale {args.rate_scale}: must be a positive number")
    check_workers(args.workers, args.backend)
    if args.interventions < 0:
        raise UserInputError(f"--interventions {args.interventions}: must be 0 (no branches) or more decision points")
    if args.interventions and args.layout != "recording":
        raise UserInputError("--interventions writes branches in the recording layout; drop --layout challenge")
    if args.view_radius is not None and not (math.isfinite(args.view_radius) and args.view_radius > 0):
        raise UserInputError(f"--view-radius {args.view_radius:g}: must be a positive number of metres "
                             "(leave it out to record the whole network)")
    behaviour, rate_scale, view = DriverBehaviour(), args.rate_scale, args.view_radius
    if args.calibration:
        behaviour, calib_rate, calib_view = read_calibration(args.calibration)
        rate_scale = rate_scale * calib_rate
        view = view if view is not None else calib_view
    tasks = [ShardTask(s, seed, args.minutes, str(args.out), args.warmup, rate_scale, behaviour, view, args.layout,
                       args.interventions) for s in scenarios for seed in seeds]
    # every shard already in the folder, requested or not: one folder is one data set, and new
    # seeds made with other settings would mix into it unseen
    for manifest in sorted(args.out.glob(f"*/seed_*/{MANIFEST}")):
        check_same_settings(tasks[0], manifest.parent)
    todo = [t for t in tasks if not shard_complete(t)]
    total, mb, hours = request_estimate(todo, args.workers)
    if total > LARGE_REQUEST_MIN and not args.force:
        raise UserInputError(f"{len(todo)} shards of {args.minutes:g} min are {total:.3g} simulated minutes: about "
                             f"{mb / 1e3:.3g} GB and up to {hours:.3g} h with {args.workers} workers; pass --force "
                             "to start it anyway")
    if todo:
        took = "under a minute" if hours < 1 / 60 else f"up to {hours * 60:.0f} min"
        print(f"{len(todo)} shards, {total:g} simulated minutes: about {mb:.1f} MB, {took}", flush=True)
    if len(todo) < len(tasks):
        print(f"{len(tasks) - len(todo)} of {len(tasks)} shards already complete; skipping them")
    if todo:
        # here, not at the top: `generate --help` then answers without tqdm (bench_cli.py)
        from dipa_sumo.commands.generate_progress import run_with_progress

        run_with_progress(todo, args.backend, args.workers)
    print(f"{len(tasks)} shards in {args.out}")


