"""One module per subcommand, each with `register(subparsers)`."""

from dipa_sumo.commands import evaluate, train

ALL = [evaluate, train]
