"""docs/cli.md's command reference, written from the parsers themselves so that it cannot
drift from `--help`: `python -m dipa_sumo.cli_reference --write docs/cli.md` rewrites the
part of the page below its marker; the docs test checks that the page is current."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from dipa_sumo import commands

MARKER = "<!-- The reference below is written by `python -m dipa_sumo.cli_reference --write docs/cli.md`. -->"


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _flags(action: argparse.Action) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    shown = " / ".join(action.option_strings)
    if action.nargs == 0:
        return f"`{shown}`"
    if action.choices is not None:
        value = "|".join(str(c) for c in action.choices)
    else:
        value = action.metavar or action.dest.upper()
    return f"`{shown} {value}`"


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _command_section(title: str, parser: argparse.ArgumentParser, depth: int) -> list[str]:
    formatter = parser._get_formatter()
    lines = [f"{'#' * depth} `{title}`", "", f"```text\n{parser.format_usage().strip()}\n```", ""]
    if parser.description:
        lines += [_cell(parser.description), ""]
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        text = formatter._expand_help(action) if action.help else ""
        required = " (required)" if action.required and action.option_strings else ""
        rows.append(f"| {_flags(action)} | {_cell(text)}{required} |")
    if rows:
        lines += ["| option | meaning |", "|---|---|", *rows, ""]
    for name, child in _subparsers(parser).items():
        lines += _command_section(f"{title} {name}", child, depth + 1)
    return lines


def reference() -> str:
    """Every command's usage, description and options, in `dipa-sumo --help`'s order."""
    from dipa_sumo.cli import build_parser

    # a fixed width, so that the usage lines do not depend on the terminal that wrote them
    columns = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"
    try:
        lines = []
        for name in commands.COMMANDS:
            parser = _subparsers(build_parser(name))[name]
            lines += _command_section(f"dipa-sumo {name}", parser, 3)
    finally:
        if columns is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = columns
    return "\n".join(lines).rstrip() + "\n"


def page_with_reference(page: str) -> str:
    """`page` (docs/cli.md's text) with everything after its marker replaced by reference()."""
    head, found, _ = page.partition(MARKER)
    if not found:
        raise ValueError(f"docs/cli.md has no line {MARKER!r} to write below")
    return f"{head}{MARKER}\n\n{reference()}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m dipa_sumo.cli_reference", description=__doc__)
    parser.add_argument("--write", type=Path, metavar="PAGE",
                        help="rewrite PAGE below its marker (else print the reference)")
    args = parser.parse_args(argv)
    if args.write is None:
        sys.stdout.write(reference())
        return 0
    try:
        args.write.write_text(page_with_reference(args.write.read_text()))
    except (OSError, ValueError) as exc:
        print(f"cli_reference: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
