"""Scoring speed of the metrics (figures, not a timed test).

Prints, for K = 6 modes (DiPA) and K = 1 (constant velocity) over 30 steps: predictions
scored per second by `instance_metrics` (every metric of every prediction, in float64, as
`evaluate` and the online scorer compute them), in passes of METRIC_PASS_VALUES values
(the default) and, as the baseline in the same run, in one pass per SUMMARY_CHUNK, with
the ratio of the two (pass_speedup_k<K>).

    python benchmarks/bench_metrics.py [--json] [--repeats N] [--threads N]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from dipa.eval import summary as metrics_summary
from dipa.eval.evaluation import TargetPredictions

STEPS = 30


def predictions(n: int, k: int, seed: int = 0) -> TargetPredictions:
    """n random walks of k modes (float32, as predictors give them) around a random walk."""
    g = torch.Generator().manual_seed(seed)
    mu = torch.randn(n, k, STEPS, 2, generator=g).cumsum(2)
    sigma = torch.rand(n, k, STEPS, 2, generator=g) + 0.1
    rho = (torch.rand(n, k, STEPS, generator=g) - 0.5) * 1.8
    weights = torch.softmax(torch.randn(n, k, generator=g), -1)
    gt = torch.randn(n, STEPS, 2, generator=g).cumsum(1)
    return TargetPredictions(mu, sigma, rho, weights, gt, torch.ones(n, STEPS, dtype=torch.bool),
                             torch.rand(n, generator=g) * 6.28, torch.rand(n, generator=g) * 15)


def per_s(tp: TargetPredictions, pass_values: int, repeats: int) -> float:
    """Median predictions scored per second with passes of `pass_values`."""
    default = metrics_summary.METRIC_PASS_VALUES
    metrics_summary.METRIC_PASS_VALUES = pass_values
    try:
        metrics_summary.instance_metrics(tp)                  # warm-up
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            metrics_summary.instance_metrics(tp)
            times.append(time.perf_counter() - t)
    finally:
        metrics_summary.METRIC_PASS_VALUES = default
    return len(tp.mu) / statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's own)")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats}: must be at least 1")
    if args.threads:
        torch.set_num_threads(args.threads)
    chunk = metrics_summary.SUMMARY_CHUNK
    out: dict = {"threads": torch.get_num_threads(), "instances": chunk,
                 "metric_pass_values": metrics_summary.METRIC_PASS_VALUES}
    for k in (6, 1):
        tp = predictions(chunk, k)
        # the two arms alternate, so that a slow spell of a shared machine hits both
        passes, whole = [], []
        for _ in range(3):
            passes.append(per_s(tp, metrics_summary.METRIC_PASS_VALUES, args.repeats))
            whole.append(per_s(tp, chunk * k * STEPS, args.repeats))
        out[f"predictions_per_s_k{k}"] = statistics.median(passes)
        out[f"predictions_per_s_k{k}_one_pass"] = statistics.median(whole)
        out[f"pass_speedup_k{k}"] = statistics.median(p / w for p, w in zip(passes, whole))
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"torch threads: {out['threads']}; {chunk} predictions of 30 steps")
    for k in (6, 1):
        print(f"K={k}: {out[f'predictions_per_s_k{k}']:.0f} predictions/s in passes of "
              f"{out['metric_pass_values']} values, {out[f'predictions_per_s_k{k}_one_pass']:.0f} in one pass "
              f"({out[f'pass_speedup_k{k}']:.2f}x)")


if __name__ == "__main__":
    main()
