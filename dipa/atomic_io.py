"""Writing results atomically (temp file, then rename) and never overwriting them silently."""

from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from dipa.errors import UserInputError


def refuse_overwrite(path: Path, overwrite: bool) -> None:
    """Stop with a clear message if `path` exists and the user did not pass --overwrite."""
    if path.exists() and not overwrite:
        raise UserInputError(f"{path} already exists; pass --overwrite to replace it or choose another --out")


LOCK_NAME = ".dipa-sumo.lock"


@contextmanager
def exclusive_output(folder: Path) -> Iterator[None]:
    """Hold `folder` for one run: a second run started on it meanwhile stops with one clear
    line instead of passing the overwrite check too and later replacing this run's results.
    The lock file names this process; one left by a process that no longer runs (killed) is
    taken over."""
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_NAME
    for _ in range(2):          # a second try only after clearing a dead run's lock
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            owner = _lock_owner(lock)
            if owner is None or _running(owner):
                who = "another run" if owner is None else f"another run (process {owner})"
                raise UserInputError(f"{folder}: {who} is writing there; wait for it to end or choose another "
                                     f"--out (if none is, remove {lock})") from None
            lock.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        break
    else:
        raise UserInputError(f"{folder}: another run took it while a dead run's lock was cleared; choose another --out")
    try:
        yield
    finally:
        lock.unlink(missing_ok=True)


def _lock_owner(lock: Path) -> int | None:
    try:
        return int(lock.read_text().strip())
    except (OSError, ValueError):     # being written this instant, or not ours
        return None


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:           # alive, another user's
        return True
    return True


def write_json_atomic(path: Path, payload: dict) -> None:
    """Write JSON through a temporary file in the same folder, then rename over `path`.
    A value that cannot be computed (NaN, infinite) is written as null: bare NaN is not
    JSON, and strict readers (browsers, jq, most languages) refuse the whole file."""
    write_text_atomic(path, json.dumps(_finite_or_null(payload), indent=2, sort_keys=False, allow_nan=False) + "\n")


def _finite_or_null(value):
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_null(v) for v in value]
    return value


def write_text_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        publish(Path(tmp), path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def publish(tmp: Path, path: Path) -> None:
    """Give a finished temporary file the usual permissions (mkstemp makes 0600) and rename
    it over `path` in one step."""
    os.chmod(tmp, 0o666 & ~_umask())
    os.replace(tmp, path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
