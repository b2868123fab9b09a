"""Featuriser speed on scenes of many agents (figures, not a timed test).

Prints featurise_ms_by_agents: milliseconds to cut the scene form (dipa.data.scenes.
make_scene: every agent a target with its 20 nearest neighbours within 50 m) of one frame
of synthetic traffic at a busy junction's density (one agent per 200 m^2), for 100 ... 10 000
agents; and the ratio of 10 000 to 1 000 agents (10 for a cost linear in agents, 100 for
one that compares every pair). neighbour_ms_by_pairs: the neighbour search of such a
frame alone, every agent a target, through the grid and through the comparison of every
pair, by targets x agents (the measure behind dipa.data.neighbours.DENSE_NEIGHBOUR_PAIRS,
up to which the search compares every pair).

    python benchmarks/bench_featurise.py [--json] [--repeats N]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from synthetic_scenes import HISTORY_FRAMES, synthetic_tracks

from dipa.data import neighbours
from dipa.data.instances import WindowConfig
from dipa.data.scenes import make_scene
from dipa.data.track_columns import TrackColumns

AGENT_COUNTS = (100, 1000, 3000, 10000)
NEIGHBOUR_AGENT_COUNTS = (100, 150, 200, 250, 300, 350, 400)


def scene_ms(agents: int, repeats: int) -> float:
    cols = TrackColumns.from_table(synthetic_tracks(agents))
    times = []
    for _ in range(repeats):
        fresh = dataclasses.replace(cols)      # as each prediction tick's: no row index built yet
        start = time.perf_counter()
        make_scene(fresh, WindowConfig(), frame=HISTORY_FRAMES - 1)
        times.append(1000 * (time.perf_counter() - start))
    return statistics.median(times)


def neighbour_ms(agents: int, repeats: int) -> dict[str, float]:
    """Median ms of one frame's neighbour search by the grid and by every pair."""
    cols = TrackColumns.from_table(synthetic_tracks(agents))
    rows = np.flatnonzero(cols.frame == HISTORY_FRAMES - 1)
    targets, t0 = cols.track_code[rows], np.full(len(rows), HISTORY_FRAMES - 1)
    times: dict[str, list[float]] = {"grid": [], "every_pair": []}
    cfg = WindowConfig()
    default = neighbours.DENSE_NEIGHBOUR_PAIRS
    try:
        for _ in range(repeats):     # the two searches alternate, so a slow spell hits both
            for search, limit in (("grid", 0), ("every_pair", len(targets) * len(rows))):
                neighbours.DENSE_NEIGHBOUR_PAIRS = limit
                start = time.perf_counter()
                neighbours.neighbour_codes(cols, cols.index, targets, t0, cfg.max_neighbours, cfg.neighbour_radius_m)
                times[search].append(1000 * (time.perf_counter() - start))
    finally:
        neighbours.DENSE_NEIGHBOUR_PAIRS = default
    return {search: statistics.median(t) for search, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    ms = {a: scene_ms(a, args.repeats) for a in AGENT_COUNTS}
    out = {"featurise_ms_by_agents": ms, "featurise_ratio_10000_to_1000": ms[10000] / ms[1000],
           "dense_neighbour_pairs": neighbours.DENSE_NEIGHBOUR_PAIRS,
           "neighbour_ms_by_pairs": {a * a: neighbour_ms(a, 10 * args.repeats) for a in NEIGHBOUR_AGENT_COUNTS}}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    for a, v in ms.items():
        print(f"scene of {a:>5} agents: {v:8.1f} ms")
    print(f"10 000 / 1 000 agents: {out['featurise_ratio_10000_to_1000']:.1f}x (10x is linear)")
    print(f"one frame's neighbour search (every pair compared up to {out['dense_neighbour_pairs']} pairs):")
    for pairs, v in out["neighbour_ms_by_pairs"].items():
        print(f"  {pairs:>6} target-agent pairs: grid {v['grid']:.3f} ms, every pair {v['every_pair']:.3f} ms")


if __name__ == "__main__":
    main()
