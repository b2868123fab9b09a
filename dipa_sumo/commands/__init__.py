"""One module per subcommand, each with `register(subparsers)`."""

from dipa_sumo.commands import evaluate, experiment, train

ALL = [evaluate, train, experiment]
