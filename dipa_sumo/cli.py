"""`dipa-sumo` entry point: one subcommand per job; user mistakes end in one line and exit 2."""

from __future__ import annotations

import argparse
import sys

from dipa.errors import UserInputError
from dipa_sumo import commands
from sumo_scenarios.errors import ScenarioError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dipa-sumo",
        description="DiPA trajectory prediction with SUMO co-simulation: evaluate, train, "
                    "generate synthetic traffic, simulate with online scoring, report.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in commands.ALL:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.run(args)
    except (UserInputError, ScenarioError) as exc:
        print(f"dipa-sumo {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output folder that cannot be written, a disk that is full
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"dipa-sumo {args.command}: error: {exc.strerror or exc}{where}; check the path and free space",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dipa-sumo {args.command}: interrupted; completed outputs are kept", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
