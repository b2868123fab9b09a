"""Process exit time with and without the collector's exit passes (figures, not a timed test).

A new Python process holds what one kind of process of this project holds, prints the
time and ends; its exit time is from that print until its parent sees it gone. Two
variants, run alternately: `plain`, and `frozen`, which first calls
cosim.garbage_collection.no_collection_at_exit, as the pool's workers and the `dipa-sumo`
command do.

    python benchmarks/bench_exit.py [--json] [--repeats R]

exit_s: median seconds per kind and variant; exit_ratio = plain / frozen (how many times
faster the exit is). Kinds: `generation_worker` (has generated one short shard, so it
holds what a `generate` worker holds: libsumo, pandas, the exports), `training` (has
imported the `dipa-sumo train` command's module: torch, pandas and the model).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SETUPS = {
    "generation_worker": "import tempfile; from cosim.generation import ShardTask, generate_shard; "
                         "out = tempfile.TemporaryDirectory(); "
                         "generate_shard(ShardTask('roundabout_1lane', 0, 0.1, out.name, warmup_s=0.0)); out.cleanup()",
    "training": "import dipa_sumo.commands.train",
}
FREEZE = "from cosim.garbage_collection import no_collection_at_exit; no_collection_at_exit()"


def exit_seconds(setup: str, frozen: bool) -> float:
    """Seconds from a child's last line to its end, as this process sees it."""
    code = f"import sys, time; sys.path.insert(0, {str(ROOT)!r}); {setup}\n"
    if frozen:
        code += FREEZE + "\n"
    code += "print(time.time(), flush=True)\n"
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    line = child.stdout.readline()
    child.wait()
    ended = time.time()
    if child.returncode != 0:
        raise SystemExit(f"bench_exit: the child running {setup!r} failed (exit {child.returncode}); "
                         "its error is above")
    return ended - float(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats}: must be at least 1")
    out: dict[str, dict] = {}
    for name, setup in SETUPS.items():
        runs: dict[str, list[float]] = {"plain": [], "frozen": []}
        for _ in range(args.repeats):     # alternately, so that drift on the machine hits both
            for variant in runs:
                runs[variant].append(exit_seconds(setup, variant == "frozen"))
        med = {v: statistics.median(r) for v, r in runs.items()}
        out[name] = {"exit_s": med, "exit_ratio": med["plain"] / med["frozen"]}
    if args.json:
        print(json.dumps({"repeats": args.repeats, "per_kind": out}, indent=2))
        return
    for name, v in out.items():
        print(f"{name:>18}: exit {v['exit_s']['plain']:.3f} s plain, {v['exit_s']['frozen']:.3f} s frozen "
              f"({v['exit_ratio']:.1f}x faster)")


if __name__ == "__main__":
    main()
