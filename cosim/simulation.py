"""A libsumo simulation of one scenario at 0.1 s steps, recording every agent each step.

libsumo holds one simulation per process: run parallel simulations in separate
processes (see cosim.pool).
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from cosim.bumper_paths import PATH_CENTRE_MIN_LENGTH_M, BumperPaths
from cosim.garbage_collection import startup_objects_frozen
from cosim.recorder import TrackRecorder, sumo_to_centre
from cosim.ssm import ssm_options
from dipa.data.kinematics import VEHICLE_TYPES, overlapping_footprint_pairs
from dipa.data.tracks import FRAME_DT_S, FRAMES_PER_MINUTE
from dipa.io.atomic import process_running
from sumo_scenarios.build import build_network
from sumo_scenarios.catalog import Scenario, get_scenario
from sumo_scenarios.demand import DemandConfig, DriverBehaviour, write_routes
from sumo_scenarios.errors import ScenarioError
from sumo_scenarios.install import sumo_home

VCLASS_TO_AGENT = {"passenger": "car", "truck": "truck", "trailer": "truck", "bus": "bus", "coach": "bus",
                   "motorcycle": "motorcycle", "moped": "motorcycle", "bicycle": "bicycle"}


_SCRATCH = re.compile(r"^dipa-sumo-(?:\w+-)?(\d+)-")


def scratch_prefix(kind: str = "") -> str:
    """The prefix of a scratch folder in the system's temporary folder: it names this
    process, so that one a killed run left is known (remove_dead_scratch) and removed."""
    return f"dipa-sumo-{kind + '-' if kind else ''}{os.getpid()}-"


def remove_dead_scratch() -> None:
    """Remove the scratch folders of runs that no longer run (killed, or out of memory)."""
    root = Path(tempfile.gettempdir())
    for entry in root.glob("dipa-sumo-*"):
        m = _SCRATCH.match(entry.name)
        if m and entry.is_dir() and not process_running(int(m.group(1))):
            shutil.rmtree(entry, ignore_errors=True)


def sumo_options(net: Path, routes: Path, seed: int, error_log: Path) -> list[str]:
    """The SUMO command line every run uses (also written to each shard's manifest)."""
    return ["sumo", "--net-file", str(net), "--route-files", str(routes), "--step-length", f"{FRAME_DT_S}",
            "--seed", str(seed), "--lanechange.duration", "3.0", "--time-to-teleport", "120",
            # vehicles that collide (junctions included) are removed: their tracks end
            # instead of exporting two overlapping footprints
            "--collision.action", "remove", "--collision.check-junctions", "true",
            "--no-step-log", "true", "--duration-log.disable", "true", "--no-warnings", "true",
            "--error-log", str(error_log)]


class SumoSimulation:
    """`reset(seed)`, `step()`, and the agents' histories as a track table (trajdata style).

    Frames count 0.1 s steps from the start of the simulation; the first `warmup_s`
    seconds fill the network and are not recorded. A teleport ends the vehicle's track
    and its reappearance starts a new one ('<id>#1', '<id>#2', ...).
    """

    def __init__(self, scenario: Scenario | str, minutes: float, warmup_s: float = 60.0,
                 rate_scale: float = 1.0, workdir: Path | None = None,
                 behaviour: DriverBehaviour = DriverBehaviour(), view_radius_m: float | None = None,
                 ssm: bool = False):
        self.scenario = get_scenario(scenario) if isinstance(scenario, str) else scenario
        self.duration_s = warmup_s + 60.0 * minutes
        self.warmup_s = warmup_s
        self.rate_scale = rate_scale
        self.behaviour = behaviour
        # like a drone's field of view: only agents within this distance of the junction
        # centre are recorded (None: the whole network)
        self.view_radius_m = view_radius_m
        if workdir is None:
            remove_dead_scratch()
        self._tmp = None if workdir else tempfile.TemporaryDirectory(prefix=scratch_prefix())
        self.workdir = Path(workdir) if workdir else Path(self._tmp.name)
        # with `ssm`, SUMO's surrogate-safety device logs here (complete once the run is closed)
        self.ssm_log = self.workdir / "ssm.xml" if ssm else None
        self.frame = 0
        self.recorder = TrackRecorder(self.scenario.name)
        self.demand: dict = {}
        self.options: list[str] = []
        self.net_file: Path | None = None
        self._static: dict[str, tuple[float, float, str]] = {}
        self._segment: dict[str, int] = {}
        self._bumper_paths = BumperPaths()
        self._last_centre: dict[str, tuple[int, float, float]] = {}
        self._running = False
        self.teleports = 0
        self.overlap_removals = 0   # vehicles removed because their footprints overlapped

    @property
    def end_frame(self) -> int:
        return int(round(self.duration_s / FRAME_DT_S))

    @property
    def done(self) -> bool:
        return self.frame >= self.end_frame

    def reset(self, seed: int) -> None:
        """Start (or restart) the simulation with `seed` for demand and SUMO, then warm up."""
        self.close()
        sumo_home()
        import libsumo  # after SUMO_HOME is set

        self._sumo = libsumo
        net = self.net_file = build_network(self.scenario)
        routes = self.workdir / "routes.rou.xml"
        self.workdir.mkdir(parents=True, exist_ok=True)
        demand = DemandConfig(self.duration_s, self.rate_scale, self.behaviour)
        self.demand = write_routes(self.scenario, demand, seed, routes)
        error_log = self.workdir / "sumo-errors.log"
        self.options = sumo_options(net, routes, seed, error_log) + (ssm_options(self.ssm_log) if self.ssm_log else [])
        try:
            libsumo.start(self.options)
        except Exception as exc:  # libsumo raises TraCIException; its text or the log holds SUMO's words
            log = error_log.read_text() if error_log.exists() else ""
            logged = " ".join(line for line in log.splitlines() if line.startswith("Error"))
            msg = " ".join(str(exc).split()) if str(exc) and str(exc) != "Process Error" else logged or "no message"
            raise ScenarioError(f"SUMO failed to start for {self.scenario.name}: {msg}") from None
        self._running = True
        self.recorder.close()
        self.recorder = TrackRecorder(self.scenario.name, spill_root=self.workdir)
        self._static.clear()
        self._segment.clear()
        self._bumper_paths.clear()
        self._last_centre = {}
        self.frame = 0
        self.teleports = 0
        self.overlap_removals = 0
        for _ in range(int(round(self.warmup_s / FRAME_DT_S))):
            self.step(record=False)

    def step(self, record: bool = True) -> None:
        """Advance 0.1 s and (unless `record` is False) record every vehicle and person.

        Each step also ends the tracks of vehicles that teleport: their reappearance starts a
        new track id."""
        self._sumo.simulationStep()
        self.frame += 1
        for vid in self._sumo.simulation.getStartingTeleportIDList():
            self._segment[vid] = self._segment.get(vid, 0) + 1
            self._bumper_paths.forget(vid)
            self.teleports += 1
        self._record(store=record)

    def _record(self, store: bool = True) -> None:
        """Observe every agent; keep the frame in the recorder only if `store` (during the
        warm-up the observation still feeds the long vehicles' paths and the velocities)."""
        v, p = self._sumo.vehicle, self._sumo.person
        vids = v.getIDList()
        pids = p.getIDList()
        n = len(vids) + len(pids)
        if n == 0:
            return
        xs, ys, angle, speed = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
        length, width, front = np.empty(n), np.empty(n), np.ones(n)
        ids, types = [], []
        for i, vid in enumerate(vids):
            xs[i], ys[i] = v.getPosition(vid)
            angle[i], speed[i] = v.getAngle(vid), v.getSpeed(vid)
            if vid not in self._static:
                self._static[vid] = (v.getLength(vid), v.getWidth(vid),
                                     VCLASS_TO_AGENT.get(v.getVehicleClass(vid), "car"))
            length[i], width[i], t = self._static[vid]
            seg = self._segment.get(vid, 0)
            ids.append(vid if seg == 0 else f"{vid}#{seg}")
            types.append(t)
        for j, pid in enumerate(pids):
            i = len(vids) + j
            xs[i], ys[i] = p.getPosition(pid)
            angle[i], speed[i] = p.getAngle(pid), p.getSpeed(pid)
            key = "P" + pid
            if key not in self._static:
                self._static[key] = (p.getLength(pid), p.getWidth(pid), "pedestrian")
            length[i], width[i], t = self._static[key]
            front[i] = 0.0  # a person's position is taken as its centre
            ids.append(key)
            types.append(t)
        cx, cy, yaw = sumo_to_centre(xs, ys, angle, length * front)
        for i in np.flatnonzero(length[:len(vids)] >= PATH_CENTRE_MIN_LENGTH_M):
            cx[i], cy[i], yaw[i] = self._bumper_paths.centre(vids[i], xs[i], ys[i], length[i], cx[i], cy[i])
        removed = self._remove_overlapping(vids, types, cx, cy, yaw, length, width)
        if removed is not None:
            keep = np.ones(n, bool)
            keep[removed] = False
            ids, types = [i for i, k in zip(ids, keep) if k], [t for t, k in zip(types, keep) if k]
            cx, cy, yaw, speed, length, width = (a[keep] for a in (cx, cy, yaw, speed, length, width))
        if len(self._bumper_paths) > 2 * len(vids) + 16:   # forget vehicles that have left
            self._bumper_paths.keep_only(set(vids))
        vx, vy = self._velocities(ids, cx, cy, speed, yaw)
        if self.view_radius_m is not None:
            seen = np.hypot(cx - self.scenario.centre[0], cy - self.scenario.centre[1]) <= self.view_radius_m
            ids, types = [i for i, k in zip(ids, seen) if k], [t for t, k in zip(types, seen) if k]
            cx, cy, yaw, vx, vy, length, width = (a[seen] for a in (cx, cy, yaw, vx, vy, length, width))
        if store:
            self.recorder.add(self.frame, ids, cx, cy, yaw, vx, vy, length, width, types)

    def _remove_overlapping(self, vids: tuple[str, ...], types: list[str], cx: np.ndarray, cy: np.ndarray,
                            yaw: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray | None:
        """Remove from SUMO both vehicles of every pair whose footprints overlap (shrunk as
        the realism check shrinks them), as --collision.action remove does for the
        collisions SUMO sees; their tracks end on the frame before. SUMO checks only
        vehicles on one lane or one junction, so two lanes drawn closer than the vehicles
        are wide, or two internal lanes leaving one approach, let bodies overlap unseen.
        Returns the removed rows (None: none)."""
        rows = np.array([k for k, t in enumerate(types[:len(vids)]) if t in VEHICLE_TYPES], np.int64)
        if len(rows) < 2:
            return None
        i, j = overlapping_footprint_pairs(np.stack([cx[rows], cy[rows]], 1), yaw[rows], length[rows],
                                           width[rows])
        if len(i) == 0:
            return None
        removed = np.unique(rows[np.concatenate([i, j])])
        for k in removed:
            self._sumo.vehicle.remove(vids[k])
            self._bumper_paths.forget(vids[k])
        self.overlap_removals += len(removed)
        return removed

    def _velocities(self, ids: list[str], cx: np.ndarray, cy: np.ndarray, speed: np.ndarray,
                    yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity of each centre from its previous frame's centre (so exported velocities
        agree with exported positions); SUMO's speed along the heading on a track's first frame."""
        vx, vy = speed * np.cos(yaw), speed * np.sin(yaw)
        last = self._last_centre
        for i, key in enumerate(ids):
            prev = last.get(key)
            if prev is not None and prev[0] == self.frame - 1:
                vx[i], vy[i] = (cx[i] - prev[1]) / FRAME_DT_S, (cy[i] - prev[2]) / FRAME_DT_S
        self._last_centre = {key: (self.frame, cx[i], cy[i]) for i, key in enumerate(ids)}
        return vx, vy

    def tracks(self, since_frame: int | None = None) -> pd.DataFrame:
        """The recorded track table (frames >= since_frame)."""
        return self.recorder.table(since_frame)

    def run(self, progress=None) -> pd.DataFrame:
        """Step to the end and return the track table; `progress(frames)` is called every
        simulated second."""
        self.run_to_end(progress)
        return self.tracks()

    def run_to_end(self, progress=None, after_step: Callable[[], object] | None = None) -> None:
        """Step to the end (run_to)."""
        self.run_to(self.end_frame, progress, after_step)

    def run_to(self, frame: int, progress=None, after_step: Callable[[], object] | None = None) -> None:
        """Step until `frame` (at most the end) with memory flat: every simulated minute the
        recorded frames go to the recorder's Arrow parts (read them with
        recorder.track_chunks()). `progress(frames)` is called every simulated second,
        `after_step()` after every step."""
        per_s = int(round(1.0 / FRAME_DT_S))
        with startup_objects_frozen():
            while not self.done and self.frame < frame:
                self.step()
                if after_step is not None:
                    after_step()
                if progress is not None and self.frame % per_s == 0:
                    progress(per_s)
                if self.frame % FRAMES_PER_MINUTE == 0:
                    self.recorder.spill(self.frame + 1)

    def close(self) -> None:
        if self._running:
            self._sumo.close()
            self._running = False

    def __enter__(self) -> SumoSimulation:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
        self.recorder.close()
        if self._tmp is not None:
            self._tmp.cleanup()
