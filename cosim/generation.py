"""Synthetic data generation: one shard per (scenario, seed), written atomically, resumable."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from cosim.export import write_interaction_csvs
from cosim.simulation import SumoSimulation
from sumo_scenarios.demand import DriverBehaviour
from sumo_scenarios.install import sumo_version

MANIFEST = "manifest.json"


@dataclass(frozen=True)
class ShardTask:
    scenario: str
    seed: int
    minutes: float
    out_root: str
    warmup_s: float = 60.0
    rate_scale: float = 1.0
    behaviour: DriverBehaviour = DriverBehaviour()
    view_radius_m: float | None = None

    @property
    def folder(self) -> Path:
        return Path(self.out_root) / self.scenario / f"seed_{self.seed:04d}"


def shard_complete(task: ShardTask) -> bool:
    """A shard is complete once its folder exists: it only appears by an atomic rename."""
    return (task.folder / MANIFEST).is_file()


def generate_shard(task: ShardTask, progress_queue=None) -> dict:
    """Simulate one shard and write its csv files and manifest; skip a complete shard.

    Written into a hidden staging folder beside the target and renamed into place, so an
    interrupted run leaves no partial shard; stale staging folders are removed first.
    """
    target = task.folder
    if shard_complete(task):
        return {"shard": str(target), "skipped": True}
    target.parent.mkdir(parents=True, exist_ok=True)
    for stale in target.parent.glob(f".{target.name}.partial-*"):
        shutil.rmtree(stale, ignore_errors=True)
    staging = target.parent / f".{target.name}.partial-{os.getpid()}"
    staging.mkdir()
    try:
        with SumoSimulation(task.scenario, task.minutes, warmup_s=task.warmup_s, rate_scale=task.rate_scale,
                            workdir=staging / "sumo", behaviour=task.behaviour,
                            view_radius_m=task.view_radius_m) as sim:
            sim.reset(task.seed)
            report = (lambda n: progress_queue.put(n * 0.1)) if progress_queue is not None else None
            tracks = sim.run(progress=report)
            counts = write_interaction_csvs(tracks, staging)
            manifest = {
                "scenario": task.scenario, "seed": task.seed, "minutes": task.minutes,
                "warmup_s": task.warmup_s, "rate_scale": task.rate_scale, "view_radius_m": task.view_radius_m,
                "sumo_version": sumo_version(),
                "sumo_options": [Path(o).name if "/" in o else o for o in sim.options],
                "frames": [int(tracks["frame"].min()), int(tracks["frame"].max())] if len(tracks) else [],
                "teleports": sim.teleports, "counts": counts, "demand": sim.demand,
            }
        shutil.rmtree(staging / "sumo", ignore_errors=True)
        (staging / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
        staging.rename(target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return {"shard": str(target), "skipped": False, **counts}
