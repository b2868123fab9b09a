"""One module per subcommand, each with `register(subparsers)`."""

from dipa_sumo.commands import evaluate, experiment, fit_cv, generate, scenarios, simulate, train

ALL = [scenarios, generate, simulate, train, fit_cv, evaluate, experiment]
