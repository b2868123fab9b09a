"""How long the `dipa-sumo` command takes to answer before it does any work (figures, not a
timed test): `--help`, each command's `--help`, and a user mistake that ends in one error
line, each in a new process as a user starts it.

    python benchmarks/bench_cli.py [--json] [--repeats R]

python_start_s = a bare `python -c pass` (the interpreter's own start, the floor);
help_s = seconds until `dipa-sumo --help` (key "dipa-sumo") or `dipa-sumo COMMAND --help`
has printed and exited; mistake_s = the same for `dipa-sumo simulate` with an unknown
scenario, which must end in its error line; all medians of the repeats, the commands
taking turns within each repeat so that drift on a shared machine hits them all.
help_over_python = median over the commands' help_s / python_start_s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from user_command import dipa_sumo_command

from dipa_sumo.commands import COMMANDS

MISTAKE = ["simulate", "--scenario", "no_such_scenario", "--predictor", "cv"]


def seconds(command: list[str], expect_rc: int) -> float:
    t = time.perf_counter()
    done = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t
    if done.returncode != expect_rc:
        raise SystemExit(f"bench_cli: {' '.join(command)} exited {done.returncode}, expected {expect_rc}: "
                         f"{done.stderr.strip()[-300:]}")
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument("--repeats", type=int, default=5, help="runs of each command (median)")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats}: must be at least 1")
    base = dipa_sumo_command()
    runs: dict[str, tuple[list[str], int]] = {
        "python": ([sys.executable, "-c", "pass"], 0),
        "dipa-sumo": (base + ["--help"], 0),
        **{name: (base + [name, "--help"], 0) for name in COMMANDS},
        "mistake": (base + MISTAKE, 2),
    }
    walls: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(args.repeats):
        for key, (command, rc) in runs.items():
            walls[key].append(seconds(command, rc))
    med = {k: statistics.median(v) for k, v in walls.items()}
    help_s = {k: v for k, v in med.items() if k not in ("python", "mistake")}
    out = {"python_start_s": med["python"], "help_s": help_s, "mistake_s": med["mistake"],
           "help_over_python": statistics.median(help_s.values()) / med["python"],
           "slowest_help": max(help_s, key=help_s.get), "repeats": args.repeats}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"python -c pass: {med['python']:.2f} s")
    for key, s in help_s.items():
        print(f"{key + ' --help' if key != 'dipa-sumo' else 'dipa-sumo --help':<28} {s:5.2f} s")
    print(f"{'simulate, unknown scenario':<28} {med['mistake']:5.2f} s")
    print(f"help takes {out['help_over_python']:.1f}x a bare interpreter's start (median over the commands); "
          f"slowest: {out['slowest_help']} {help_s[out['slowest_help']]:.2f} s")


if __name__ == "__main__":
    main()
