"""Whether a process's exit made the collector's passes: a cycle alive until the exit, whose
finaliser prints "finalised", is finalised only by such a pass."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


class _Finalised:
    def __init__(self):
        self.cycle = self

    def __del__(self, write=os.write):
        write(1, b"finalised")


_KEPT = []


def keep_a_cycle_until_exit(_: object = None) -> None:
    """Keep a finalisable cycle alive until this process exits (also a pool task)."""
    _KEPT.append(_Finalised())


def exit_output(code: str) -> str:
    """What a new Python process that runs `code` prints on stdout, its own workers'
    output included (they share its stdout)."""
    child = (f"import sys\nsys.path.insert(0, {str(REPO)!r})\n"
             f"from tests.finalised_at_exit import keep_a_cycle_until_exit\n{code}\n")
    return subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, check=True,
                          timeout=120).stdout
