"""One module per subcommand, each with `register(subparsers)`, imported only when needed.

A command's module imports at its top only what its parser needs; torch, libsumo and the
rest of the work come inside the functions that use them, so that `dipa-sumo --help`, a
command's `--help` and a user's mistake answer without their start-up
(benchmarks/bench_cli.py)."""

from __future__ import annotations

import importlib
from types import ModuleType

# command name -> its module, in the order `dipa-sumo --help` lists them
MODULES = {"demo": "demo", "scenarios": "scenarios", "import-map": "import_map", "generate": "generate",
           "simulate": "simulate", "train": "train", "fit-cv": "fit_cv", "evaluate": "evaluate",
           "experiment": "experiment", "realism": "realism", "calibrate": "calibrate", "whatif": "whatif",
           "report": "report"}


def load(name: str) -> ModuleType:
    """The module of command `name` (a key of MODULES)."""
    return importlib.import_module(f"{__name__}.{MODULES[name]}")
