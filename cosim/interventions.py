"""Interventions: an ego held to a candidate plan from a decision point, and how everyone
else reacts.

A decision point is an ego approaching the junction (APPROACH_M from its centre, faster
than 1 m/s, heading inward), looked for once a second. A branch reruns the simulation with
the same seed up to the decision (SUMO is deterministic for a seed, so the rerun stands
exactly where the first run stood) and then holds the ego to a plan with libsumo speed
control for the horizon; with SUMO's own plan nothing is held, and the branch repeats the
unbranched run. Rerunning is chosen over SUMO's saveState / loadState: it needs no care
for SUMO's random-number state (saved only with --save-state.rng) nor for what this package
keeps beside SUMO (the recorder's tracks, the bumper paths, the last positions velocities
are taken from).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from cosim.bridge import current_scene
from cosim.simulation import SumoSimulation
from dipa.data.features import HISTORY_FEATURES
from dipa.data.instances import InstanceSet, WindowConfig
from dipa.data.scenes import SceneSet
from dipa.data.tracks import FRAME_DT_S
from sumo_scenarios.catalog import Scenario

APPROACH_M = (15.0, 40.0)       # the ego's distance to the junction centre at a decision
PLAN_ACCEL_MPS2 = 2.0           # how fast a plan reaches its target speed
DECISION_EVERY_FRAMES = round(1.0 / FRAME_DT_S)     # decision points are looked for once a second
BRANCHING = ("rerun: the same seed simulated again up to the decision, then the ego held to the plan with "
             "libsumo speed control (speed mode 0: no yielding, no braking of its own)")


def sumo_vehicle_id(track_id: str) -> str:
    """A track's SUMO vehicle: a teleport starts track '<id>#1' of the same vehicle."""
    return track_id.split("#", 1)[0]


@dataclass(frozen=True)
class Plan:
    """A candidate: hold `target_mps` (reached at PLAN_ACCEL_MPS2), or SUMO's own driving
    when None."""

    name: str
    target_mps: float | None


def candidate_plans(speed_mps: float, limit_mps: float) -> list[Plan]:
    """Go on as SUMO would, stop (yield), slow to half, keep the speed, go at the limit."""
    return [Plan("sumo", None), Plan("stop", 0.0), Plan("slow", round(0.5 * speed_mps, 2)),
            Plan("keep", round(speed_mps, 2)), Plan("go", round(limit_mps, 2))]


def speed_profile(v0: float, plan: Plan, steps: int) -> np.ndarray:
    """[steps] speeds (m/s), one per future step, moving from v0 towards the plan's target."""
    target = v0 if plan.target_mps is None else plan.target_mps
    dv = PLAN_ACCEL_MPS2 * FRAME_DT_S
    v, out = v0, np.empty(steps)
    for t in range(steps):
        v = min(v + dv, target) if target > v else max(v - dv, target)
        out[t] = v
    return out


@dataclass
class DecisionPoint:
    """Where an ego decides: the frame (SUMO's 0.1 s steps), the ego's track id, its speed
    (m/s) and its lane's speed limit (m/s) then, and the scene's target instances at that
    frame (`instances`, `index` the ego's row; `scene` the SceneSet they came from)."""

    frame: int
    ego: str
    speed_mps: float
    limit_mps: float
    instances: InstanceSet = field(repr=False)
    index: int = 0
    scene: SceneSet | None = field(default=None, repr=False)

    def plans(self) -> list[Plan]:
        return candidate_plans(self.speed_mps, self.limit_mps)


class DecisionFinder:
    """Called after each step of `sim`: the decision point found at this frame, if one is
    due. The k-th of `count` is taken no earlier than k / count of the way through the time
    that leaves a horizon, so that decisions spread over the run; one per ego; `ego` (a
    track id) restricts them to one vehicle."""

    def __init__(self, sim: SumoSimulation, cfg: WindowConfig, count: int, ego: str | None = None):
        self.sim, self.cfg, self.count, self.ego = sim, cfg, count, ego
        self.start = sim.frame
        self.spacing = max(DECISION_EVERY_FRAMES, (sim.end_frame - cfg.future_frames - self.start) // max(count, 1))
        self.found: list[DecisionPoint] = []
        self.centre = np.asarray(sim.scenario.centre)

    @property
    def complete(self) -> bool:
        return len(self.found) >= self.count

    def __call__(self) -> DecisionPoint | None:
        sim, cfg = self.sim, self.cfg
        if self.complete or sim.frame % DECISION_EVERY_FRAMES or sim.frame + cfg.future_frames > sim.end_frame:
            return None
        if sim.frame < self.start + len(self.found) * self.spacing:
            return None
        scene = current_scene(sim, cfg)
        if scene is None:
            return None
        instances = scene.target_instances()
        ids = instances.track_ids[:, 0]
        offset = instances.origin - self.centre
        dist = np.hypot(*offset.T)
        speed = instances.history[:, 0, -1, HISTORY_FEATURES.index("speed")].astype(float)
        inward = offset[:, 0] * np.cos(instances.yaw) + offset[:, 1] * np.sin(instances.yaw) < 0
        approaching = (dist >= APPROACH_M[0]) & (dist <= APPROACH_M[1]) & (speed > 1.0) & inward
        taken = {d.ego for d in self.found}
        chosen = [i for i in np.flatnonzero(approaching)
                  if ids[i] not in taken and (self.ego is None or ids[i] == self.ego)]
        if not chosen:
            return None
        i = int(chosen[0])
        point = DecisionPoint(sim.frame, str(ids[i]), float(speed[i]),
                              float(sim._sumo.vehicle.getAllowedSpeed(sumo_vehicle_id(ids[i]))), instances, i, scene)
        self.found.append(point)
        return point


def run_branch(scenario: Scenario | str, minutes: float, seed: int, frame: int, ego: str, plan: Plan, v0: float,
               horizon: int, keep_from: int, progress: Callable[[int], None] | None = None,
               **simulation: object) -> pd.DataFrame:
    """Rerun `scenario` (`minutes`, `seed`; `simulation` the other SumoSimulation settings:
    warmup_s, rate_scale, behaviour, view_radius_m) to `frame`, hold track `ego` to `plan`
    from speed `v0` (m/s) for `horizon` steps, and return the recorded track table from
    frame `keep_from` to frame + horizon. `progress(frames)` hears the simulated frames after
    the warm-up, once a simulated second."""
    with SumoSimulation(scenario, minutes, **simulation) as sim:
        sim.reset(seed)
        sim.run_to(frame, progress)
        lib, vehicle = sim._sumo, sumo_vehicle_id(ego)
        speeds = speed_profile(v0, plan, horizon)
        if plan.target_mps is not None:
            lib.vehicle.setSpeedMode(vehicle, 0)      # a committed plan: no right-of-way yielding, no braking
        for t in range(horizon):
            if plan.target_mps is not None and vehicle in lib.vehicle.getIDList():
                lib.vehicle.setSpeed(vehicle, float(speeds[t]))
            sim.step()
        if progress is not None:
            progress(horizon)
        return sim.tracks(since_frame=keep_from)
