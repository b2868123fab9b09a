"""`dipa-sumo report`: plots and a markdown report from run folders."""

from __future__ import annotations

import argparse
from pathlib import Path

from dipa.io.atomic import exclusive_output, refuse_overwrite
from dipa_sumo.commands import COMMANDS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help=COMMANDS["report"],
                       description="Write PNG figures and a report.md embedding them, from one or more run "
                                   "folders (simulate, train, experiment) or evaluate --out JSON files.")
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR")
    p.add_argument("--out", type=Path, required=True, help="folder for the report")
    p.add_argument("--overwrite", action="store_true", help="replace an existing report.md in --out")
    p.set_defaults(run=run)



def run(args: argparse.Namespace) -> None:
    """One run at a time on an output (dipa.io.atomic.exclusive_output)."""
    with exclusive_output(args.out):
        _run(args)


def _run(args: argparse.Namespace) -> None:
    from analysis.report import build_report

    refuse_overwrite(args.out / "report.md", args.overwrite)
    report = build_report(args.runs, args.out)
    print(f"report: {report}")
