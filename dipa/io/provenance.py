"""Where a result came from: the code's commit and the digests of the data files it read."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

_REPO = Path(__file__).resolve().parents[1]


def code_commit() -> str | None:
    """The git commit of this checkout, with '+dirty' when tracked files differ from it;
    None for an installed copy that is not a git checkout."""
    try:
        head = subprocess.run(["git", "-C", str(_REPO), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(_REPO), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def file_digests(files: list[Path]) -> dict[str, str]:
    """{path: sha256 of its bytes}, sorted by path."""
    return {str(f): file_sha256(f) for f in sorted(files)}
