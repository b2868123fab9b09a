"""Synthetic data generation: one shard per (scenario, seed), written atomically, resumable."""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from dipa.errors import UserInputError
from dipa.io.atomic import staged_folder
from sumo_scenarios.demand import DriverBehaviour
from sumo_scenarios.install import sumo_version

MANIFEST = "manifest.json"
# a few reports a second of wall time keep a progress bar moving; one per simulated second
# would be hundreds a second (benchmarks/bench_generate.py, realtime_factor)
REPORT_INTERVAL_S = 0.2
LAYOUTS = ("recording", "challenge")
NETWORK_FILE = "network.net.xml"
MAP_FILE = "map.osm"
PLANS_PER_DECISION = 5          # len(cosim.interventions.candidate_plans(...)), kept here free of its imports
HORIZON_S = 3.0                 # the window's future (WindowConfig.future_frames), which a branch holds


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
    layout: str = "recording"
    interventions: int = 0      # decision points branched per shard (0: none)

    @property
    def folder(self) -> Path:
        return Path(self.out_root) / self.scenario / f"seed_{self.seed:04d}"

    @property
    def simulated_s(self) -> float:
        """Seconds simulated after warm-up: the run, and its branches' reruns, which reach
        the k-th of n decisions (from 0) about k / n of the way through, then hold a horizon."""
        run_s = self.minutes * 60.0
        n = self.interventions
        return run_s + PLANS_PER_DECISION * ((run_s - HORIZON_S) * (n - 1) / 2 + n * HORIZON_S) if n else run_s


def shard_complete(task: ShardTask) -> bool:
    """A shard is complete once its folder exists: it only appears by an atomic rename."""
    return (task.folder / MANIFEST).is_file()


def challenge_scene_name(task: ShardTask) -> str:
    """Scene name of a challenge-layout shard's files, unique across scenarios and seeds."""
    return f"SUMO_{task.scenario}_s{task.seed:04d}"


class BatchedReports:
    """Frames simulated, as seconds (`frame_dt_s` each) for `queue.put`, put at most once per
    REPORT_INTERVAL_S of wall time (`clock`, s); `flush` puts what is left."""

    def __init__(self, queue, frame_dt_s: float, clock: Callable[[], float] = time.monotonic):
        self.queue, self.frame_dt_s, self.clock = queue, frame_dt_s, clock
        self._pending = 0.0
        self._last = clock()

    def __call__(self, frames: int) -> None:
        self._pending += frames * self.frame_dt_s
        now = self.clock()
        if now - self._last >= REPORT_INTERVAL_S:
            self.flush()
            self._last = now

    def flush(self) -> None:
        if self._pending:
            self.queue.put(self._pending)
            self._pending = 0.0


# where this worker process's shards report their simulated seconds (report_progress_to)
_worker_progress_queue = None


def report_progress_to(queue) -> None:
    """A pool's worker initializer: the shards this process generates report to `queue`."""
    global _worker_progress_queue
    _worker_progress_queue = queue


def generate_shard(task: ShardTask, progress_queue=None) -> dict:
    """Simulate one shard and write its csv files and manifest; skip a complete shard.

    Simulated seconds go to `progress_queue.put` a few times a second (default: the
    queue report_progress_to gave this process, if any).

    Written into a hidden staging folder beside the target and renamed into place, so an
    interrupted run leaves no partial shard; stale staging folders are removed first.
    """
    target = task.folder
    if shard_complete(task):
        return {"shard": str(target), "skipped": True}
    # imported by the worker that simulates: the process that hands out the tasks (the
    # generate command) then starts its workers without importing pandas and the rest first
    from cosim.export import write_challenge_csvs, write_interaction_csvs
    from cosim.lanelet2_export import write_lanelet2_map
    from cosim.simulation import SumoSimulation
    from dipa.data.tracks import FRAME_DT_S

    target.parent.mkdir(parents=True, exist_ok=True)
    for stale in target.parent.glob(f".{target.name}.partial-*"):
        shutil.rmtree(stale, ignore_errors=True)
    with staged_folder(target) as staging:
        with SumoSimulation(task.scenario, task.minutes, warmup_s=task.warmup_s, rate_scale=task.rate_scale,
                            workdir=staging / "sumo", behaviour=task.behaviour,
                            view_radius_m=task.view_radius_m) as sim:
            sim.reset(task.seed)
            queue = progress_queue if progress_queue is not None else _worker_progress_queue
            report = BatchedReports(queue, FRAME_DT_S) if queue is not None else None
            finder = None
            if task.interventions:
                from cosim.interventions import DecisionFinder
                from dipa.data.instances import WindowConfig

                finder = DecisionFinder(sim, WindowConfig(), task.interventions)
            sim.run_to_end(progress=report, after_step=finder)
            ids = sim.recorder.export_ids()
            if task.layout == "challenge":   # cases span tracks: this layout holds the whole table
                counts = write_challenge_csvs(sim.tracks(), staging, challenge_scene_name(task), ids)
            else:
                counts = write_interaction_csvs(sim.recorder.track_chunks(), staging, ids)
            shutil.copyfile(sim.net_file, staging / NETWORK_FILE)
            counts["map_lanelets"] = write_lanelet2_map(sim.net_file, staging / MAP_FILE)
            manifest = {
                "scenario": task.scenario, "seed": task.seed, "minutes": task.minutes,
                "warmup_s": task.warmup_s, "rate_scale": task.rate_scale, "view_radius_m": task.view_radius_m,
                "layout": task.layout, "export": ids.manifest(), "map": {"sumo": NETWORK_FILE, "lanelet2": MAP_FILE},
                "sumo_version": sumo_version(),
                "sumo_options": [Path(o).name if "/" in o else o for o in sim.options],
                "frames": ([1, int(ids.frame_id(sim.recorder.last_frame))]
                           if sim.recorder.last_frame is not None else []),
                "teleports": sim.teleports, "overlap_removals": sim.overlap_removals, "counts": counts,
                "demand": sim.demand,
            }
        if finder is not None:      # after the run is closed: libsumo holds one simulation at a time
            from cosim.interventions import BRANCHING

            branches = write_branches(task, finder.found, ids, staging, report)
            manifest["interventions"] = {"decisions": task.interventions, "found": len(finder.found),
                                         "branching": BRANCHING, "branches": branches}
        if report is not None:
            report.flush()
        shutil.rmtree(staging / "sumo", ignore_errors=True)
        (staging / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return {"shard": str(target), "skipped": False, **counts}


def write_branches(task: ShardTask, decisions: list, ids, shard: Path, progress=None) -> list[dict]:
    """Every candidate plan of every decision point (cosim.interventions.DecisionPoint) of
    `task`'s run as a branch in `shard`/BRANCHES/NAME/: the recording's layout (tracks from
    the history window before the decision to the end of the horizon, under the run's
    export ids `ids`), the map files, and BRANCH_FILE naming the ego and its plan. Returns
    what the shard's manifest lists of each."""
    from cosim.export import write_interaction_csvs
    from cosim.interventions import BRANCHING, run_branch, speed_profile
    from dipa.data.instances import WindowConfig
    from dipa.data.interaction import BRANCH_FILE, BRANCHES
    from dipa.data.tracks import FRAME_DT_S

    window = WindowConfig()
    settings = {"warmup_s": task.warmup_s, "rate_scale": task.rate_scale, "behaviour": task.behaviour,
                "view_radius_m": task.view_radius_m}
    listed = []
    for k, point in enumerate(decisions, 1):
        for plan in point.plans():
            tracks = run_branch(task.scenario, task.minutes, task.seed, point.frame, point.ego, plan,
                                point.speed_mps, window.future_frames, point.frame - window.history_frames + 1,
                                progress, **settings)
            name = f"{task.scenario}_s{task.seed:04d}_d{k:02d}_{plan.name}"
            folder = shard / BRANCHES / name
            folder.mkdir(parents=True)
            branch_ids = ids.with_tracks_of(tracks)
            counts = write_interaction_csvs(tracks, folder, branch_ids)
            for file in (NETWORK_FILE, MAP_FILE):
                shutil.copyfile(shard / file, folder / file)
            ego = branch_ids.track_ids[point.ego]
            held = tracks[tracks["track_id"] == point.ego]
            entry = {"name": name, "decision": k, "plan": plan.name, "ego": ego,
                     "decision_frame_id": int(branch_ids.frame_id(point.frame))}
            (folder / BRANCH_FILE).write_text(json.dumps({
                **entry, "scenario": task.scenario, "seed": task.seed, "ego_sumo_id": point.ego,
                "target_mps": plan.target_mps, "ego_speed_mps": point.speed_mps, "speed_limit_mps": point.limit_mps,
                "plan_speeds_mps": (None if plan.target_mps is None else
                                    [round(float(v), 4) for v in speed_profile(point.speed_mps, plan,
                                                                               window.future_frames)]),
                "frames": [int(branch_ids.frame_id(point.frame - window.history_frames + 1)),
                           int(branch_ids.frame_id(point.frame + window.future_frames))],
                "frame_dt_s": FRAME_DT_S, "history_frames": window.history_frames,
                "horizon_frames": window.future_frames,
                # False where the ego left the recording early: removed by a collision, or out of view
                "ego_recorded_to_end": bool(not held.empty
                                            and held["frame"].max() >= point.frame + window.future_frames),
                "counts": counts, "branching": BRANCHING,
            }, indent=2) + "\n")
            listed.append(entry)
    return listed


def check_same_settings(task: ShardTask, shard: Path) -> None:
    """New shards join a folder, and complete ones are reused, only if the folder's `shard`
    was made with `task`'s settings (scenario and seed aside)."""
    try:
        made = json.loads((shard / MANIFEST).read_text())
    except (OSError, ValueError):
        made = None
    if not isinstance(made, dict) or not isinstance(made.get("demand", {}), dict):
        raise UserInputError(f"{shard / MANIFEST}: unreadable; delete that shard to make it again")
    want = {"minutes": task.minutes, "warmup_s": task.warmup_s, "rate_scale": task.rate_scale,
            "view_radius_m": task.view_radius_m, "behaviour": asdict(task.behaviour), "layout": task.layout,
            "interventions": task.interventions}
    have = {"behaviour": made.get("demand", {}).get("behaviour", asdict(DriverBehaviour())),
            **{k: made.get(k) for k in want if k != "behaviour"}, "layout": made.get("layout", "recording"),
            "interventions": made.get("interventions", {}).get("decisions", 0)}
    differ = [f"{k} {have[k]} vs {want[k]}" for k in want if have[k] != want[k]]
    if differ:
        raise UserInputError(f"{shard} was made with other settings ({'; '.join(differ)}); "
                             "choose another --out or delete that shard")


def read_calibration(path: Path) -> tuple[DriverBehaviour, float, float | None]:
    """(behaviour, rate scale, view radius) from a `dipa-sumo calibrate` output file."""
    try:
        calib = json.loads(path.read_text())
        behaviour, rate, view = DriverBehaviour(**calib["behaviour"]), calib["rate_scale"], calib.get("view_radius_m")
        for name, value in (("rate_scale", rate), ("view_radius_m", 1.0 if view is None else view)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < 1e6:
                raise ValueError(f"{name} {value!r} is not a positive number")
        return behaviour, float(rate), None if view is None else float(view)
    except FileNotFoundError:
        raise UserInputError(f"--calibration {path}: file not found") from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise UserInputError(f"--calibration {path}: not a file written by `dipa-sumo calibrate` ({exc})") from None
    except OSError as exc:
        raise UserInputError(f"--calibration {path}: cannot be read ({exc.strerror})") from None
