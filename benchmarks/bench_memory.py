"""Memory of a long co-simulation run (figures, not a timed test).

Runs `simulate`'s loop (run_online) on the busy junction with constant velocity and with
DiPA predicting every vehicle every 1 s, sampling the resident set size (RSS) every
simulated minute; prints MB per simulated minute (least-squares slope from the third
recorded minute on, after the first predictions have been scored, written and spilled)
and the peak RSS while the outputs are written.

    python benchmarks/bench_memory.py [--json] [--minutes M] [--predictor cv|dipa ...] [--threads N]
                                      [--give-memory-back] [--in-process]

The runs go as simulate's do: torch on its threads unless --threads says otherwise, freed
memory kept for reuse (cosim.memory_reuse) unless --give-memory-back, and prediction in a
worker process beside the simulation where it can be forked (cosim.prediction_worker)
unless --in-process. With a worker, each sample is the RSS of both processes (the pages
they still share counted twice: a constant, which leaves the slope as it is), and
worker_mb_per_simulated_minute is the worker's own slope and worker_peak_rss_mb the largest
peak of the runs' workers so far.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cosim import online_run
from cosim.memory_reuse import keep_freed_memory
from cosim.simulation import SumoSimulation
from dipa.data.instances import WindowConfig
from dipa.data.tracks import FRAMES_PER_MINUTE
from dipa.model.config import DiPAConfig
from dipa.model.network import DiPA
from dipa.model.predictor import DiPAPredictor
from dipa.predictors.constant_velocity import ConstantVelocity
from dipa_sumo.commands.compute import ONLINE_THREADS

SCENARIO, RATE_SCALE, WARMUP_S = "junction_signalised", 3.5, 120.0


def rss_mb(pid: int | str = "self") -> float:
    with open(f"/proc/{pid}/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def worker_rss_mb() -> float:
    """The RSS of this process's prediction worker (0 without one)."""
    return sum(rss_mb(child.pid) for child in mp.active_children())


def measure(predictor, minutes: float, worker: bool | None) -> dict:
    samples: list[tuple[float, float, float]] = []    # minute, MB in all, MB in the worker
    step = SumoSimulation.step

    def sampled_step(self, record: bool = True) -> None:
        step(self, record)
        if record and self.frame % FRAMES_PER_MINUTE == 0:
            worker_mb = worker_rss_mb()
            samples.append((self.frame / FRAMES_PER_MINUTE, rss_mb() + worker_mb, worker_mb))

    SumoSimulation.step = sampled_step
    try:
        with tempfile.TemporaryDirectory() as out, SumoSimulation(SCENARIO, minutes, warmup_s=WARMUP_S,
                                                                  rate_scale=RATE_SCALE) as sim:
            result = online_run.run_online(sim, {"p": predictor}, WindowConfig(), seed=0, out_dir=Path(out),
                                           progress=False, worker=worker)
    finally:
        SumoSimulation.step = step
    t, mb, worker_mb = np.array(samples).T
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    worker_peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024 if result.worker else None
    steady = slice(2, None) if len(t) > 3 else slice(None)
    return {"mb_per_simulated_minute": float(np.polyfit(t[steady], mb[steady], 1)[0]),
            "rss_mb_at_end_of_run": float(mb[-1]),
            "peak_rss_mb": float(peak), "worker": result.worker,
            "worker_peak_rss_mb": worker_peak,
            "worker_mb_per_simulated_minute": float(np.polyfit(t[steady], worker_mb[steady], 1)[0]) if result.worker
            else None, "samples": [[float(a), round(float(b), 1)] for a, b, _ in samples]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--threads", type=int, default=ONLINE_THREADS,
                        help="torch threads (default: %(default)s, what simulate uses without --threads)")
    parser.add_argument("--in-process", action="store_true",
                        help="predict in the simulation's process, not in simulate's worker beside it: the baseline")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--predictor", action="append", choices=["cv", "dipa"], help="default: both, one run each")
    parser.add_argument("--give-memory-back", action="store_true",
                        help="leave malloc as it is, which simulate changes (cosim.memory_reuse): the baseline")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    kept = keep_freed_memory() if not args.give_memory_back else False     # as simulate runs
    torch.manual_seed(0)
    make = {"cv": lambda: ConstantVelocity(30), "dipa": lambda: DiPAPredictor(DiPA(DiPAConfig()))}
    out = {"scenario": SCENARIO, "rate_scale": RATE_SCALE, "minutes": args.minutes, "keeps_freed_memory": kept,
           "threads": torch.get_num_threads(),
           "runs": {name: measure(make[name](), args.minutes, False if args.in_process else None)
                    for name in (args.predictor or ["cv", "dipa"])}}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    for name, r in out["runs"].items():
        print(f"{name}: {r['mb_per_simulated_minute']:.1f} MB per simulated minute, {r['rss_mb_at_end_of_run']:.0f} MB "
              f"at the end of {args.minutes:g} min, peak {r['peak_rss_mb']:.0f} MB while writing"
              + (f" (of which the worker {r['worker_mb_per_simulated_minute']:.1f} MB per minute; its peak "
                 f"{r['worker_peak_rss_mb']:.0f} MB)" if r["worker"] else ""))


if __name__ == "__main__":
    main()
