"""DiPA inference and training speed on this machine (figures, not a timed test).

Prints, for DiPA (K = 6, 30 future steps, hidden 64) on synthetic straight-driving traffic
built by the real featuriser:

- latency_ms_20_agents: one call predicting 20 agents jointly (the paper's 16 ms per call is
  on a 2080Ti GPU), and the constant-velocity baseline's in the same run;
  latency_ms_20_agents_lanes: the map-aware network (DiPAConfig.lanes) on the same agents
  with 12 lane pieces each from a street grid, and lanes_latency_ratio against the first;
  latency_ms_by_agents_lanes: the scenes below, map-aware;
- latency_ms_by_agents: one call predicting every agent of a scene of 20 ... 200 agents,
  each with its own 20 nearest neighbours within 50 m (the online workload: cost linear in
  agents), and joint_latency_ms_by_agents, all of them as one instance (quadratic);
  latency_ms_by_agents_online_threads: the scenes again with the torch threads simulate
  runs its online loop with (online_threads);
- agents_per_s_batched: agent predictions per second in batches of 64 x 20 joint agents,
  and scene_agents_per_s for a 1000-agent scene; eval_targets_per_s: targets per second
  in evaluation's batches (256 x 21 agents, targets only); each batch split as the
  predictor splits it (pairs_per_call) and, as the baseline (_one_call), in one call;
- train_instances_per_s (64 x 21 agents) and train_instances_per_s_10_agents (64 x 10);
  train_instances_per_s_real_counts with agent counts as in generated data (mean 6), a step
  as the trainer takes it (collating included) on random batches padded to their widest,
  and _bucketed on the same batches each split into groups of similar agent counts
  (--bucket, dipa.training.sampling.width_groups), and loader_ms_per_batch[_bucketed]:
  drawing, gathering and collating one such batch (its groups).
  Training steps run with the trainer's optimiser (make_optimizer) and denormal numbers
  flushed to zero, as the trainer runs them; fused_optimizer_speedup_10_agents is the
  10-agent step with AdamW's loop over the parameter tensors (its baseline, steps
  interleaved) over the step with the fused one.

    python benchmarks/bench_inference.py [--json] [--repeats N] [--threads N] [--device cpu|cuda|auto]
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
sys.path.insert(0, str(Path(__file__).resolve().parent))
from synthetic_scenes import joint_batch, joint_instances, real_like_agent_counts, scene_batch

from dipa.data.batch import collate
from dipa.model.config import DiPAConfig
from dipa.model.losses import batch_loss
from dipa.model.network import DiPA
from dipa.model.predictor import DiPAPredictor
from dipa.predictors.constant_velocity import ConstantVelocity
from dipa.runtime.devices import resolve_device, synchronise
from dipa.training.denormals import denormals_flushed
from dipa.training.sampling import BatchSampler, width_groups
from dipa.training.trainer import TrainConfig, backpropagate_batch, make_optimizer
from dipa_sumo.commands.compute import ONLINE_THREADS

PAPER_MS_20_AGENTS_GPU = 16.0
AGENT_COUNTS = (20, 50, 100, 200)
REAL_COUNT_BATCHES = 32      # batches of 64 in the pool of real-like agent counts


def median_ms(fn, repeats: int, device: torch.device, warmup: int = 5) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        synchronise(device)
        t = time.perf_counter()
        fn()
        synchronise(device)
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def backpropagate_step(model: DiPA, batch, opt: torch.optim.Optimizer) -> None:
    """One training step on a collated batch, without the trainer's loader."""
    terms = batch_loss(model, batch, model.cfg)
    opt.zero_grad()
    terms.total.backward()
    opt.step()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument("--repeats", type=int, default=100)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's own)")
    parser.add_argument("--device", default="cpu", help="cpu, cuda or auto (default: cpu)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    torch.manual_seed(0)
    model = DiPA(DiPAConfig()).to(device)
    predictor = DiPAPredictor(model)
    cv = ConstantVelocity(30)
    out: dict = {"device": str(device), "threads": torch.get_num_threads()}
    few = max(args.repeats // 4, 5)

    one = joint_batch(20).to(device)
    out["latency_ms_20_agents"] = median_ms(lambda: predictor.predict(one), args.repeats, device)
    cpu_one = joint_batch(20)
    out["cv_latency_ms_20_agents"] = median_ms(lambda: cv.predict(cpu_one), args.repeats, torch.device("cpu"))
    out["ratio_to_cv"] = out["latency_ms_20_agents"] / out["cv_latency_ms_20_agents"]
    out["ratio_to_paper_16ms_gpu"] = out["latency_ms_20_agents"] / PAPER_MS_20_AGENTS_GPU
    torch.manual_seed(0)
    map_aware = DiPAPredictor(DiPA(DiPAConfig(lanes=True)).to(device))
    one_lanes = joint_batch(20, lanes=True).to(device)
    out["latency_ms_20_agents_lanes"] = median_ms(lambda: map_aware.predict(one_lanes), args.repeats, device)
    out["lanes_latency_ratio"] = out["latency_ms_20_agents_lanes"] / out["latency_ms_20_agents"]
    lane_scenes = {a: scene_batch(a, lanes=True).to(device) for a in AGENT_COUNTS}
    out["latency_ms_by_agents_lanes"] = {a: median_ms(lambda s=s: map_aware.predict_scene(s), few, device)
                                         for a, s in lane_scenes.items()}
    scenes = {a: scene_batch(a).to(device) for a in AGENT_COUNTS}
    out["latency_ms_by_agents"] = {a: median_ms(lambda s=s: predictor.predict_scene(s), few, device)
                                   for a, s in scenes.items()}
    out["latency_ratio_200_to_20"] = out["latency_ms_by_agents"][200] / out["latency_ms_by_agents"][20]
    threads = torch.get_num_threads()
    torch.set_num_threads(ONLINE_THREADS)
    out["online_threads"] = ONLINE_THREADS
    out["latency_ms_by_agents_online_threads"] = {a: median_ms(lambda s=s: predictor.predict_scene(s), few, device)
                                                  for a, s in scenes.items()}
    torch.set_num_threads(threads)
    joint = {a: joint_batch(a).to(device) for a in AGENT_COUNTS}
    out["joint_latency_ms_by_agents"] = {a: median_ms(lambda b=b: predictor.predict(b), few, device)
                                         for a, b in joint.items()}
    batched = joint_batch(20, instances=64).to(device)
    ms = median_ms(lambda: predictor.predict(batched), max(args.repeats // 5, 5), device)
    out["agents_per_s_batched"] = 64 * 20 / (ms / 1e3)
    big = scene_batch(1000).to(device)
    ms = median_ms(lambda: predictor.predict_scene(big), max(args.repeats // 10, 3), device)
    out["scene_agents_per_s"] = 1000 / (ms / 1e3)

    with denormals_flushed():      # as dipa.training.trainer trains
        model.train()
        opt = make_optimizer(model, TrainConfig())     # the trainer's optimiser
        for agents in (21, 10):  # a full neighbour set, and a typical intersection instance
            train_batch = joint_batch(agents, instances=64, seed=1).to(device)

            def step(batch=train_batch) -> None:
                backpropagate_step(model, batch, opt)

            key = "train_instances_per_s" + ("" if agents == 21 else f"_{agents}_agents")
            out[key] = 64 / (median_ms(step, max(args.repeats // 5, 5), device) / 1e3)
        # the fused optimiser's baseline in the same run: AdamW's loop over the parameter
        # tensors, its steps interleaved with the fused one's on the 10-agent batch
        recipe = TrainConfig()
        loop_opt = torch.optim.AdamW(model.parameters(), lr=recipe.learning_rate, weight_decay=recipe.weight_decay,
                                     foreach=False, fused=False)
        ten_agents = joint_batch(10, instances=64, seed=1).to(device)
        times: dict = {"fused": [], "loop": []}
        for repeat in range(-5, max(args.repeats // 5, 5)):       # five of each to warm up
            for label, optimiser in (("fused", opt), ("loop", loop_opt)):
                synchronise(device)
                t = time.perf_counter()
                backpropagate_step(model, ten_agents, optimiser)
                synchronise(device)
                if repeat >= 0:
                    times[label].append(time.perf_counter() - t)
        out["fused_optimizer_speedup_10_agents"] = statistics.median(times["loop"]) / statistics.median(times["fused"])
        pool = joint_instances(real_like_agent_counts(64 * REAL_COUNT_BATCHES), seed=2)
        sampler = BatchSampler([pool], 64)
        parts = list(sampler.epoch(0, 0))
        for by_width in (False, True):
            def load(by_width=by_width) -> None:    # the loader's share of a step: drawing, gathering, collating
                for part in sampler.epoch(0, 0):
                    for index in width_groups(part) if by_width else [None]:
                        collate(part, index)

            out["loader_ms_per_batch" + ("_bucketed" if by_width else "")] = (
                median_ms(load, 5, device, warmup=1) / len(sampler))
            steps = iter(range(10**9))

            def real_step(by_width=by_width, steps=steps) -> None:
                opt.zero_grad()
                backpropagate_batch(model, parts[next(steps) % len(parts)], model.cfg, device, 1.0, by_width, False)
                opt.step()

            # one pass over the pool's batches per repeat, so both arms see the same instances
            per_pass = median_ms(lambda: [real_step() for _ in parts], 3, device, warmup=1)
            out["train_instances_per_s_real_counts" + ("_bucketed" if by_width else "")] = len(pool) / (per_pass / 1e3)
    out["bucketing_speedup"] = (out["train_instances_per_s_real_counts_bucketed"]
                                / out["train_instances_per_s_real_counts"])

    # last, so that their large one-call allocations leave the figures above as they were:
    # batches as the predictor splits them (at most pairs_per_call agent pairs per network
    # call) and, the baseline, as one call each
    model.eval()
    one_call = DiPAPredictor(model, device=device, pairs_per_call=10**12)
    ms = median_ms(lambda: one_call.predict(batched), max(args.repeats // 5, 5), device)
    out["agents_per_s_batched_one_call"] = 64 * 20 / (ms / 1e3)
    evaluation = joint_batch(21, instances=256).to(device)    # predict_targets' batches, full neighbour sets
    for label, p in (("", predictor), ("_one_call", one_call)):
        ms = median_ms(lambda p=p: p.predict(evaluation, targets_only=True), max(args.repeats // 10, 3), device)
        out["eval_targets_per_s" + label] = 256 / (ms / 1e3)
    out["batched_split_speedup"] = out["agents_per_s_batched"] / out["agents_per_s_batched_one_call"]
    out["eval_split_speedup"] = out["eval_targets_per_s"] / out["eval_targets_per_s_one_call"]
    out["train_minutes_per_100k_instances"] = 100_000 / out["train_instances_per_s"] / 60
    out["train_minutes_per_100k_instances_10_agents"] = 100_000 / out["train_instances_per_s_10_agents"] / 60

    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"device: {out['device']}, torch threads: {out['threads']}")
    print(f"latency, 20 agents jointly, K=6, 30 steps: {out['latency_ms_20_agents']:.2f} ms (median)  "
          f"[cv {out['cv_latency_ms_20_agents']:.3f} ms, ratio {out['ratio_to_cv']:.1f}x; "
          f"paper 16 ms on GPU, ratio {out['ratio_to_paper_16ms_gpu']:.2f}]")
    print(f"latency, 20 agents jointly, map-aware (12 lane pieces each): {out['latency_ms_20_agents_lanes']:.2f} ms "
          f"(median; {out['lanes_latency_ratio']:.2f}x the map-free network's)")
    for a in AGENT_COUNTS:
        print(f"latency, scene of {a:>3} agents (20 neighbours each): {out['latency_ms_by_agents'][a]:6.2f} ms "
              f"(map-aware {out['latency_ms_by_agents_lanes'][a]:6.2f} ms);"
              f"  all {a:>3} in one instance: {out['joint_latency_ms_by_agents'][a]:6.2f} ms")
    print(f"scene latency 200 / 20 agents: {out['latency_ratio_200_to_20']:.1f}x")
    print(f"scene latency with simulate's {out['online_threads']} thread(s): " + ", ".join(
        f"{a} agents {ms:.2f} ms" for a, ms in out["latency_ms_by_agents_online_threads"].items()))
    print(f"batched (64 x 20 agents jointly): {out['agents_per_s_batched']:.0f} agent predictions/s "
          f"[{out['agents_per_s_batched_one_call']:.0f} in one call: {out['batched_split_speedup']:.2f}x]; "
          f"1000-agent scene: {out['scene_agents_per_s']:.0f} agent predictions/s")
    print(f"evaluation batches (256 x 21 agents, targets only): {out['eval_targets_per_s']:.0f} targets/s "
          f"[{out['eval_targets_per_s_one_call']:.0f} in one call: {out['eval_split_speedup']:.2f}x]")
    print(f"training (batch 64 x 21 agents): {out['train_instances_per_s']:.0f} instances/s "
          f"= {out['train_minutes_per_100k_instances']:.2f} min per 100k instances")
    print(f"training (batch 64 x 10 agents): {out['train_instances_per_s_10_agents']:.0f} instances/s "
          f"= {out['train_minutes_per_100k_instances_10_agents']:.2f} min per 100k instances; the fused optimiser "
          f"{out['fused_optimizer_speedup_10_agents']:.2f}x as fast a step as AdamW's loop over tensors")
    print(f"training, real agent counts (mean 6): {out['train_instances_per_s_real_counts']:.0f} instances/s in "
          f"random batches, {out['train_instances_per_s_real_counts_bucketed']:.0f} bucketed "
          f"({out['bucketing_speedup']:.1f}x)")
    print(f"loader (draw, gather, collate): {out['loader_ms_per_batch']:.2f} ms per batch, "
          f"{out['loader_ms_per_batch_bucketed']:.2f} ms bucketed")


if __name__ == "__main__":
    main()
