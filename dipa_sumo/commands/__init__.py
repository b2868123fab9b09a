"""One module per subcommand, each with `register(subparsers)`."""

from dipa_sumo.commands import (calibrate, demo, evaluate, experiment, fit_cv, generate, import_map, realism,
                                report, scenarios, simulate, train, whatif)

ALL = [demo, scenarios, import_map, generate, simulate, train, fit_cv, evaluate, experiment, realism, calibrate,
       whatif, report]
