"""One module per subcommand, each with `register(subparsers)`."""

from dipa_sumo.commands import evaluate, experiment, generate, scenarios, simulate, train

ALL = [scenarios, generate, simulate, train, evaluate, experiment]
