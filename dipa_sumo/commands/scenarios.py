"""`dipa-sumo scenarios`: list the scenarios; --plot draws each network."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dipa_sumo.commands import COMMANDS
from sumo_scenarios.build import build_network
from sumo_scenarios.catalog import SCENARIOS, get_scenario, user_scenarios
from sumo_scenarios.errors import ScenarioError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scenarios", help=COMMANDS["scenarios"],
                       description="List the built-in SUMO scenarios, and those imported with "
                                   "`import-map`, with a one-line description.")
    p.add_argument("--plot", type=Path, metavar="DIR", help="write one PNG per network into DIR")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> None:
    scenarios = list(SCENARIOS.values())
    for name in user_scenarios():
        try:
            scenarios.append(get_scenario(name))
        except ScenarioError as exc:       # one broken import must not hide the others
            print(f"dipa-sumo scenarios: skipped {exc}", file=sys.stderr)
    width = max(len(s.name) for s in scenarios)
    for s in scenarios:
        print(f"{s.name:<{width}}  {s.description}")
    if args.plot:
        from analysis.road_map import plot_network_file

        for s in scenarios:
            out = args.plot / f"{s.name}.png"
            plot_network_file(build_network(s), f"{s.name}: {s.description}", out,
                              zoom_half_width_m=130.0 if s.name == "merge" else 45.0)
            print(f"wrote {out}")
