"""What-if scoring speed on this CPU (figures, not a timed test).

Prints how many candidate plans per second get their predicted conflict risk scored
against 20 neighbours (each a K = 6, 30-step mixture; the ego's plan as one mode), with
the default Monte Carlo sample count, and the median time per plan; the same for one
neighbour as the in-run reference. Freed memory is kept for reuse, as `whatif` runs
(cosim.memory_reuse; --give-memory-back is the baseline).

    python benchmarks/bench_whatif.py [--json] [--repeats N] [--give-memory-back]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from cosim.interventions import Plan
from cosim.memory_reuse import keep_freed_memory
from cosim.whatif import RISK_SAMPLES, predicted_risk
from dipa.data.tracks import FRAME_DT_S

K, T = 6, 30


def decision(neighbours: int, rng: np.random.Generator) -> dict:
    """An ego at the origin heading east at 8 m/s and `neighbours` agents around it."""
    n = neighbours + 1
    origin = np.vstack([[0.0, 0.0], rng.uniform(-25, 25, (neighbours, 2))])
    yaw = np.r_[0.0, rng.uniform(-np.pi, np.pi, neighbours)]
    t = np.arange(1, T + 1) * FRAME_DT_S
    heading = yaw[:, None, None] + rng.normal(0, 0.3, (n, K, 1))
    means = origin[:, None, None, :] + 8.0 * t[None, None, :, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
    ids = np.array([f"v{i}" for i in range(n)], dtype=object)
    return {"ego": "v0", "ego_index": 0, "ids": ids, "origin": origin, "yaw": yaw, "speed": np.full(n, 8.0),
            "sizes": (np.full(n, 4.5), np.full(n, 1.8)),
            "world": {"weights": np.full((n, K), 1.0 / K), "means": means,
                      "scales": np.broadcast_to(0.2 + 0.1 * t[None, None, :, None], (n, K, T, 2)).copy(),
                      "rho": np.zeros((n, K, T))}}


def seconds_per_plan(neighbours: int, repeats: int) -> float:
    rng = np.random.default_rng(0)
    d = decision(neighbours, rng)
    plan = Plan("keep", 8.0)
    predicted_risk(d, plan, rng)          # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        predicted_risk(d, plan, rng)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--give-memory-back", action="store_true",
                        help="leave malloc as it is, which whatif changes (cosim.memory_reuse): the baseline")
    args = parser.parse_args()
    kept = keep_freed_memory() if not args.give_memory_back else False
    many, one = seconds_per_plan(20, args.repeats), seconds_per_plan(1, args.repeats)
    result = {"plans_per_s_20_neighbours": 1.0 / many, "ms_per_plan_20_neighbours": 1e3 * many,
              "ms_per_plan_1_neighbour": 1e3 * one, "ratio_20_vs_1": many / one, "samples": RISK_SAMPLES,
              "device": "cpu", "keeps_freed_memory": kept}
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k}: {v:.3g}" if isinstance(v, float) else f"{k}: {v}")


if __name__ == "__main__":
    main()
