"""Build a scenario's network with netconvert into a cache, once per source content."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from sumo_scenarios.catalog import Scenario
from sumo_scenarios.errors import ScenarioError
from sumo_scenarios.install import sumo_binary, sumo_version


def cache_root() -> Path:
    """$DIPA_SUMO_CACHE, else ~/.cache/dipa-sumo."""
    return Path(os.environ.get("DIPA_SUMO_CACHE", Path.home() / ".cache" / "dipa-sumo"))


def _complete(net: Path) -> bool:
    """A network file netconvert finished: it ends with the closing </net> tag."""
    with open(net, "rb") as fh:
        fh.seek(max(0, net.stat().st_size - 64))
        return b"</net>" in fh.read()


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
        target = cache_root() / "networks" / f"{scenario.name}-{digest.hexdigest()[:12]}"
        net = target / f"{scenario.name}.net.xml"
        if net.exists():
            if _complete(net):
                return net
            # a cache entry damaged after it was built (a full disk, a stray edit): build it again
            shutil.rmtree(target, ignore_errors=True)
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}."))
        try:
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
            try:
                staging.rename(target)
            except OSError:          # another worker finished the same build first
                shutil.rmtree(staging, ignore_errors=True)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        return net
