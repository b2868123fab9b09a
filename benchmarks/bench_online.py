"""Online co-simulation speed (figures, not a timed test).

For a busy signalised junction (about 150 agents) and the single-lane roundabout: steps
per second of the recorded simulation with no predictor, with constant velocity, and with
DiPA (K = 6, 30 steps) predicting every vehicle every 1 s, all in one run, as simulate
runs them: with its torch threads unless --threads says otherwise, freed memory kept for
reuse unless --give-memory-back, and prediction in a worker process beside the simulation
where one can be forked (cosim.prediction_worker) unless --in-process. Ratios are steps/s
with the predictor over steps/s without (1.0 = free; the aim is >= 0.5 for DiPA).
dipa_map is the map-aware network (DiPAConfig.lanes): its bridge also finds every
vehicle's lane pieces in the network's lanes.
tick_ms_<arm> splits a prediction tick (10 simulated steps) into the bridge (recent states,
scene, tensors), scoring (realised futures, scores, streaming metrics, flushes) and the
predictor, in milliseconds, and `rest`: the rest of the arm's extra time over the same
repeat's run without a predictor (chiefly the simulation's own steps, run slower after a
tick's work). With a worker, bridge, scoring and predictor are the worker's time, spent
while SUMO steps, and `rest` is negative by as much as they overlap the simulation.
sim_ms_per_tick is the simulation's own time for 10 steps. --with-conflicts adds arms
that also score each predictor's conflict risk, as simulate --conflicts does
(ratio_cv_conflicts, ratio_dipa_conflicts; their scoring holds the conflict scores).

    python benchmarks/bench_online.py [--json] [--minutes M] [--repeats R] [--threads N] [--device cpu|cuda|auto]
                                      [--give-memory-back] [--in-process] [--with-in-process] [--with-conflicts]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cosim.memory_reuse import keep_freed_memory
from cosim.online_run import run_online
from cosim.simulation import SumoSimulation
from dipa.data.instances import WindowConfig
from dipa.model.config import DiPAConfig
from dipa.model.network import DiPA
from dipa.model.predictor import DiPAPredictor
from dipa.predictors.constant_velocity import ConstantVelocity
from dipa.runtime.devices import resolve_device
from dipa_sumo.commands.compute import ONLINE_THREADS

CASES = {"busy_junction": ("junction_signalised", 3.5), "roundabout": ("roundabout_1lane", 1.0)}
WARMUP_S = 120.0
PREDICT_EVERY_STEPS = 10      # run_online's default: every 1 s of 0.1 s steps


def one_run(scenario: str, scale: float, minutes: float, predictor, worker: bool | None, conflicts: bool) -> dict:
    """Steps per second and mean agents per frame over the recorded part of one run, its
    steps, wall time (s) and prediction ticks, and the milliseconds of a prediction tick in
    the bridge, scoring and the predictor."""
    with SumoSimulation(scenario, minutes, warmup_s=WARMUP_S, rate_scale=scale) as sim:
        predictors = {} if predictor is None else {"p": predictor}
        result = run_online(sim, predictors, WindowConfig(), seed=0, out_dir=None, progress=False, worker=worker,
                            conflicts=conflicts)
        agents = sim.tracks().groupby("frame").size().mean()
    ticks = max(result.prediction_ticks, 1)
    return {"steps_per_s": result.steps / result.wall_seconds, "agents": float(agents), "steps": result.steps,
            "worker": result.worker,
            "wall_s": result.wall_seconds, "ticks": ticks,
            "tick_ms": {"bridge": 1e3 * result.bridge_seconds / ticks, "scoring": 1e3 * result.scoring_seconds / ticks,
                        "predict": 1e3 * sum(result.predict_seconds.values()) / ticks}}


def rest_ms_per_tick(arm: dict, sim_only: dict) -> float:
    """The arm's wall time per prediction tick (ms) beyond the run without a predictor at
    the same steps per second and beyond its bridge, scoring and predictor."""
    extra_s = arm["wall_s"] - arm["steps"] / sim_only["steps_per_s"]
    return 1e3 * extra_s / arm["ticks"] - sum(arm["tick_ms"].values())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--minutes", type=float, default=1.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=ONLINE_THREADS,
                        help="torch threads (default: %(default)s, what simulate uses without --threads)")
    parser.add_argument("--device", default="cpu", help="where DiPA runs: cpu, cuda or auto (default: cpu)")
    parser.add_argument("--in-process", action="store_true",
                        help="predict in the simulation's process, not in simulate's worker beside it: the baseline")
    parser.add_argument("--with-in-process", action="store_true",
                        help="also run each predictor in the simulation's process in every repeat, the baseline of "
                             "the worker's figures in the same run (ratio_cv_in_process, ratio_dipa_in_process)")
    parser.add_argument("--with-conflicts", action="store_true",
                        help="also run each predictor scoring conflict risk in every repeat, as simulate --conflicts "
                             "(ratio_cv_conflicts, ratio_dipa_conflicts)")
    parser.add_argument("--give-memory-back", action="store_true",
                        help="leave malloc as it is, which simulate changes (cosim.memory_reuse): the baseline")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    kept = keep_freed_memory() if not args.give_memory_back else False     # as simulate runs
    torch.manual_seed(0)
    device = resolve_device(args.device)
    dipa = DiPAPredictor(DiPA(DiPAConfig()), device=device)
    dipa_map = DiPAPredictor(DiPA(DiPAConfig(lanes=True)), device=device)
    out: dict = {"device": str(device), "threads": torch.get_num_threads(), "keeps_freed_memory": kept, "worker": None,
                 "minutes": args.minutes, "repeats": args.repeats, "cases": {}}
    as_simulate = False if args.in_process else None      # None: a worker where run_online can fork one
    arms = [("sim_only", None, None, False), ("cv", ConstantVelocity(30), as_simulate, False),
            ("dipa", dipa, as_simulate, False), ("dipa_map", dipa_map, as_simulate, False)]
    if args.with_in_process:
        arms += [("cv_in_process", ConstantVelocity(30), False, False), ("dipa_in_process", dipa, False, False)]
    if args.with_conflicts:
        arms += [("cv_conflicts", ConstantVelocity(30), as_simulate, True), ("dipa_conflicts", dipa, as_simulate, True)]
    predicting = [label for label, predictor, *_ in arms if predictor is not None]
    for case, (scenario, scale) in CASES.items():
        # arms interleaved within each repeat, ratios taken within a repeat: a slow spell
        # of a shared machine then hits every arm alike instead of one
        runs = [{label: one_run(scenario, scale, args.minutes, *arm) for label, *arm in arms}
                for _ in range(args.repeats)]
        row = {f"steps_per_s_{label}": statistics.median(r[label]["steps_per_s"] for r in runs) for label, *_ in arms}
        row["agents_per_frame"] = runs[0]["sim_only"]["agents"]
        row["sim_ms_per_tick"] = 1e3 * PREDICT_EVERY_STEPS / row["steps_per_s_sim_only"]
        for label in predicting:
            row[f"ratio_{label}"] = statistics.median(r[label]["steps_per_s"] / r["sim_only"]["steps_per_s"]
                                                      for r in runs)
            row[f"tick_ms_{label}"] = {part: statistics.median(r[label]["tick_ms"][part] for r in runs)
                                       for part in ("bridge", "scoring", "predict")}
            row[f"tick_ms_{label}"]["rest"] = statistics.median(rest_ms_per_tick(r[label], r["sim_only"]) for r in runs)
        out["cases"][case] = {"scenario": scenario, "rate_scale": scale, **row}
        out["worker"] = runs[0]["cv"]["worker"]
    busy = out["cases"]["busy_junction"]
    out.update(steps_per_s_sim_only=busy["steps_per_s_sim_only"],
               **{f"ratio_{label}": busy[f"ratio_{label}"] for label in predicting})
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"device: {out['device']}, torch threads: {out['threads']}, freed memory kept: {out['keeps_freed_memory']}, "
          f"prediction in a worker process: {out['worker']}")
    for case, r in out["cases"].items():
        print(f"{case} ({r['scenario']} x{r['rate_scale']}, {r['agents_per_frame']:.0f} agents/frame): "
              f"sim only {r['steps_per_s_sim_only']:.0f} steps/s, cv {r['steps_per_s_cv']:.0f} "
              f"(ratio {r['ratio_cv']:.2f}), DiPA {r['steps_per_s_dipa']:.0f} (ratio {r['ratio_dipa']:.2f})"
              + "".join(f", {label} {r[f'steps_per_s_{label}']:.0f} (ratio {r[f'ratio_{label}']:.2f})"
                        for label in predicting[2:]))
        for label in predicting:
            t = r[f"tick_ms_{label}"]
            print(f"  {label} per tick: bridge {t['bridge']:.2f} ms, scoring {t['scoring']:.2f} ms, "
                  f"predict {t['predict']:.2f} ms, rest {t['rest']:.2f} ms, against {r['sim_ms_per_tick']:.2f} ms "
                  "of simulation")


if __name__ == "__main__":
    main()
