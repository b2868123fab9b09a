"""Synthetic data generation speed (figures, not a timed test).

Per scenario: steps per second of the bare libsumo loop (no state read) and of the
observed loop (every agent's state read, overlapping vehicles removed, nothing stored),
simulated seconds per wall second and exported rows per second of a full shard (record +
csv export) with one worker, and the same work for four shards on one vs two worker
processes.

    python benchmarks/bench_generate.py [--json] [--minutes M] [--repeats R] [--scenario NAME ...]

export_overhead_ratio = bare steps/s / recorded-and-exported steps/s (1.0 = free), and
observation_overhead_ratio = bare steps/s / observed steps/s, the part of it that reading
the states costs;
scaling_2_workers = shards per second with two worker processes / with one worker process,
for four shards: each worker starts once and is reused for the next shard, as in a
`generate` run of several seeds, so its start-up (imports, libsumo) is paid once per worker.
The one- and two-worker runs alternate, so that drift on a shared machine hits both.
scaling_2_workers_by_shards: the same ratio for the first scenario with 4, 8 and 16
shards, which shows how much of the 4-shard figure is what a pool pays once (its workers'
start, their first shard's imports, their shut-down): more shards spread it thinner.
start_method: how those pools start their workers, "fork" or "spawn" (cosim.pool.start_method
picks, --start-method overrides): a forked worker begins with this process's imports, a
spawned one re-imports this script and the rest.
worker_start_s = seconds from starting one worker until it returns a first, empty result,
having imported this script (the simulation and its recorder, with numpy and pandas);
median of the repeats, timed after this process's own shards, as the pools' workers start.
worker_ready_s = the same until the worker has also imported the rest of what a shard
needs (libsumo, the csv and map exports), which is what each worker of a pool pays once
before its first shard simulates. scaling_2_workers_bound = (R + 4 S) / (R + 2 S), with R
= worker_ready_s and S a shard's wall time in this process (seed 0): about what four
shards on two workers can reach when each worker's start is paid in full and the shards'
own work shares out perfectly, so the gap to 2 that the workers' start alone leaves.
cli_generate_s_by_workers and cli_scaling_2_workers: the same four shards of the first
scenario through the `dipa-sumo generate` command, as a user runs it (its own start-up,
its progress reports and the workers it starts included), with one and two workers: its
workers import libsumo and the exports themselves, since the command does not.
"""

from __future__ import annotations

import argparse
import importlib
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from user_command import dipa_sumo_command

from cosim.generation import ShardTask, generate_shard
from cosim.pool import START_METHODS, run_tasks, start_method
from cosim.simulation import SumoSimulation
from dipa.data.tracks import FRAME_DT_S
from dipa_sumo.commands.compute import usable_cores
from sumo_scenarios.catalog import SCENARIOS, get_scenario
from sumo_scenarios.errors import ScenarioError

WARMUP_S = 60.0
SCALING_SEEDS = [0, 1, 2, 3]
SHARD_COUNTS = (4, 8, 16)     # for scaling_2_workers_by_shards


def loop_steps_per_s(name: str, minutes: float, observe: bool) -> float:
    """Steps per second after the warm-up: SumoSimulation's steps (observe) or libsumo's own."""
    with SumoSimulation(name, minutes, warmup_s=WARMUP_S) as sim:
        sim.reset(0)
        import libsumo  # the simulation reset started, after it set SUMO_HOME

        n = sim.end_frame - sim.frame
        t = time.perf_counter()
        for _ in range(n):
            if observe:
                sim.step(record=False)
            else:
                libsumo.simulationStep()
        return n / (time.perf_counter() - t)


def shard_seconds(name: str, minutes: float, seeds: list[int], workers: int,
                  method: str | None = None) -> tuple[float, int]:
    """Wall time and rows of generating shards: in this process (workers 0) or in a pool
    whose workers start by `method` (default: cosim.pool.start_method's choice)."""
    with tempfile.TemporaryDirectory() as out:
        tasks = [ShardTask(name, s, minutes, out, warmup_s=WARMUP_S) for s in seeds]
        t = time.perf_counter()
        results = run_tasks(generate_shard, tasks, backend="sequential" if workers == 0 else "process",
                            workers=workers, method=method)
        wall = time.perf_counter() - t
    rows = sum(r.get("vehicle_rows", 0) + r.get("pedestrian_rows", 0) for r in results)
    return wall, rows


def _started(_: object) -> None:
    """A task that does nothing: a worker that runs it has imported this module."""


def _ready(_: object) -> None:
    """A task that imports what a shard needs besides this module, and does nothing else."""
    from sumo_scenarios.install import sumo_home
    sumo_home()     # libsumo needs SUMO_HOME
    for name in ("cosim.export", "cosim.lanelet2_export", "libsumo"):
        importlib.import_module(name)


def worker_start_seconds(task: Callable[[object], None] = _started, method: str | None = None) -> float:
    t = time.perf_counter()
    run_tasks(task, [None], backend="process", workers=1, method=method)
    return time.perf_counter() - t


def medians_by_workers(seconds: Callable[[int], float], repeats: int) -> dict[int, float]:
    """Median of seconds(workers) for one and for two workers, timed alternately."""
    runs: dict[int, list[float]] = {1: [], 2: []}
    for _ in range(repeats):
        for workers, walls in runs.items():
            walls.append(seconds(workers))
    return {workers: statistics.median(walls) for workers, walls in runs.items()}


def scaling_2_workers(name: str, minutes: float, seeds: list[int], repeats: int, method: str | None = None) -> float:
    """Wall time of the shards with one worker / with two (medians)."""
    walls = medians_by_workers(lambda workers: shard_seconds(name, minutes, seeds, workers, method)[0], repeats)
    return walls[1] / walls[2]


def cli_generate_seconds(name: str, minutes: float, workers: int) -> float:
    """Wall seconds of `dipa-sumo generate` of the SCALING_SEEDS shards in a new process."""
    command = dipa_sumo_command()
    seeds = ",".join(str(s) for s in SCALING_SEEDS)
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        subprocess.run(command + ["generate", "--scenario", name, "--seeds", seeds, "--minutes", str(minutes),
                                  "--warmup", str(WARMUP_S), "--out", out, "--workers", str(workers)],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return time.perf_counter() - t


def cli_figures(name: str, minutes: float, repeats: int) -> dict:
    """The cli_* figures: `dipa-sumo generate` of the SCALING_SEEDS shards, one and two workers."""
    cli = medians_by_workers(lambda workers: cli_generate_seconds(name, minutes, workers), repeats)
    return {"cli_scenario": name, "cli_generate_s_by_workers": cli, "cli_scaling_2_workers": cli[1] / cli[2]}


def cli_line(figures: dict) -> str:
    cli = figures["cli_generate_s_by_workers"]
    return (f"`dipa-sumo generate` of {len(SCALING_SEEDS)} {figures['cli_scenario']} shards: {cli[1]:.1f} s with "
            f"one worker, {cli[2]:.1f} s with two ({figures['cli_scaling_2_workers']:.2f}x)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--minutes", type=float, default=5.0, help="recorded minutes per shard")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", action="append", help="default: every scenario")
    parser.add_argument("--cli-only", action="store_true",
                        help="time only the `dipa-sumo generate` runs (the cli_* figures) of the first scenario")
    parser.add_argument("--start-method", choices=START_METHODS, default=None,
                        help="how the library-level pools start their workers (default: what "
                             "cosim.pool.start_method picks here); the command always picks its own")
    args = parser.parse_args()
    if args.repeats < 1 or not args.minutes > 0:
        parser.error(f"--repeats {args.repeats} --minutes {args.minutes:g}: "
                     "need at least 1 repeat and positive minutes")
    names = args.scenario or list(SCENARIOS)
    for name in names:     # built in or imported with `import-map`
        try:
            get_scenario(name)
        except ScenarioError as exc:
            parser.error(f"--scenario: {exc}")
    if args.cli_only:
        out = {"device": "cpu", "minutes": args.minutes, "repeats": args.repeats,
               **cli_figures(names[0], args.minutes, args.repeats)}
        print(json.dumps(out, indent=2) if args.json else cli_line(out))
        return
    sim_s = args.minutes * 60.0
    per: dict[str, dict] = {}
    for name in names:
        bare, observed = (statistics.median(loop_steps_per_s(name, args.minutes, observe) for _ in range(args.repeats))
                          for observe in (False, True))
        one = [shard_seconds(name, args.minutes, [0], 0) for _ in range(args.repeats)]
        wall1 = statistics.median(w for w, _ in one)
        rows = one[0][1]
        # end-to-end includes warm-up, network build check and csv writing: compare steps fairly
        steps = (sim_s + WARMUP_S) / FRAME_DT_S
        per[name] = {
            "bare_steps_per_s": bare, "observed_steps_per_s": observed, "shard_steps_per_s": steps / wall1,
            "realtime_factor": sim_s / wall1, "rows_per_s": rows / wall1,
            "export_overhead_ratio": bare / (steps / wall1), "observation_overhead_ratio": bare / observed,
            "shard_s": wall1,
        }
    # timed once this process has simulated and exported, as it has when the pools below
    # start: a forked worker inherits those imports, a spawned one pays them again
    method = args.start_method or start_method()
    start_s = statistics.median(worker_start_seconds(method=method) for _ in range(args.repeats))
    ready_s = statistics.median(worker_start_seconds(_ready, method) for _ in range(args.repeats))
    for name, v in per.items():
        v["scaling_2_workers"] = scaling_2_workers(name, args.minutes, SCALING_SEEDS, args.repeats, method)
        v["scaling_2_workers_bound"] = (ready_s + 4 * v["shard_s"]) / (ready_s + 2 * v["shard_s"])
    by_shards = {len(SCALING_SEEDS): per[names[0]]["scaling_2_workers"]}
    for n in SHARD_COUNTS:
        if n not in by_shards:
            by_shards[n] = scaling_2_workers(names[0], args.minutes, list(range(n)), args.repeats, method)
    cli = cli_figures(names[0], args.minutes, args.repeats)
    summary = {k: statistics.median(v[k] for v in per.values())
               for k in ("realtime_factor", "export_overhead_ratio", "observation_overhead_ratio", "scaling_2_workers",
                         "scaling_2_workers_bound")}
    # SUMO runs on the CPU only; the cores are what the worker scaling can use
    out = {**summary, "device": "cpu", "cores": usable_cores(), "minutes": args.minutes, "repeats": args.repeats,
           "start_method": method, "worker_start_s": start_s, "worker_ready_s": ready_s,
           "scaling_2_workers_by_shards": by_shards, **cli, "per_scenario": per}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"device: cpu (SUMO), {out['cores']} cores; the pools' workers are {method}ed")
    print(f"{'scenario':<20} {'bare steps/s':>12} {'observed':>9} {'shard steps/s':>13} {'sim s/wall s':>12} "
          f"{'rows/s':>9} {'overhead':>8} {'2-worker x':>10}")
    for name, v in per.items():
        print(f"{name:<20} {v['bare_steps_per_s']:>12.0f} {v['observed_steps_per_s']:>9.0f} "
              f"{v['shard_steps_per_s']:>13.0f} {v['realtime_factor']:>12.0f} {v['rows_per_s']:>9.0f} "
              f"{v['export_overhead_ratio']:>8.2f} {v['scaling_2_workers']:>10.2f}")
    print(f"median over scenarios: realtime factor {summary['realtime_factor']:.0f}, export overhead "
          f"{summary['export_overhead_ratio']:.2f}x (reading the states {summary['observation_overhead_ratio']:.2f}x), "
          f"2-worker scaling {summary['scaling_2_workers']:.2f}x; a worker starts in {start_s:.2f} s")
    print(f"a worker is ready to simulate after {ready_s:.2f} s, against {args.minutes:g}-minute shards of "
          f"{statistics.median(v['shard_s'] for v in per.values()):.2f} s (median): "
          f"that start caps four of them on two workers at about {summary['scaling_2_workers_bound']:.2f}x")
    print(f"2-worker scaling of {names[0]} by shard count: "
          + ", ".join(f"{n} shards {r:.2f}x" for n, r in by_shards.items()))
    print(cli_line(out))


if __name__ == "__main__":
    main()
