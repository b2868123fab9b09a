"""Training at full-dataset scale (figures, not a timed test).

Generates SUMO shards until they hold at least --instances training instances (1 M by
default), windows them into the ragged store that `train` reads
(dipa.data.instance_store, in the instance cache), and trains one epoch over all of it in
a fresh process. For the baseline, another fresh process holds --subset instances drawn at
random from the store (seeded, so their agent counts are the whole set's) in memory as one
padded InstanceSet and trains one epoch over them. Both take
the trainer's own steps (batch 64, map-free DiPA, one torch thread unless --threads),
and print:

- store_instances, store_mb (on disk), in_memory_mb_per_1m (what the padded in-memory
  form of one million such instances would take);
- peak_rss_mb_store: the store process' peak resident memory over its whole epoch, and at
  its end its anonymous memory (anonymous_mb_store) and its resident pages of mapped
  files (file_pages_mb_store: the libraries it loaded); the same for the subset;
- instances_per_s_store and instances_per_s_in_memory, and their ratio
  (throughput_ratio; 1.0 = the store costs nothing).

    python benchmarks/bench_scale.py [--json] [--instances N] [--subset N] [--data DIR] [--threads N] [--steps N]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SCENARIOS = ("junction_signalised", "roundabout_2lane", "junction_priority", "t_junction", "roundabout_1lane")
MINUTES_PER_SHARD = 10


def generate(folder: Path, seeds: range) -> None:
    """Shards of every SCENARIOS for `seeds` in `folder` (resumable: existing ones are kept)."""
    command = [sys.executable, "-m", "dipa_sumo.cli", "generate", "--out", str(folder), "--seeds",
               f"{seeds.start}-{seeds.stop - 1}", "--minutes", str(MINUTES_PER_SHARD), "--workers", "2"]
    for scenario in SCENARIOS:
        command += ["--scenario", scenario]
    subprocess.run(command, check=True)


def build_store(folder: Path, target: int):
    """Shards in `folder` until the store over them holds `target` instances; the store."""
    from dipa.data.datasets import store_instances
    from dipa.data.specs import parse_spec

    seeds = 2
    while True:
        generate(folder, range(seeds))
        store = store_instances(parse_spec(f"sumo:{folder}"))
        if len(store) >= target:
            return store
        seeds = int(seeds * target / len(store)) + 1


def train_epoch(store_folder: str, subset: int | None, threads: int, steps: int | None, queue) -> None:
    """One epoch of the trainer's steps over the store (or, with `subset`, that many of its
    instances drawn at random and held in memory); puts (instances, seconds, peak RSS MB)
    on `queue`."""
    import numpy as np
    import torch

    from dipa.data.instance_store import InstanceStore
    from dipa.model.config import DiPAConfig
    from dipa.model.network import DiPA
    from dipa.training.denormals import denormals_flushed
    from dipa.training.sampling import BatchSampler
    from dipa.training.trainer import TrainConfig, backpropagate_batch, make_optimizer

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    source = InstanceStore(Path(store_folder))
    if subset is not None:
        drawn = np.random.default_rng(0).choice(len(source), min(subset, len(source)), replace=False)
        source = source.subset(np.sort(drawn))                    # one padded InstanceSet in memory
    cfg = DiPAConfig()
    model = DiPA(cfg)
    opt = make_optimizer(model, TrainConfig())
    sampler = BatchSampler([source], 64, steps_per_epoch=steps)
    seen = 0
    start = time.perf_counter()
    with denormals_flushed():
        for part in sampler.epoch(0, 0):
            opt.zero_grad()
            backpropagate_batch(model, part, cfg, torch.device("cpu"), 1.0, False, False)
            opt.step()
            seen += len(part)
    seconds = time.perf_counter() - start
    queue.put((seen, seconds, memory_mb()))


def memory_mb() -> dict[str, float]:
    """This process' peak resident memory (VmHWM: ru_maxrss would carry the peak of the
    parent that forked it across its exec), and at this moment its anonymous memory and
    its resident pages of mapped files, in MB."""
    status = {line.split(":")[0]: int(line.split()[1]) / 1024 for line in
              Path("/proc/self/status").read_text().splitlines() if line.startswith(("VmHWM", "RssAnon", "RssFile"))}
    return {"peak": status.get("VmHWM", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
            "anonymous_end": status.get("RssAnon", float("nan")), "file_end": status.get("RssFile", float("nan"))}


def in_fresh_process(*args) -> tuple[int, float, dict[str, float]]:
    context = multiprocessing.get_context("spawn")     # peak RSS of this arm alone
    queue = context.Queue()
    process = context.Process(target=train_epoch, args=(*args, queue))
    process.start()
    result = queue.get()
    process.join()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    parser.add_argument("--instances", type=int, default=1_000_000, help="training instances to generate and store")
    parser.add_argument("--subset", type=int, default=50_000, help="instances of the in-memory baseline")
    parser.add_argument("--data", type=Path, default=Path("data/bench_scale"), help="where the shards go (kept)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--steps", type=int, default=None,
                        help="steps of the store's epoch (default: a whole pass over every instance)")
    args = parser.parse_args()
    import numpy as np

    store = build_store(args.data, args.instances)
    disk = sum(f.stat().st_size for f in store.folder.iterdir())
    sample = store.subset(np.arange(min(1000, len(store))))
    # bytes per instance padded to the store's widest, as one InstanceSet of them all holds
    per_instance = sum(a.nbytes / len(sample) * (store.width / sample.width if a.ndim >= 2 and
                                                 a.shape[1] == sample.width and name not in ("origin", "target_end")
                                                 else 1.0)
                       for name, a in sample.rows().items())
    out = {"store_instances": len(store), "store_mb": disk / 2**20, "in_memory_mb_per_1m": per_instance * 1e6 / 2**20,
           "threads": args.threads}
    seen, seconds, rss = in_fresh_process(str(store.folder), args.subset, args.threads, None)
    out.update(in_memory_instances=seen, instances_per_s_in_memory=seen / seconds, peak_rss_mb_in_memory=rss["peak"],
               anonymous_mb_in_memory=rss["anonymous_end"], file_pages_mb_in_memory=rss["file_end"])
    seen, seconds, rss = in_fresh_process(str(store.folder), None, args.threads, args.steps)
    out.update(store_epoch_instances=seen, instances_per_s_store=seen / seconds, peak_rss_mb_store=rss["peak"],
               anonymous_mb_store=rss["anonymous_end"], file_pages_mb_store=rss["file_end"])
    out["throughput_ratio"] = out["instances_per_s_store"] / out["instances_per_s_in_memory"]
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"store: {out['store_instances']} instances, {out['store_mb']:.0f} MB on disk "
          f"(padded in memory: {out['in_memory_mb_per_1m']:.0f} MB per million)")
    for arm, what in (("in_memory", f"in memory, {out['in_memory_instances']} instances"),
                      ("store", f"store, an epoch of {out['store_epoch_instances']} instances")):
        print(f"{what}: {out[f'instances_per_s_{arm}']:.0f} instances/s, peak RSS {out[f'peak_rss_mb_{arm}']:.0f} MB "
              f"(at the end: {out[f'anonymous_mb_{arm}']:.0f} MB anonymous, {out[f'file_pages_mb_{arm}']:.0f} MB of "
              "mapped files)")
    print(f"throughput ratio {out['throughput_ratio']:.2f}")


if __name__ == "__main__":
    main()
