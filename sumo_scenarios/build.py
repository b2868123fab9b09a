"""Build a scenario's network with netconvert into a cache, once per source content."""

from __future__ import annotations

import atexit
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from dipa.io.atomic import staged_folder
from sumo_scenarios.catalog import Scenario
from sumo_scenarios.errors import ScenarioError
from sumo_scenarios.install import sumo_binary, sumo_version


def cache_root() -> Path:
    """$DIPA_SUMO_CACHE, else ~/.cache/dipa-sumo."""
    return Path(os.environ.get("DIPA_SUMO_CACHE", Path.home() / ".cache" / "dipa-sumo"))


_fallback: Path | None = None


def _networks_folder() -> Path:
    """The cache's networks folder, or, where the cache cannot be written (a read-only home,
    a full disk), a temporary one for this process: the run goes on, building its network
    each time, and says so once."""
    global _fallback
    folder = cache_root() / "networks"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
        return folder
    except OSError as exc:
        if _fallback is None:
            _fallback = Path(tempfile.mkdtemp(prefix=f"dipa-sumo-networks-{os.getpid()}-"))
            atexit.register(shutil.rmtree, _fallback, True)
            print(f"note: network cache {folder} is not writable ({exc.strerror}); building networks in "
                  f"{_fallback} for this run only (set DIPA_SUMO_CACHE to a writable folder to keep them)",
                  file=sys.stderr)
        return _fallback


DIGEST_FILE = "network.sha256"


def _intact(net: Path) -> bool:
    """The network file as netconvert wrote it: its sha256 is the one recorded beside it
    when it was built (a truncated, edited or replaced file is not)."""
    try:
        recorded = (net.parent / DIGEST_FILE).read_text().strip()
        return hashlib.sha256(net.read_bytes()).hexdigest() == recorded
    except OSError:
        return False


def build_network(scenario: Scenario) -> Path:
    """Path of the scenario's .net.xml, building it on first use.

    The cache folder is named by a hash of the plain sources, the netconvert options and
    the SUMO version, and is filled in a temporary folder then renamed, so concurrent
    workers never see a half-written network.
    """
    with tempfile.TemporaryDirectory() as scratch:
        files = scenario.network().write(Path(scratch))
        digest = hashlib.sha256()
        for opt, path in sorted(files.items()):
            digest.update(opt.encode() + path.read_bytes())
        digest.update(" ".join(scenario.netconvert_options).encode() + sumo_version().encode())
        target = _networks_folder() / f"{scenario.name}-{digest.hexdigest()[:12]}"
        net = target / f"{scenario.name}.net.xml"
        if net.is_file() and _intact(net):
            return net
        if target.exists():
            # a cache entry damaged or emptied after it was built (a full disk, a deleted or
            # edited file): build it again rather than fail on it in every later run
            shutil.rmtree(target, ignore_errors=True)
        target.parent.mkdir(parents=True, exist_ok=True)
        with staged_folder(target) as staging:     # a worker that finishes the same build first wins
            for path in files.values():
                shutil.copy(path, staging / path.name)
            cmd = [str(sumo_binary("netconvert"))]
            for opt, path in files.items():
                cmd += [opt, str(staging / path.name)]
            cmd += ["--offset.disable-normalization", "true", *scenario.netconvert_options,
                    "--output-file", str(staging / net.name)]
            result = subprocess.run(cmd, capture_output=True, text=True)
            if result.returncode != 0:
                msg = " ".join(line for line in result.stderr.splitlines() if line.startswith("Error"))
                raise ScenarioError(f"netconvert failed for {scenario.name}: {msg or result.stderr.strip()}")
            (staging / DIGEST_FILE).write_text(hashlib.sha256((staging / net.name).read_bytes()).hexdigest() + "\n")
        return net
