"""What the 95 % intervals cost (figures, not a timed test).

Prints, for N predictions of K = 6 modes over 30 steps in C clusters: the median seconds
of a whole summary (metrics, per-cluster sums and the cluster bootstrap of every headline
metric), of the same summary with one cluster (no bootstrap) as the baseline in the same
run, their ratio (intervals_overhead), and the seconds of the bootstrap alone and of the
paired differences of two predictors.

    python benchmarks/bench_intervals.py [--json] [--instances N] [--clusters C] [--repeats N]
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
from benchmarks.bench_metrics import predictions
from dipa.eval.summary import MetricsAccumulator, paired_differences, summary_of


def median_s(fn, repeats: int) -> float:
    fn()                                          # warm-up
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument("--instances", type=int, default=50_000)
    parser.add_argument("--clusters", type=int, default=500, help="clusters (30 s blocks offline)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if min(args.instances, args.clusters, args.repeats) < 1:
        parser.error("--instances, --clusters and --repeats must be at least 1")
    tp = predictions(args.instances, 6)
    clusters = np.repeat(np.arange(args.clusters), -(-args.instances // args.clusters))[:args.instances].astype(str)

    def summary(keys: np.ndarray | None) -> MetricsAccumulator:
        acc = MetricsAccumulator()
        acc.add(tp, keys)
        acc.result()
        return acc

    acc = summary(clusters)
    other = MetricsAccumulator()
    other.add(predictions(args.instances, 6, seed=1), clusters)
    out = {"instances": args.instances, "clusters": args.clusters, "K": 6,
           "summary_s": median_s(lambda: summary(clusters), args.repeats),
           "summary_one_cluster_s": median_s(lambda: summary(None), args.repeats),
           "bootstrap_s": median_s(lambda: summary_of(acc.sums, 6), args.repeats),
           "paired_s": median_s(lambda: paired_differences({"a": acc.sums, "b": other.sums}), args.repeats)}
    out["intervals_overhead"] = out["summary_s"] / out["summary_one_cluster_s"]
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"{args.instances} predictions (K=6, 30 steps) in {args.clusters} clusters: summary with intervals "
          f"{out['summary_s']:.2f} s, with one cluster (no bootstrap) {out['summary_one_cluster_s']:.2f} s "
          f"({out['intervals_overhead']:.2f}x); the bootstrap alone {out['bootstrap_s']:.2f} s, paired differences "
          f"of two predictors {out['paired_s']:.2f} s")


if __name__ == "__main__":
    main()
