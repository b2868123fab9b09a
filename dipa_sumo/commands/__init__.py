"""One module per subcommand, each with `register(subparsers)`."""

from dipa_sumo.commands import evaluate, experiment, generate, train

ALL = [evaluate, train, generate, experiment]
