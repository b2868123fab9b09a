"""The `dipa-sumo` command as a user starts it, for the benchmarks that time it whole."""

from __future__ import annotations

import sys
from pathlib import Path


def dipa_sumo_command() -> list[str]:
    """The installed script beside this interpreter, or the module from a bare checkout."""
    script = Path(sys.executable).with_name("dipa-sumo")
    return [str(script)] if script.exists() else [sys.executable, "-m", "dipa_sumo.cli"]
