"""One module per subcommand, each with `register(subparsers)`."""

from dipa_sumo.commands import (calibrate, demo, evaluate, experiment, fit_cv, generate, realism, report,
                                scenarios, simulate, train)

ALL = [demo, scenarios, generate, simulate, train, fit_cv, evaluate, experiment, realism, calibrate, report]
