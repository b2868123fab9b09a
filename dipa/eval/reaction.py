"""Who cannot react to the ego's plan within the horizon: the agents whose predictions an
ego-conditioned predictor should not move with the plan (the causality check of `whatif`
and of `experiment plans`)."""

from __future__ import annotations

import numpy as np

from dipa.data.tracks import FRAME_DT_S

REACTION_ACCEL_MPS2 = 3.0       # the most an agent is taken to speed up or brake to react
REACH_MARGIN_M = 5.0            # beyond its reach by more than this, an agent cannot meet the ego
LANE_HALF_WIDTH_M = 2.0         # "ahead of the ego in its lane": within this of its heading line
CAUSALITY_DEFINITION = (
    "an agent cannot react to the ego's plan within the horizon if it is ahead of the ego in its lane (in front, "
    f"within {LANE_HALF_WIDTH_M:g} m of its heading line, heading within 30 degrees of it) or beyond reach (at every "
    f"step farther from the planned position than its speed times the time plus {REACTION_ACCEL_MPS2:g} m/s^2 of "
    f"acceleration and {REACH_MARGIN_M:g} m); change: mean over steps of the distance between the W_o-weighted mean "
    "positions predicted with and without the plan, averaged over plans and agents")


def cannot_react(path: np.ndarray, ego_xy: np.ndarray, ego_yaw: float, xy: np.ndarray, yaw: np.ndarray,
                 speed: np.ndarray) -> np.ndarray:
    """[N] whether each agent (positions xy [N, 2] m, yaw [N] rad, speed [N] m/s, now) cannot
    react within the horizon to the ego at ego_xy [2] heading ego_yaw that follows `path`
    [T, 2] (m, one position per FRAME_DT_S step; any frame common to all): CAUSALITY_DEFINITION."""
    c, s = np.cos(ego_yaw), np.sin(ego_yaw)
    rel = xy - ego_xy
    along, across = rel @ np.array([c, s]), rel @ np.array([-s, c])
    ahead = (along > 0) & (np.abs(across) < LANE_HALF_WIDTH_M) & (np.cos(yaw - ego_yaw) > np.cos(np.radians(30)))
    t = np.arange(1, len(path) + 1) * FRAME_DT_S                                          # [T]
    reach = speed[:, None] * t + 0.5 * REACTION_ACCEL_MPS2 * t**2 + REACH_MARGIN_M        # [N, T]
    apart = np.hypot(*(path[None] - xy[:, None]).transpose(2, 0, 1))                      # [N, T]
    return ahead | (apart > reach).all(1)
