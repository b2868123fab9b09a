"""DiPA inference and training speed on this CPU (figures, not a timed test).

Prints the median latency of one call predicting 20 agents (K = 6, 30 future steps), the
same for the constant-velocity baseline as the in-run reference, latency at 20/50/100/200
agents, batched throughput (agent predictions per second) and training throughput
(instances per second). The paper reports 16 ms per 20-agent call on a 2080Ti GPU.

    python benchmarks/bench_inference.py [--json] [--repeats N]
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
from dipa.model.config import DiPAConfig  # noqa: E402
from dipa.model.losses import dipa_loss  # noqa: E402
from dipa.model.network import DiPA  # noqa: E402
from dipa.model.predictor import DiPAPredictor  # noqa: E402
from dipa.predictors.constant_velocity import ConstantVelocity  # noqa: E402
from tests.dipa.model.helpers import random_batch  # noqa: E402

PAPER_MS_20_AGENTS_GPU = 16.0


def median_ms(fn, repeats: int, warmup: int = 5) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument("--repeats", type=int, default=100)
    args = parser.parse_args()
    torch.manual_seed(0)
    model = DiPA(DiPAConfig())
    predictor = DiPAPredictor(model)
    cv = ConstantVelocity(30)
    out: dict = {"threads": torch.get_num_threads()}

    one = random_batch(b=1, a=20)
    out["latency_ms_20_agents"] = median_ms(lambda: predictor.predict(one), args.repeats)
    out["cv_latency_ms_20_agents"] = median_ms(lambda: cv.predict(one), args.repeats)
    out["ratio_to_cv"] = out["latency_ms_20_agents"] / out["cv_latency_ms_20_agents"]
    out["ratio_to_paper_16ms_gpu"] = out["latency_ms_20_agents"] / PAPER_MS_20_AGENTS_GPU
    out["latency_ms_by_agents"] = {
        a: median_ms(lambda b=random_batch(b=1, a=a): predictor.predict(b), max(args.repeats // 4, 5))
        for a in (20, 50, 100, 200)
    }
    batched = random_batch(b=64, a=20)
    ms = median_ms(lambda: predictor.predict(batched), max(args.repeats // 5, 5))
    out["agents_per_s_batched"] = 64 * 20 / (ms / 1e3)

    model.train()
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    for agents in (21, 10):  # a full neighbour set, and a typical intersection instance
        train_batch = random_batch(b=64, a=agents)

        def step(batch=train_batch) -> None:
            terms = dipa_loss(model(batch), batch.future, batch.future_mask, model.cfg)
            opt.zero_grad()
            terms.total.backward()
            opt.step()

        key = "train_instances_per_s" + ("" if agents == 21 else f"_{agents}_agents")
        out[key] = 64 / (median_ms(step, max(args.repeats // 5, 5)) / 1e3)
    out["train_minutes_per_100k_instances"] = 100_000 / out["train_instances_per_s"] / 60
    out["train_minutes_per_100k_instances_10_agents"] = 100_000 / out["train_instances_per_s_10_agents"] / 60

    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"torch threads: {out['threads']}")
    print(f"latency, 20 agents, K=6, 30 steps: {out['latency_ms_20_agents']:.2f} ms (median)  "
          f"[cv {out['cv_latency_ms_20_agents']:.3f} ms, ratio {out['ratio_to_cv']:.1f}x; "
          f"paper 16 ms on GPU, ratio {out['ratio_to_paper_16ms_gpu']:.2f}]")
    for a, v in out["latency_ms_by_agents"].items():
        print(f"latency, {a:>3} agents: {v:.2f} ms")
    print(f"batched (64 x 20 agents): {out['agents_per_s_batched']:.0f} agent predictions/s")
    print(f"training (batch 64 x 21 agents): {out['train_instances_per_s']:.0f} instances/s "
          f"= {out['train_minutes_per_100k_instances']:.2f} min per 100k instances")
    print(f"training (batch 64 x 10 agents): {out['train_instances_per_s_10_agents']:.0f} instances/s "
          f"= {out['train_minutes_per_100k_instances_10_agents']:.2f} min per 100k instances")


if __name__ == "__main__":
    main()
