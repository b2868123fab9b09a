"""Where the eclipse-sumo wheel keeps SUMO, and SUMO_HOME set before libsumo is imported."""

from __future__ import annotations

import os
from pathlib import Path

from sumo_scenarios.errors import ScenarioError


def sumo_home() -> Path:
    """The eclipse-sumo wheel's SUMO_HOME; also exported, since importing libsumo first
    would otherwise point SUMO_HOME at a data folder without the binaries."""
    try:
        import sumo
    except ImportError:
        raise ScenarioError("SUMO is not installed: pip install eclipse-sumo==1.28.0") from None
    home = Path(sumo.SUMO_HOME)
    os.environ["SUMO_HOME"] = str(home)
    return home


def sumo_binary(name: str) -> Path:
    """Path of a SUMO program (netconvert, sumo, ...) from the eclipse-sumo wheel."""
    path = sumo_home() / "bin" / name
    if not path.exists():
        raise ScenarioError(f"SUMO program {name} not found at {path}; reinstall eclipse-sumo")
    return path


def sumo_version() -> str:
    from importlib.metadata import version

    return version("eclipse-sumo")
