"""Predicted conflict risk against realised conflicts, for every pair of predicted agents
at every prediction time: online (simulate --conflicts) and offline (evaluate --conflicts).

A pair is two targets predicted at the same time in the same scene whose centres are
within PAIR_RADIUS_M now. Its realised outcome: the least distance between their
footprints over the horizon (from the realised tracks) and whether it is within the
margin; pairs with a censored future (either agent left) are not scored. Its type comes
from the two headings now (dipa.conflicts.conflict_type).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from dipa.conflicts import (DEFAULT_MARGIN_M, AgentMixture, brier, conflict_probabilities, conflict_type,
                            expected_calibration_error, rectangle_distance, reliability, roc_auc)
from dipa.data.instances import DEFAULT_SIZE_M
from dipa.data.kinematics import CONFLICT_MIN_ANGLE_RAD, CONFLICT_RADIUS_M
from dipa.data.tracks import FRAME_DT_S
from dipa.geometry import rectangle_corners

PAIR_RADIUS_M = 30.0
CONFLICT_SAMPLES = 128
CONFLICT_DEFINITION = (f"footprints within {DEFAULT_MARGIN_M} m at some step of the horizon; pairs of agents "
                       f"predicted at the same time within {PAIR_RADIUS_M:.0f} m of each other; predicted by "
                       f"seeded Monte Carlo, {CONFLICT_SAMPLES} samples per agent")


def _sizes(rows: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    fallback = rows["agent_type"].map(DEFAULT_SIZE_M)
    length = rows["length"].fillna(fallback.map(lambda s: s[0])).to_numpy(float)
    width = rows["width"].fillna(fallback.map(lambda s: s[1])).to_numpy(float)
    return length, width


PAIR_COLUMNS = ("predictor", "scene", "frame", "track_a", "track_b", "type", "probability", "probability_se",
                "realised_min_distance_m", "realised", "ttc_s", "pet_s")


def score_conflicts(blocks: list[dict], tracks: pd.DataFrame, margin_m: float = DEFAULT_MARGIN_M,
                    radius_m: float = PAIR_RADIUS_M, samples: int = CONFLICT_SAMPLES,
                    seed: int | np.random.Generator = 0) -> pd.DataFrame:
    """One row per predictor and scored pair: scene, frame, track_a, track_b, type,
    probability (and its standard error), realised_min_distance_m, realised, and two
    realised surrogate measures from the tracks: ttc_s (time to collision at constant
    velocity from now) and pet_s (post-encroachment time over the realised paths).

    `blocks` are prediction blocks (dipa.prediction_file.world_block); `tracks` the track
    table holding the realised futures, keyed like the blocks (scene, track_id, frame).
    `seed` may be a Generator, so that blocks scored in several calls draw one sequence.
    """
    rng = np.random.default_rng(seed)
    by_key = tracks.set_index(["scene", "track_id", "frame"]).sort_index()
    rows = []
    for block in blocks:
        for (scene, frame), index in _ticks(block):
            rows += _score_tick(block, scene, frame, index, by_key, margin_m, radius_m, samples, rng)
    return pd.DataFrame(rows, columns=list(PAIR_COLUMNS))


def _ticks(block: dict):
    keys = pd.DataFrame({"scene": block["scene"], "frame": block["frame"]})
    return keys.groupby(["scene", "frame"]).indices.items()


def _score_tick(block, scene, frame, index, by_key, margin_m, radius_m, samples, rng) -> list[dict]:
    ids = np.asarray(block["track_id"])[index]
    try:
        now = by_key.loc[[(scene, t, int(frame)) for t in ids]]
    except KeyError:
        return []
    xy = now[["x", "y"]].to_numpy(float)
    a, b = np.triu_indices(len(ids), 1)
    near = np.linalg.norm(xy[a] - xy[b], axis=1) <= radius_m
    a, b = a[near], b[near]
    if len(a) == 0:
        return []
    horizon = block["means"].shape[2]
    future = [_future(by_key, scene, t, int(frame), horizon) for t in ids]
    complete = np.array([f is not None for f in future])
    keep = complete[a] & complete[b]
    a, b = a[keep], b[keep]
    if len(a) == 0:
        return []
    length, width = _sizes(now.reset_index())
    yaw = now["yaw"].to_numpy(float)
    agents = [AgentMixture(block["weights"][i], block["means"][i], block["scales"][i], block["rho"][i],
                           float(yaw[k]), float(length[k]), float(width[k])) for k, i in enumerate(index)]
    p, se, _ = conflict_probabilities(agents, xy, np.stack([a, b], 1), margin_m, samples, rng)
    out = []
    for (i, j, pij, sij) in zip(a, b, p, se):
        fi, fj = future[i], future[j]
        ci = rectangle_corners(fi[:, :2], fi[:, 2], length[i], width[i])
        cj = rectangle_corners(fj[:, :2], fj[:, 2], length[j], width[j])
        dist = float(rectangle_distance(ci, cj).min())
        vel = now[["vx", "vy"]].to_numpy(float)
        out.append({"predictor": block["predictor"], "scene": scene, "frame": int(frame), "track_a": ids[i],
                    "track_b": ids[j], "type": conflict_type(yaw[i], yaw[j]), "probability": float(pij),
                    "probability_se": float(sij), "realised_min_distance_m": dist, "realised": dist <= margin_m,
                    "ttc_s": time_to_collision(xy[[i, j]], vel[[i, j]], yaw[[i, j]], length[[i, j]], width[[i, j]],
                                               len(fi)),
                    "pet_s": post_encroachment_time(np.vstack([xy[i], fi[:, :2]]), np.vstack([xy[j], fj[:, :2]]))})
    return out


def time_to_collision(xy: np.ndarray, velocity: np.ndarray, yaw: np.ndarray, length: np.ndarray,
                      width: np.ndarray, steps: int) -> float:
    """Seconds until the two footprints touch if both kept their velocity now (xy, velocity
    [2, 2], yaw, sizes [2]); NaN if they do not within `steps` frames or touch already."""
    t = np.arange(1, steps + 1) * FRAME_DT_S
    paths = xy[:, None, :] + velocity[:, None, :] * t[None, :, None]            # [2, T, 2]
    corners = [rectangle_corners(paths[k], np.full(steps, yaw[k]), length[k], width[k]) for k in (0, 1)]
    now = [rectangle_corners(xy[k], np.array(yaw[k]), length[k], width[k]) for k in (0, 1)]
    if float(rectangle_distance(now[0], now[1])) == 0.0:
        return float("nan")
    hit = np.flatnonzero(rectangle_distance(corners[0], corners[1]) == 0.0)
    return float(t[hit[0]]) if len(hit) else float("nan")


def post_encroachment_time(path_a: np.ndarray, path_b: np.ndarray) -> float:
    """Seconds between one agent leaving a point and the other reaching it, over two realised
    paths [T, 2] that cross (centres within CONFLICT_RADIUS_M, headings at least
    CONFLICT_MIN_ANGLE_RAD apart, as the realism's conflict points); NaN where they do not."""
    d = np.linalg.norm(path_a[:, None, :] - path_b[None, :, :], axis=-1)
    ha = np.arctan2(*np.gradient(path_a, axis=0)[:, ::-1].T)
    hb = np.arctan2(*np.gradient(path_b, axis=0)[:, ::-1].T)
    angle = np.abs((ha[:, None] - hb[None, :] + np.pi) % (2 * np.pi) - np.pi)
    i, j = np.nonzero((d <= CONFLICT_RADIUS_M) & (angle >= CONFLICT_MIN_ANGLE_RAD))
    return float(np.abs(i - j).min() * FRAME_DT_S) if len(i) else float("nan")


def _future(by_key: pd.DataFrame, scene: str, track_id: str, frame: int, horizon: int) -> np.ndarray | None:
    """[T, 3] realised x, y, yaw after `frame`, or None if any step is missing."""
    try:
        rows = by_key.loc[(scene, track_id)]
    except KeyError:
        return None
    rows = rows.loc[frame + 1:frame + horizon]
    if len(rows) != horizon:
        return None
    return rows[["x", "y", "yaw"]].to_numpy(float)


def summarise_conflicts(pairs: pd.DataFrame, margin_m: float = DEFAULT_MARGIN_M) -> dict:
    """Per predictor: n_pairs, n_realised, brier, auc, ece (10 bins), the reliability bins
    and the same scores by conflict type; null scores where a set cannot have them (AUC
    needs both outcomes)."""
    out = {}
    for name, g in pairs.groupby("predictor"):
        out[name] = _scores(g) | {"margin_m": margin_m, "reliability": reliability(g["probability"], g["realised"]),
                                  "by_type": {t: _scores(s) for t, s in g.groupby("type")}}
    return out


def _scores(g: pd.DataFrame) -> dict:
    p, y = g["probability"].to_numpy(float), g["realised"].to_numpy(bool)

    def finite(v: float) -> float | None:   # JSON has no NaN: a score that cannot be computed is null
        return v if np.isfinite(v) else None

    return {"n_pairs": int(len(g)), "n_realised": int(y.sum()), "brier": finite(brier(p, y)),
            "auc": finite(roc_auc(p, y)), "ece": finite(expected_calibration_error(p, y))}


def conflict_line(name: str, c: dict) -> str:
    """One printed line of a predictor's conflict scores."""
    def scores(d: dict) -> str:
        return ", ".join(f"{k} {d[k]:.3f}" if d[k] is not None else f"{k} n/a" for k in ("brier", "auc", "ece"))

    line = f"{name} conflict risk: {c['n_pairs']} pairs, {c['n_realised']} realised conflicts; {scores(c)}"
    if "ssm" in c:
        line += f"; against SUMO's SSM device ({c['ssm']['n_realised']} conflicts): {scores(c['ssm'])}"
    return line
