"""`dipa-sumo` entry point: one subcommand per job; user mistakes end in one line and exit 2."""

from __future__ import annotations

import argparse
import logging
import os
import select
import sys

from cosim.garbage_collection import no_collection_at_exit
from cosim.interrupts import signalled, stop_signals_as_interrupts, terminated
from dipa.errors import UserInputError
from sumo_scenarios.errors import ScenarioError


class _DefaultsShown(argparse.HelpFormatter):
    """Help that states each option's default, unless it has none or already says it."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (action.default in (None, False, argparse.SUPPRESS) or "default" in text.lower()
                or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


def _show_defaults(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = _DefaultsShown
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _show_defaults(child)


class _Versions(argparse.Action):
    """--version: this package's, SUMO's and torch's, read from the installed packages only
    when asked (importlib.metadata would add to every command's start)."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="print the versions of dipa-sumo, SUMO and torch, and exit")

    def __call__(self, parser: argparse.ArgumentParser, namespace, values, option_string=None) -> None:
        print(versions_line())
        parser.exit()


def versions_line() -> str:
    """'dipa-sumo 0.1.0 (SUMO 1.28.0, torch 2.13.0)', saying which is not installed."""
    from importlib.metadata import PackageNotFoundError, version

    from dipa import __version__
    from sumo_scenarios.install import sumo_version

    found = []
    for label, read in (("SUMO", sumo_version), ("torch", lambda: version("torch"))):
        try:
            found.append(f"{label} {read()}")
        except PackageNotFoundError:
            found.append(f"{label} not installed")
    return f"dipa-sumo {__version__} ({', '.join(found)})"


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """For `command` (a command's name), a parser that knows that command alone, so that
    only its module is imported: `dipa-sumo generate` then starts its workers without
    importing pandas first, which the other commands' parsers bring. Without one (or for a
    name that is no command), the top level: every command with its one line, none of their
    modules imported, which is all `dipa-sumo --help` and a misspelt command need."""
    from dipa_sumo import commands

    parser = argparse.ArgumentParser(
        prog="dipa-sumo",
        description="DiPA trajectory prediction with SUMO co-simulation: evaluate, train, "
                    "generate synthetic traffic, simulate with online scoring, report.",
    )
    parser.add_argument("--version", action=_Versions)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    if command in commands.COMMANDS:
        commands.load(command).register(sub)
    else:
        for name, summary in commands.COMMANDS.items():
            sub.add_parser(name, help=summary)
    _show_defaults(parser)
    return parser


def reader_gone(fd: int) -> bool:
    """Whether `fd` is a pipe whose reading end has closed (poll reports an error on it)."""
    try:
        poller = select.poll()
    except AttributeError:   # no poll (Windows): assume the reader went away, as before
        return True
    poller.register(fd, select.POLLOUT)
    return any(event & select.POLLERR for _, event in poller.poll(0))


def _stdout_reader_gone() -> bool:
    try:
        fd = sys.stdout.fileno()
    except (OSError, ValueError):     # stdout replaced by an object without a file (a test's capture)
        return False
    return reader_gone(fd)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    no_collection_at_exit()   # with torch loaded, the collector's exit passes take most of a second
    # the top level takes no option but --help: a first word that is not one names the command
    parser = build_parser(argv[0] if argv and not argv[0].startswith("-") else None)
    args = parser.parse_args(argv)
    # the library reports progress through logging; the command shows it as plain lines
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout, force=True)
    with stop_signals_as_interrupts():
        try:
            args.run(args)
        except Exception:
            if signalled():    # an error the interrupt caused (an import it cut short): the interrupt is the news
                return _stopped(args.command)
            return _failed(args.command)
        except KeyboardInterrupt:
            return _stopped(args.command)
    return 0


def _stopped(command: str) -> int:
    how, status = ("terminated (SIGTERM)", 143) if terminated() else ("interrupted", 130)
    print(f"dipa-sumo {command}: {how}; completed outputs are kept", file=sys.stderr)
    return status


def _failed(command: str) -> int:
    """The exit status of the exception being handled, said in one line, for the errors a
    user can act on; any other is raised on (a fault of the code: its traceback)."""
    try:
        raise  # noqa: PLE0704 - called inside the command's handler: re-raises the error being handled
    except (UserInputError, ScenarioError) as exc:
        print(f"dipa-sumo {command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        if _stdout_reader_gone():  # `| head` stopped reading: not an error of ours
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        # another pipe, e.g. to a worker process that Ctrl-C stopped: never a silent success
        print(f"dipa-sumo {command}: error: a pipe to another process broke (was it interrupted?); "
              "completed outputs are kept, rerun to finish", file=sys.stderr)
        return 1
    except OSError as exc:  # an output folder that cannot be written, a disk that is full
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"dipa-sumo {command}: error: {exc.strerror or exc}{where}; check the path and free space",
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
