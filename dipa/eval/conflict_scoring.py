"""Predicted conflict risk against realised conflicts, for every pair of predicted agents
at every prediction time: online (simulate --conflicts) and offline (evaluate --conflicts).

A pair is two targets predicted at the same time in the same scene whose centres are
within PAIR_RADIUS_M now. Its realised outcome: the least distance between their
footprints over the horizon (from the realised tracks) and whether it is within the
margin; pairs with a censored future (either agent left) are not scored. Its type comes
from the two headings now (dipa.eval.conflicts.conflict_type).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from dipa.data.kinematics import encroachment_gaps
from dipa.data.track_columns import TrackColumns, realised_after
from dipa.data.tracks import FRAME_DT_S, footprint_sizes
from dipa.eval.conflicts import (
    DEFAULT_MARGIN_M,
    AgentMixture,
    average_precision,
    brier,
    conflict_probabilities,
    conflict_type,
    expected_calibration_error,
    reliability,
    roc_auc,
)
from dipa.eval.intervals import ClusterBootstrap, interval
from dipa.geometry import rectangles_distance
from dipa.io.prediction_file import PredictionArrays

PAIR_RADIUS_M = 30.0
CONFLICT_SAMPLES = 128
CONFLICT_DEFINITION = (f"footprints within {DEFAULT_MARGIN_M} m at some step of the horizon; pairs of agents "
                       f"predicted at the same time within {PAIR_RADIUS_M:.0f} m of each other; predicted by "
                       f"seeded Monte Carlo, {CONFLICT_SAMPLES} samples per agent")


PAIR_COLUMNS = ("predictor", "scene", "frame", "track_a", "track_b", "type", "probability", "probability_se",
                "realised_min_distance_m", "realised", "ttc_s", "pet_s")


def score_conflicts(blocks: list[PredictionArrays], tracks: pd.DataFrame, margin_m: float = DEFAULT_MARGIN_M,
                    radius_m: float = PAIR_RADIUS_M, samples: int = CONFLICT_SAMPLES,
                    seed: int | np.random.Generator = 0) -> pd.DataFrame:
    """One row per predictor and scored pair: scene, frame, track_a, track_b, type,
    probability (and its standard error), realised_min_distance_m, realised, and two
    realised surrogate measures from the tracks: ttc_s (time to collision at constant
    velocity from now) and pet_s (post-encroachment time over the realised paths).

    `blocks` are prediction blocks (dipa.io.prediction_file.world_block), joined per
    predictor first, so that a batch or a worker's share that cuts through one prediction
    time loses none of its pairs; `tracks` the track table holding the realised futures,
    keyed like the blocks (scene, track_id, frame). `seed` may be a Generator, so that
    blocks scored in several calls draw one sequence.
    """
    rng = np.random.default_rng(seed)
    columns = TrackColumns.from_table(tracks)
    parts = []
    for block in PredictionArrays.by_predictor(blocks):
        ticks = [t for (scene, frame), index in _ticks(block)
                 if (t := _tick(block, scene, int(frame), index, columns, radius_m)) is not None]
        for group in _batches(ticks):
            parts.append(_score_ticks(block, group, margin_m, samples, rng))
    if not parts:
        return pd.DataFrame([], columns=list(PAIR_COLUMNS))
    return pd.concat(parts, ignore_index=True)


def _ticks(block: PredictionArrays):
    keys = pd.DataFrame({"scene": block.scene, "frame": block.frame})
    return keys.groupby(["scene", "frame"]).indices.items()


# agents sampled together: 256 agents' samples take about 16 MB
_BATCH_AGENTS = 256


@dataclass(frozen=True)
class _Tick:
    """One prediction time's agents (rows `index` of the block), their state now (xy [N, 2]
    m, yaw [N] rad, velocity [N, 2] m/s, footprint sizes [N] m), realised futures (xy
    [N, T, 2], yaw [N, T]) and the pairs to score [P, 2]."""

    scene: str
    frame: int
    index: np.ndarray
    ids: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    velocity: np.ndarray
    length: np.ndarray
    width: np.ndarray
    future_xy: np.ndarray
    future_yaw: np.ndarray
    pairs: np.ndarray


def _tick(block, scene, frame, index, columns, radius_m) -> _Tick | None:
    """The agents and pairs of one prediction time, or None where it has no pair to score;
    each agent's realised future is looked up once, for all its pairs."""
    ids = np.asarray(block.track_id)[index]
    codes = columns.index.code_of(np.full(len(ids), scene, dtype=object), ids)
    rows = columns.index.rows(np.maximum(codes, 0), np.full(len(ids), frame))
    if (codes < 0).any() or (rows < 0).any():     # an agent the tracks do not hold at that frame
        return None
    xy = columns.xy[rows]
    a, b = np.triu_indices(len(ids), 1)
    near = np.linalg.norm(xy[a] - xy[b], axis=1) <= radius_m
    a, b = a[near], b[near]
    if len(a) == 0:
        return None
    future_xy, future_yaw, recorded = realised_after(columns, scene, ids, frame, block.means.shape[2])
    complete = recorded.all(1)
    keep = complete[a] & complete[b]
    if not keep.any():
        return None
    length, width = footprint_sizes(pd.DataFrame({"agent_type": columns.track_type[codes],
                                                  "length": columns.length[rows], "width": columns.width[rows]}))
    return _Tick(scene, frame, index, ids, xy, columns.yaw[rows], columns.vel[rows], length, width, future_xy,
                 future_yaw, np.stack([a[keep], b[keep]], 1))


def _batches(ticks: list[_Tick]) -> list[list[_Tick]]:
    """Consecutive ticks in groups of at most _BATCH_AGENTS agents (a larger tick alone)."""
    groups: list[list[_Tick]] = []
    size = 0
    for tick in ticks:
        if not groups or size + len(tick.ids) > _BATCH_AGENTS:
            groups.append([])
            size = 0
        groups[-1].append(tick)
        size += len(tick.ids)
    return groups


def _score_ticks(block, ticks: list[_Tick], margin_m, samples, rng) -> pd.DataFrame:
    """The scored pairs of several prediction times at once: their agents are sampled in
    one call, tick after tick, so the draws are those of scoring the ticks one by one,
    and the realised measures are computed over all their pairs together."""
    offsets = np.cumsum([0] + [len(t.ids) for t in ticks[:-1]])
    pairs = np.concatenate([t.pairs + o for t, o in zip(ticks, offsets)])
    cat = {f: np.concatenate([getattr(t, f) for t in ticks]) for f in
           ("index", "xy", "yaw", "velocity", "length", "width", "future_xy", "future_yaw")}
    yaw, length, width = cat["yaw"], cat["length"], cat["width"]
    agents = [AgentMixture(block.weights[i], block.means[i], block.scales[i], block.rho[i],
                           float(yaw[k]), float(length[k]), float(width[k])) for k, i in enumerate(cat["index"])]
    p, se, _ = conflict_probabilities(agents, cat["xy"], pairs, margin_m, samples, rng, least=False)
    a, b = pairs[:, 0], pairs[:, 1]
    fxy, fyaw = cat["future_xy"], cat["future_yaw"]
    dist = rectangles_distance(fxy[a], fyaw[a], length[a, None], width[a, None],
                               fxy[b], fyaw[b], length[b, None], width[b, None]).min(-1)
    tick_of_agent = np.repeat(np.arange(len(ticks)), [len(t.ids) for t in ticks])
    tick_of_pair = np.repeat(np.arange(len(ticks)), [len(t.pairs) for t in ticks])
    ids = np.concatenate([t.ids for t in ticks])
    return pd.DataFrame({
        "predictor": block.predictor, "scene": np.array([t.scene for t in ticks], dtype=object)[tick_of_pair],
        "frame": np.array([t.frame for t in ticks])[tick_of_pair], "track_a": ids[a], "track_b": ids[b],
        "type": [conflict_type(yaw[i], yaw[j]) for i, j in pairs], "probability": p, "probability_se": se,
        "realised_min_distance_m": dist, "realised": dist <= margin_m,
        "ttc_s": times_to_collision(cat["xy"], cat["velocity"], yaw, length, width, fxy.shape[1], pairs),
        "pet_s": post_encroachment_times(np.concatenate([cat["xy"][:, None], fxy], 1), pairs, tick_of_agent)},
        columns=list(PAIR_COLUMNS))


def times_to_collision(xy: np.ndarray, velocity: np.ndarray, yaw: np.ndarray, length: np.ndarray,
                       width: np.ndarray, steps: int, pairs: np.ndarray) -> np.ndarray:
    """[P] seconds until the footprints of each pair [P, 2] of agents touch if all kept their
    velocity now (xy, velocity [N, 2], yaw, sizes [N]); NaN for a pair that does not within
    `steps` frames or touches already."""
    t = np.arange(1, steps + 1) * FRAME_DT_S
    paths = xy[:, None, :] + velocity[:, None, :] * t[None, :, None]            # [N, T, 2]
    a, b = pairs[:, 0], pairs[:, 1]
    hit = rectangles_distance(paths[a], yaw[a, None], length[a, None], width[a, None],
                              paths[b], yaw[b, None], length[b, None], width[b, None]) == 0.0    # [P, T]
    touching = rectangles_distance(xy[a], yaw[a], length[a], width[a], xy[b], yaw[b], length[b], width[b]) == 0.0
    return np.where(hit.any(1) & ~touching, t[hit.argmax(1)], np.nan)


def post_encroachment_times(paths: np.ndarray, pairs: np.ndarray, group: np.ndarray | None = None) -> np.ndarray:
    """[P] post-encroachment time (s) of each pair [P, 2] of realised paths [N, T, 2] (one
    point per frame, headings along the path), as dipa.data.kinematics.encroachment_gaps
    defines it; NaN for a pair whose paths do not cross. With `group` [N] (e.g. each
    agent's prediction time), paths of two groups never meet."""
    n, steps = paths.shape[:2]
    along = np.gradient(paths, axis=1)
    gaps = encroachment_gaps(np.repeat(np.arange(n), steps), np.tile(np.arange(steps) * FRAME_DT_S, n),
                             paths.reshape(-1, 2), np.arctan2(along[..., 1], along[..., 0]).ravel(),
                             None if group is None else np.repeat(group, steps))
    low, high = np.minimum(pairs[:, 0], pairs[:, 1]), np.maximum(pairs[:, 0], pairs[:, 1])
    return gaps.reindex(pd.MultiIndex.from_arrays([low, high])).to_numpy(float)


def summarise_conflicts(pairs: pd.DataFrame, margin_m: float = DEFAULT_MARGIN_M,
                        clusters: Callable[[pd.DataFrame], np.ndarray] | None = None, seed: int = 0,
                        stratified: bool = False) -> dict:
    """Per predictor: n_pairs, n_realised, brier, auc, average_precision (AUPRC), ece (10
    bins), the reliability bins with their counts and the same scores by conflict type;
    null scores where a set cannot have them (AUC needs both outcomes). With `clusters`
    (the pairs -> each pair's bootstrap cluster, e.g. its simulated minute), `ci95` holds
    each score's 95 % cluster-bootstrap interval and `n_clusters` their number; with
    `stratified`, clusters named 'STRATUM/...' (a study's 'scenario/seedS/minute') are
    resampled within their stratum."""
    out = {}
    for name, g in pairs.groupby("predictor"):
        out[name] = _scores(g) | {"margin_m": margin_m, "reliability": reliability(g["probability"], g["realised"]),
                                  "by_type": {t: _scores(s) for t, s in g.groupby("type")}}
        if clusters is not None:
            keys = np.asarray(clusters(g)).astype(str)
            strata = np.array([k.split("/")[0] for k in keys]) if stratified else None
            out[name] |= {"ci95": _score_intervals(g, keys, seed, strata), "n_clusters": len(set(keys))}
    return out


_SCORES = {"brier": brier, "auc": roc_auc, "average_precision": average_precision, "ece": expected_calibration_error}


def _scores(g: pd.DataFrame) -> dict:
    p, y = g["probability"].to_numpy(float), g["realised"].to_numpy(bool)
    return {"n_pairs": len(g), "n_realised": int(y.sum())} | {k: _finite(fn(p, y)) for k, fn in _SCORES.items()}


def _finite(v: float) -> float | None:     # JSON has no NaN: a score that cannot be computed is null
    return float(v) if np.isfinite(v) else None


def _score_intervals(g: pd.DataFrame, keys: np.ndarray, seed: int, strata: np.ndarray | None = None
                     ) -> dict[str, list[float] | None] | None:
    """Each score's 95 % interval over resamples of whole clusters of pairs (keys [N];
    within strata [N] where given; None with fewer than two clusters); a resample without
    a realised conflict has no AUC or AUPRC and is left out of theirs.

    A resample is a weight per pair (how often its cluster was drawn), so the pairs are
    sorted by probability once and every resample's scores are weighted sums over them
    (_weighted_scores), the same values the scores of the resampled pairs give."""
    names, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    if len(names) < 2:
        return None
    order = np.argsort(g["probability"].to_numpy(float), kind="stable")
    p, y = g["probability"].to_numpy(float)[order], g["realised"].to_numpy(bool)[order]
    cluster = inverse[order]
    boot = ClusterBootstrap(len(names), seed, strata=None if strata is None else np.asarray(strata)[first])
    per_pass = max(1, (1 << 22) // len(p))
    reps = []
    for counts in boot.counts():
        for start in range(0, len(counts), per_pass):
            reps.append(_weighted_scores(p, y, counts[start:start + per_pass][:, cluster]))
    bounds = interval(np.concatenate(reps))
    return {k: [float(bounds[0, i]), float(bounds[1, i])] if np.isfinite(bounds[:, i]).all() else None
            for i, k in enumerate(_SCORES)}


def _weighted_scores(p: np.ndarray, y: np.ndarray, w: np.ndarray, bins: int = 10) -> np.ndarray:
    """[R, 4] Brier, AUC (ties count half), AUPRC (tied probabilities one threshold) and ECE
    (`bins` equal-width bins) of pairs p [N] (sorted ascending), y [N] weighted by w [R, N]:
    what those scores give for the pairs repeated by their weights (NaN where undefined)."""
    yf = y.astype(float)
    total = w.sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        brier_ = (w * (p - yf) ** 2).sum(1) / total
        ties = np.r_[0, np.flatnonzero(np.diff(p)) + 1]                     # each distinct probability's first pair
        pos = np.add.reduceat(w * yf, ties, axis=1)                            # [R, T] per threshold
        neg = np.add.reduceat(w * (1.0 - yf), ties, axis=1)
        n_pos, n_neg = pos.sum(1), neg.sum(1)
        below = np.cumsum(neg, 1) - neg
        auc = (pos * (below + 0.5 * neg)).sum(1) / (n_pos * n_neg)
        auc[(n_pos == 0) | (n_neg == 0)] = np.nan
        # thresholds from the highest probability down: precision at each, weighted by the recall it adds
        true_pos = np.cumsum(pos[:, ::-1], 1)
        taken = np.cumsum((pos + neg)[:, ::-1], 1)
        ap = (np.where(taken > 0, true_pos / np.where(taken > 0, taken, 1.0), 0.0) * pos[:, ::-1]).sum(1) / n_pos
        ap[n_pos == 0] = np.nan
        which = np.minimum((p * bins).astype(int), bins - 1)                  # non-decreasing: p is sorted
        starts = np.r_[0, np.flatnonzero(np.diff(which)) + 1]
        ece = np.abs(np.add.reduceat(w * p, starts, axis=1) - np.add.reduceat(w * yf, starts, axis=1)).sum(1) / total
    return np.stack([brier_, auc, ap, ece], 1)


def conflict_line(name: str, c: dict) -> str:
    """One printed line of a predictor's conflict scores."""
    def scores(d: dict) -> str:
        ci = d.get("ci95") or {}
        return ", ".join((f"{k} {d[k]:.3f}" + (f" [{ci[k][0]:.3f}, {ci[k][1]:.3f}]" if ci.get(k) else ""))
                         if d.get(k) is not None else f"{k} n/a" for k in ("brier", "auc", "average_precision", "ece"))

    line = f"{name} conflict risk: {c['n_pairs']} pairs, {c['n_realised']} realised conflicts; {scores(c)}"
    if "ssm" in c:
        line += f"; against SUMO's SSM device ({c['ssm']['n_realised']} conflicts): {scores(c['ssm'])}"
    return line
