"""One module per subcommand, each with `register(subparsers)`, imported only when needed:
some bring torch, others only SUMO and pandas."""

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
