"""What-if queries for an ego vehicle: which of its candidate plans is safest?

At a decision point (cosim.interventions: the ego approaching the junction) each
candidate plan (a target speed reached at a comfortable rate, or SUMO's own driving) is
scored twice:

- predicted risk: the ego's path under the plan (the geometry of its most probable
  predicted mode, retimed by the plan's speed profile; for SUMO's own driving, the ego's
  own predicted mixture) against the other agents' predicted mixtures at the same step:
  P(conflict with any of them) = 1 - prod(1 - p_j), p_j from dipa.eval.conflicts;
- realised: the simulation is rerun with the same seed up to the decision and then the
  ego is held to its plan with libsumo speed control for the horizon; the least footprint
  distance to any other agent is its realised severity (closer is more severe).

`rank_agreement` is the Spearman rank correlation between predicted risk and realised
closeness (minus the least distance) over a decision's candidates; where the risks tie
(all near zero, as when no plan comes close to anyone), the expected least distance the
prediction implies breaks the ties, so that the ranking is still the prediction's own.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cosim.interventions import DecisionFinder, Plan, candidate_plans, run_branch, speed_profile
from cosim.simulation import SumoSimulation
from dipa.data.features import HISTORY_FEATURES
from dipa.data.instances import WindowConfig
from dipa.data.tracks import FRAME_DT_S, footprint_sizes
from dipa.eval.conflicts import DEFAULT_MARGIN_M, AgentMixture, conflict_probabilities
from dipa.eval.evaluation import Predictor
from dipa.geometry import rectangles_distance
from dipa.prediction import require_finite
from sumo_scenarios.catalog import Scenario

NEIGHBOUR_RADIUS_M = 40.0
PLAN_SIGMA_M = 0.3              # the ego's own spread about its planned path
RISK_SAMPLES = 128


def retimed_path(start: np.ndarray, geometry: np.ndarray, yaw0: float, speeds: np.ndarray) -> np.ndarray:
    """Positions [T, 2] along start -> geometry [P, 2] at the speeds' arc lengths; straight
    on along the last direction past the end of the geometry."""
    pts = np.vstack([start, geometry])
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.r_[0.0, np.cumsum(seg)]
    along = np.cumsum(speeds) * FRAME_DT_S
    d = pts[-1] - pts[-2] if seg[-1] > 1e-6 else np.array([np.cos(yaw0), np.sin(yaw0)])
    d = d / max(np.hypot(*d), 1e-9)
    x = np.interp(along, s, pts[:, 0]) + np.maximum(along - s[-1], 0.0) * d[0]
    y = np.interp(along, s, pts[:, 1]) + np.maximum(along - s[-1], 0.0) * d[1]
    return np.stack([x, y], 1)


FAR_M = 1e3     # the distance that stands for "nobody near"


def predicted_severity(candidate: dict) -> float:
    """Ranks candidates by predicted risk, ties broken by the expected least distance (a
    distance term below 1e-3, so it never outweighs a difference in risk)."""
    least = candidate["predicted_least_distance_m"]
    return candidate["predicted_risk"] + 1e-3 / (1.0 + (FAR_M if least is None else least))


def spearman(a: np.ndarray, b: np.ndarray) -> float | None:
    """Rank correlation (average ranks for ties); None when either side is constant."""
    from scipy.stats import spearmanr

    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return None
    return float(spearmanr(a, b).statistic)


def find_decisions(sim: SumoSimulation, predictor: Predictor, cfg: WindowConfig, seed: int, count: int,
                   ego: str | None) -> list[dict]:
    """Run until `count` decision points are found, spread over the run
    (cosim.interventions.DecisionFinder). Each holds the frame, the ego, every predicted
    target's world mixture and its state now."""
    sim.reset(seed)
    finder = DecisionFinder(sim, cfg, count, ego)
    decisions = []
    while not sim.done and not finder.complete:
        sim.step()
        point = finder()
        if point is None:
            continue
        instances, ids = point.instances, point.instances.track_ids[:, 0]
        tensors = point.scene.tensors()
        batch = tensors.target_batch()
        predicted = predictor.predict_scene(tensors)
        require_finite(predicted, "the what-if predictor", lambda k, ids=ids: f"vehicle {ids[k]!r} at step {sim.frame}")
        world = predicted.to_world(batch.origin, batch.yaw)
        speed = instances.history[:, 0, -1, HISTORY_FEATURES.index("speed")].astype(float)
        decisions.append({"frame": point.frame, "ego": point.ego, "ego_index": point.index, "ids": ids,
                          "speed": speed, "limit_mps": point.limit_mps, "origin": instances.origin,
                          "yaw": instances.yaw, "now": sim.tracks(since_frame=sim.frame).set_index("track_id"),
                          "world": {k: getattr(world, k)[:, 0].double().numpy()
                                    for k in ("weights", "means", "scales", "rho")}})
    return decisions


def predicted_risk(decision: dict, plan: Plan, rng: np.random.Generator, margin_m: float = DEFAULT_MARGIN_M
                   ) -> tuple[float, float | None]:
    """P(the ego under `plan` conflicts with any other predicted agent), and the expected
    least footprint distance (m) to the nearest of them (None with nobody near)."""
    w, i = decision["world"], decision["ego_index"]
    steps = w["means"].shape[2]
    geometry = w["means"][i][int(np.argmax(w["weights"][i]))]
    path = retimed_path(decision["origin"][i], geometry, decision["yaw"][i],
                        speed_profile(float(decision["speed"][i]), plan, steps))
    now = decision["now"]
    length, width = footprint_sizes(now.loc[decision["ids"]])     # [N] each, in the decision's order
    ego_size = (length[i], width[i])
    others = [j for j in range(len(decision["ids"])) if j != i
              and np.hypot(*(decision["origin"][j] - decision["origin"][i])) <= NEIGHBOUR_RADIUS_M]
    if not others:
        return 0.0, None
    if plan.target_mps is None:     # SUMO's own driving: what the predictor expects the ego to do
        ego_agent = AgentMixture(w["weights"][i], w["means"][i], w["scales"][i], w["rho"][i],
                                 float(decision["yaw"][i]), float(ego_size[0]), float(ego_size[1]))
    else:
        ego_agent = AgentMixture(np.ones(1), path[None], np.full((1, steps, 2), PLAN_SIGMA_M), np.zeros((1, steps)),
                                 float(decision["yaw"][i]), float(ego_size[0]), float(ego_size[1]))
    agents = [ego_agent]
    for j in others:
        agents.append(AgentMixture(w["weights"][j], w["means"][j], w["scales"][j], w["rho"][j],
                                   float(decision["yaw"][j]), float(length[j]), float(width[j])))
    starts = np.vstack([decision["origin"][i], decision["origin"][others]])
    pairs = np.stack([np.zeros(len(others), int), np.arange(1, len(others) + 1)], 1)
    p, _, least = conflict_probabilities(agents, starts, pairs, margin_m, RISK_SAMPLES, rng)
    return float(1.0 - np.prod(1.0 - p)), float(least.min())


def realised_outcome(scenario, minutes: float, warmup_s: float, seed: int, decision: dict, plan: Plan,
                     horizon: int, behaviour=None, margin_m: float = DEFAULT_MARGIN_M) -> dict:
    """Rerun with the same seed to the decision, hold the ego to `plan` for `horizon` steps
    (cosim.interventions.run_branch); the least footprint distance (m) to any other agent,
    and whether it is a conflict."""
    kwargs = {"warmup_s": warmup_s} | ({} if behaviour is None else {"behaviour": behaviour})
    after = run_branch(scenario, minutes, seed, decision["frame"], decision["ego"], plan,
                       float(decision["speed"][decision["ego_index"]]), horizon, decision["frame"] + 1, **kwargs)
    own = after[after["track_id"] == decision["ego"]].set_index("frame")
    others = after[after["track_id"] != decision["ego"]]
    best = np.inf
    if not own.empty:
        rows = others[others["frame"].isin(own.index)]
        if not rows.empty:
            mine = own.loc[rows["frame"].to_numpy()]           # the ego at each row's frame
            best = float(rectangles_distance(
                mine[["x", "y"]].to_numpy(), mine["yaw"].to_numpy(), *footprint_sizes(mine),
                rows[["x", "y"]].to_numpy(), rows["yaw"].to_numpy(), *footprint_sizes(rows)).min())
    # the ego removed by a collision before the horizon ended counts as a conflict at 0 m
    collided = len(own) < horizon
    distance = 0.0 if collided else best
    return {"min_distance_m": None if not np.isfinite(distance) else distance,
            "conflict": bool(collided or distance <= margin_m), "ego_collided": bool(collided)}


WHATIF_DEFINITION = ("predicted_risk: P(conflict with any other agent within the horizon) for the ego on its "
                     "plan; realised: least footprint distance to any other agent when the ego is held to the "
                     "plan from the same state; rank_agreement: Spearman correlation of predicted risk and "
                     "realised closeness over a decision's candidates")


def score_decisions(decisions: list[dict], scenario: Scenario, minutes: float, warmup_s: float, seed: int,
                    future_frames: int, on_decision: Callable[[int, dict, int], None] | None = None) -> list[dict]:
    """Every decision's candidate plans, each with its predicted risk (seeded by `seed`) and
    the outcome of a counterfactual rerun of `scenario` (`minutes` after `warmup_s`, `seed`)
    with the ego held to it, and the decision's rank agreement (WHATIF_DEFINITION).
    `on_decision(n, decision, plans)` is told before the n-th decision (from 1) is scored."""
    rng = np.random.default_rng(seed)
    out = []
    for n, d in enumerate(decisions, 1):
        speed = float(d["speed"][d["ego_index"]])
        plans = candidate_plans(speed, d["limit_mps"])
        if on_decision is not None:
            on_decision(n, d, len(plans))
        candidates = []
        for plan in plans:
            risk, least = predicted_risk(d, plan, rng)
            realised = realised_outcome(scenario, minutes, warmup_s, seed, d, plan, future_frames)
            candidates.append({"plan": plan.name, "target_mps": plan.target_mps, "predicted_risk": risk,
                               "predicted_least_distance_m": least, "realised": realised})
        realised_closeness = [-(FAR_M if c["realised"]["min_distance_m"] is None else c["realised"]["min_distance_m"])
                              for c in candidates]
        agreement = spearman(np.array([predicted_severity(c) for c in candidates]), np.array(realised_closeness))
        out.append({"frame": d["frame"], "time_s": d["frame"] * FRAME_DT_S, "ego": d["ego"], "ego_speed_mps": speed,
                    "candidates": candidates, "rank_agreement": agreement})
    return out
