"""One module per subcommand, each with `register(subparsers)`."""

from dipa_sumo.commands import evaluate, experiment, generate, scenarios, train

ALL = [scenarios, generate, train, evaluate, experiment]
