"""Writing results atomically (temp file, then rename) and never overwriting them silently."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import signal
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from dipa.errors import UserInputError


def check_writable(folder: Path) -> None:
    """One clear line for an --out that cannot be made or written, before any work (the
    nearest folder that exists must be writable)."""
    existing = next(p for p in (folder, *folder.parents) if p.exists())
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        why = f"{existing} is a file" if not existing.is_dir() else f"{existing} is read-only"
        raise UserInputError(f"--out {folder}: not writable ({why}); choose another folder")


def refuse_overwrite(path: Path, overwrite: bool) -> None:
    """Stop with a clear message if `path` exists and the user did not pass --overwrite."""
    if path.exists() and not overwrite:
        raise UserInputError(f"{path} already exists; pass --overwrite to replace it or choose another --out")


LOCK_NAME = ".dipa-sumo.lock"
# Temporary files are `.NAME.PID.tmp` beside what they become: a killed run's are known by
# their dead PID and removed by the next run that takes the folder (remove_dead_temporaries).
_TEMPORARY = re.compile(r"^\..+\.(\d+)\.tmp$")
_STAGING = re.compile(r"^\..+\.partial-(\d+)$")


@contextmanager
def signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back within the block (cleaning up after one of them): a
    second one, such as a pool's stop that follows a terminal's Ctrl-C, would otherwise stop
    the cleanup half-way and leave what it was removing. They are delivered as it ends."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    before = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


def temporary_path(path: Path) -> Path:
    """Where this process writes `path` before renaming it into place."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


@contextmanager
def atomic_output(path: Path) -> Iterator[Path]:
    """A temporary path to write `path` through: renamed over `path` when the block ends,
    removed if it raises (a full disk, a file-size limit, Ctrl-C)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(path)
    try:
        yield tmp
        publish(tmp, path)
    except BaseException:
        with signals_held():
            tmp.unlink(missing_ok=True)
        raise


def staging_path(path: Path) -> Path:
    """Where this process builds the folder `path` before renaming it into place."""
    return path.with_name(f".{path.name}.partial-{os.getpid()}")


def publish_folder(staging: Path, path: Path, replace: bool = False) -> bool:
    """Rename the finished folder `staging` to `path` in one step; whether it was published.
    Where `path` exists, `replace` removes it first; otherwise the folder already there is
    kept and `staging` dropped (two processes built the same cache entry: the first wins)."""
    if replace:
        shutil.rmtree(path, ignore_errors=True)
    try:
        staging.rename(path)
    except OSError:
        if not path.exists():
            raise
        shutil.rmtree(staging, ignore_errors=True)
        return False
    return True


@contextmanager
def staged_folder(path: Path, replace: bool = False) -> Iterator[Path]:
    """A staging folder to build the folder `path` in (publish_folder when the block ends);
    removed, with what it holds, if the block raises."""
    staging = staging_path(path)
    try:
        # inside the try: a Ctrl-C noticed as mkdir returns must not leave the folder behind
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        yield staging
        publish_folder(staging, path, replace)
    except BaseException:
        with signals_held():
            shutil.rmtree(staging, ignore_errors=True)
        raise


def remove_dead_temporaries(folder: Path, depth: int = 0) -> None:
    """Remove the `.NAME.PID.tmp` files and `.NAME.partial-PID` staging folders in `folder`,
    and in its sub-folders `depth` levels down, whose process no longer runs: what a killed
    run left behind."""
    top = len(folder.parts)
    for root, dirs, names in os.walk(folder):
        for name in [*names, *dirs]:
            m = _TEMPORARY.match(name) or _STAGING.match(name)
            if m and not process_running(int(m.group(1))):
                path = Path(root) / name
                if path.is_dir():
                    shutil.rmtree(path, ignore_errors=True)
                else:
                    path.unlink(missing_ok=True)
        deeper = len(Path(root).parts) - top < depth
        dirs[:] = [d for d in dirs if deeper and (Path(root) / d).is_dir()]


# how deep a run's own temporaries lie in its output folder (simulate: tracks/SCENARIO/.seed_N.partial-PID)
OUTPUT_DEPTH = 3


def lock_path(output: Path, file: bool = False) -> Path:
    """The lock of an output: inside it for a folder, beside it for a `file` (`.NAME.lock`)."""
    return output.with_name(f".{output.name}.lock") if file else output / LOCK_NAME


@contextmanager
def exclusive_output(output: Path, file: bool = False) -> Iterator[None]:
    """Hold `output` (a folder, or with `file` a file) for one run: a second run
    started on it meanwhile stops with one clear line instead of passing the overwrite
    check too and later replacing this run's results. The lock file names this process;
    one left by a process that no longer runs (killed) is taken over, together with the
    temporary files it left. A folder this run created and left empty is removed again."""
    folder = output.parent if file else output
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    lock = lock_path(output, file)
    for _ in range(2):          # a second try only after clearing a dead run's lock
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            owner = _lock_owner(lock)
            if owner is None or process_running(owner):
                who = "another run" if owner is None else f"another run (process {owner})"
                raise UserInputError(f"{output}: {who} is writing there; wait for it to end or choose another "
                                     f"--out (if none is, remove {lock})") from None
            lock.unlink(missing_ok=True)
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        break
    else:
        raise UserInputError(f"{output}: another run took it while a dead run's lock was cleared; choose another --out")
    # a file's folder is the user's (their home, say): only its top level is a run's
    remove_dead_temporaries(folder, 0 if file else OUTPUT_DEPTH)
    try:
        yield
    finally:
        with signals_held():
            lock.unlink(missing_ok=True)
        if created:
            with contextlib.suppress(OSError):
                folder.rmdir()               # only if empty: a run refused before it wrote anything


def _lock_owner(lock: Path) -> int | None:
    try:
        return int(lock.read_text().strip())
    except (OSError, ValueError):     # being written this instant, or not ours
        return None


def process_running(pid: int) -> bool:
    """Whether a process with this id runs (on this machine)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):   # alive, another user's; or not a pid at all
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
    with atomic_output(path) as tmp:
        tmp.write_text(text)


def publish(tmp: Path, path: Path) -> None:
    """Give a finished temporary file the usual permissions (a writer may have made it
    0600) and rename it over `path` in one step."""
    os.chmod(tmp, 0o666 & ~_umask())
    os.replace(tmp, path)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
