"""Running a command as a user would, then faulting it: a signal to the command alone or to
its whole process group, or a file-size limit; and what must hold afterwards."""

from __future__ import annotations

import contextlib
import os
import re
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
# what a run leaves only while it runs, or when it is killed: temporaries, staging, locks
LEFTOVER = re.compile(r"^\..+\.\d+\.tmp$|\.partial-\d+$|\.lock$")
EXIT_STATUS = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGKILL: -signal.SIGKILL}


@dataclass
class Faulted:
    """How a faulted run ended: its exit status, its stderr, and the processes of its session
    that were alive when the fault came."""

    returncode: int
    stderr: str
    session: list[int]


def command(*args: str) -> list[str]:
    return [sys.executable, "-m", "dipa_sumo.cli", *args]


def _env(env: dict | None) -> dict:
    return {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", **(env or {})}


def run(args: list[str], env: dict | None = None, file_size_limit: int | None = None,
        timeout_s: float = 300) -> subprocess.CompletedProcess:
    """The command to its end (with RLIMIT_FSIZE at `file_size_limit` bytes, if given)."""
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (file_size_limit, file_size_limit))

    return subprocess.run(args, capture_output=True, text=True, cwd=REPO, env=_env(env), timeout=timeout_s,
                          preexec_fn=limit if file_size_limit is not None else None)


def session_members(sid: int) -> list[int]:
    """The processes of session `sid` (Linux /proc)."""
    members = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                members.append(int(entry.name))
    return members


def fault_with_signal(args: list[str], ready: Callable[[], bool], sig: signal.Signals, group: bool,
                      env: dict | None = None, ready_timeout_s: float = 120, exit_timeout_s: float = 120) -> Faulted:
    """Start the command in a session of its own, wait until `ready()` says it is in the
    phase to fault, then send `sig` to it alone or to its whole group; wait for it to end."""
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            env=_env(env), start_new_session=True)
    deadline = time.monotonic() + ready_timeout_s
    while not ready():
        if proc.poll() is not None:
            raise AssertionError(f"the command ended (status {proc.returncode}) before the phase to fault: "
                                 f"{proc.stderr.read()}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError("the command never reached the phase to fault")
        time.sleep(0.02)
    members = session_members(proc.pid)
    if group:
        os.killpg(proc.pid, sig)
    else:
        os.kill(proc.pid, sig)
    try:
        _, err = proc.communicate(timeout=exit_timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        raise AssertionError(f"the command did not end within {exit_timeout_s:.0f} s of {sig.name}") from None
    return Faulted(proc.returncode, err, members)


def survivors(faulted: Faulted, grace_s: float = 15.0) -> list[int]:
    """The faulted run's processes still alive `grace_s` after it ended (none may be: a
    worker outliving its parent holds memory and the output for ever). Those found are
    killed, so that one failure does not leave the machine loaded for the next test."""
    deadline = time.monotonic() + grace_s
    alive = [p for p in faulted.session if _alive(p)]
    while alive and time.monotonic() < deadline:
        time.sleep(0.05)
        alive = [p for p in alive if _alive(p)]
    for p in alive:
        with contextlib.suppress(ProcessLookupError):
            os.kill(p, signal.SIGKILL)
    return alive


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def leftovers(folder: Path) -> list[Path]:
    """Temporaries, staging folders and locks anywhere under `folder`."""
    return sorted(p for p in folder.rglob("*") if LEFTOVER.search(p.name)) if folder.exists() else []


def one_line_or_none(stderr: str) -> bool:
    """A graceful stop says what happened in one line; a kill says nothing. Never a traceback."""
    lines = [line for line in stderr.strip().splitlines() if line.strip()]
    return "Traceback" not in stderr and len(lines) <= 1


def appears(pattern: str, folder: Path) -> Callable[[], bool]:
    """ready(): something matching `pattern` (a glob under `folder`) exists."""
    return lambda: any(folder.glob(pattern))
