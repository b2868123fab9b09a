"""Conflict risk between two road users from their predicted mixtures, and the same test
on realised paths (docs/conflicts-whatif.md: two oriented footprints come within a margin at one step).

Predicted probability, seeded Monte Carlo: each sample draws one mode per agent by its
weight W_o, then one standard normal pair z per agent that holds along the whole horizon
(position_t = mean_t + L_t z, L_t the Cholesky factor of step t's covariance), so a sampled
path is as smooth as its mode's mean; the two agents are drawn independently. A sample
conflicts if, at some step, the footprints (heading along the mode's mean path) are within
the margin. The estimate's binomial standard error is returned with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dipa.geometry import rectangles_distance, rectangles_within

DEFAULT_MARGIN_M = 0.5
DEFAULT_SAMPLES = 256
_STILL_M = 0.05       # shorter mean steps keep the previous heading
NEAR_M = 2.0          # footprint distances are exact up to this far beyond the enclosing discs


@dataclass(frozen=True)
class AgentMixture:
    """One agent's predicted mixture in world coordinates: weights [K], means [K, T, 2] (m),
    scales [K, T, 2] (m), rho [K, T]; its heading now (rad) and its size (m)."""

    weights: np.ndarray
    means: np.ndarray
    scales: np.ndarray
    rho: np.ndarray
    yaw0: float
    length_m: float
    width_m: float


def mode_headings(m: AgentMixture, start_xy: np.ndarray) -> np.ndarray:
    """[K, T] headings along each mode's mean path from the agent's position now [2]."""
    return _headings(m.means[None], np.asarray(start_xy, float)[None], np.array([m.yaw0]))[0]


def _headings(means: np.ndarray, start_xy: np.ndarray, yaw0: np.ndarray) -> np.ndarray:
    """[N, K, T] headings along the mode means [N, K, T, 2] of N agents from their
    positions now [N, 2], each holding its heading now [N] until its first moving step."""
    n, k = means.shape[:2]
    paths = np.concatenate([np.broadcast_to(start_xy[:, None, None, :], (n, k, 1, 2)), means], 2)
    steps = np.diff(paths, axis=2)
    yaw = np.arctan2(steps[..., 1], steps[..., 0])
    moving = np.hypot(steps[..., 0], steps[..., 1]) >= _STILL_M
    # each step takes the heading of the latest moving step up to it, else the heading now
    latest = np.maximum.accumulate(np.where(moving, np.arange(yaw.shape[2]), -1), axis=2)
    held = np.take_along_axis(yaw, np.maximum(latest, 0), axis=2)
    return np.where(latest >= 0, held, yaw0[:, None, None])


def _padded(agents: list[AgentMixture]) -> tuple[np.ndarray, ...]:
    """The agents' mixtures stacked with as many modes as the largest: weights [N, K] (the
    added modes weigh 0, so no sample takes them), means and scales [N, K, T, 2], rho
    [N, K, T]."""
    k = max(len(m.weights) for m in agents)

    def pad(x: np.ndarray, fill: np.ndarray) -> np.ndarray:
        return x if len(x) == k else np.concatenate([x, np.repeat(fill, k - len(x), 0)])

    return (np.stack([pad(np.clip(np.asarray(m.weights, float), 0.0, None), np.zeros(1)) for m in agents]),
            *(np.stack([pad(getattr(m, f), getattr(m, f)[:1]) for m in agents]) for f in ("means", "scales", "rho")))


def sample_footprints(agents: list[AgentMixture], now_xy: np.ndarray, n: int, rng: np.random.Generator
                      ) -> _Footprints:
    """n sampled paths of each agent (positions now [N, 2], m), with their mode's mean
    headings, as footprints. The draws go agent by agent (n uniforms for the modes, then n
    standard normal pairs), so sampling N agents at once draws what N one-agent calls on the
    same generator draw; the rest is computed for all agents together."""
    weights, means, scales, rho = _padded(agents)
    p = weights / weights.sum(1, keepdims=True)
    cdf = p.cumsum(1)
    cdf /= cdf[:, -1:]
    u, z = np.empty((len(agents), n)), np.empty((len(agents), n, 2))
    for i in range(len(agents)):
        u[i], z[i] = rng.random(n), rng.standard_normal((n, 2))
    # how Generator.choice(K, n, p=p) turns its uniforms into modes
    mode = (cdf[:, None, :] <= u[:, :, None]).sum(-1)                      # [N, n]
    agent = np.arange(len(agents))[:, None]
    sx, sy = scales[agent, mode, :, 0], scales[agent, mode, :, 1]          # [N, n, T]
    r = np.clip(rho[agent, mode], -0.999, 0.999)
    # Cholesky of [[sx^2, rho sx sy], [rho sx sy, sy^2]]
    dx = sx * z[..., :1]
    dy = sy * (r * z[..., :1] + np.sqrt(1.0 - r**2) * z[..., 1:])
    yaw0 = np.array([m.yaw0 for m in agents], float)
    headings = _headings(means, np.asarray(now_xy, float), yaw0)[agent, mode]
    return _Footprints(means[agent, mode] + np.stack([dx, dy], -1), headings,
                       np.array([m.length_m for m in agents], float), np.array([m.width_m for m in agents], float))


def conflict_probability(a: AgentMixture, a_xy: np.ndarray, b: AgentMixture, b_xy: np.ndarray,
                         margin_m: float = DEFAULT_MARGIN_M, samples: int = DEFAULT_SAMPLES,
                         rng: np.random.Generator | None = None) -> tuple[float, float]:
    """P(the footprints of a and b come within margin_m at some future step) and its
    standard error; a_xy, b_xy [2] are their positions now (m)."""
    p, se, _ = conflict_probabilities([a, b], np.stack([a_xy, b_xy]), np.array([[0, 1]]), margin_m, samples, rng)
    return float(p[0]), float(se[0])


def conflict_probabilities(agents: list[AgentMixture], now_xy: np.ndarray, pairs: np.ndarray,
                           margin_m: float = DEFAULT_MARGIN_M, samples: int = DEFAULT_SAMPLES,
                           rng: np.random.Generator | None = None, chunk: int = 32, least: bool = True
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Conflict probability, its standard error and the expected least footprint distance
    (m), each [P], for each pair [P, 2] of `agents` (their positions now [N, 2]). Each
    agent's paths are sampled once and shared by its pairs, so every estimate is unbiased
    (estimates of pairs sharing an agent are correlated).

    Footprint distances are exact where the two centres are within NEAR_M of touching
    discs; farther apart the distance between the footprints' enclosing discs stands in
    (a lower bound, far beyond any margin), which saves most of the exact tests. With
    least=False the expected least distance is not wanted (NaN), and only whether each
    sample comes within the margin is: exactly, but tested on the footprints only where
    neither the enclosing discs (too far) nor the discs inside them (near enough) decide
    it, and a pair whose samples' bounding boxes stay farther apart than the margin and
    both enclosing discs at every step is not sampled at all (its probability is 0)."""
    rng = rng if rng is not None else np.random.default_rng(0)
    if not agents:
        return np.empty(0), np.empty(0), np.empty(0)
    footprints = sample_footprints(agents, now_xy, samples, rng)
    if least:
        p, expected_least = _probabilities_and_least_distances(footprints, pairs, margin_m, chunk)
    else:
        p, expected_least = _probabilities_within(footprints, pairs, margin_m, chunk), np.full(len(pairs), np.nan)
    return p, np.sqrt(np.maximum(p * (1.0 - p), 1e-12) / samples), expected_least


def _probabilities_and_least_distances(footprints: _Footprints, pairs: np.ndarray, margin_m: float, chunk: int
                                       ) -> tuple[np.ndarray, np.ndarray]:
    """[P] the share of samples in which each pair [P, 2] comes within margin_m at some
    step, and [P] the mean over samples of their least footprint distance (m)."""
    p, expected_least = np.zeros(len(pairs)), np.zeros(len(pairs))
    for start in range(0, len(pairs), chunk):
        rows = np.arange(start, min(start + chunk, len(pairs)))
        a, b = pairs[rows, 0], pairs[rows, 1]
        gap = footprints.paths[a] - footprints.paths[b]
        # as np.linalg.norm(gap, axis=-1) computes it, in a fraction of its time
        outer = (np.sqrt(gap[..., 0] ** 2 + gap[..., 1] ** 2)
                 - (footprints.radius[a] + footprints.radius[b])[:, None, None])          # [chunk, n, T]
        d = np.maximum(outer, 0.0)
        near = outer <= margin_m + NEAR_M
        d[near] = footprints.distances(a, b, near)
        d = d.min(-1)                                                  # [chunk, n]
        p[rows] = (d <= margin_m).mean(-1)
        expected_least[rows] = d.mean(-1)
    return p, expected_least


@dataclass(frozen=True)
class _Footprints:
    """Sampled footprints: centres paths [N, n, T, 2] (m) and headings yaws [N, n, T] (rad)
    of N agents' n samples, their sizes [N] (m)."""

    paths: np.ndarray
    yaws: np.ndarray
    length: np.ndarray
    width: np.ndarray

    @property
    def radius(self) -> np.ndarray:
        """[N] the radius of the disc about each footprint (m)."""
        return 0.5 * np.hypot(self.length, self.width)

    @property
    def inner(self) -> np.ndarray:
        """[N] the radius of the disc inside each footprint (m)."""
        return 0.5 * np.minimum(self.length, self.width)

    def distances(self, a: np.ndarray, b: np.ndarray, where: np.ndarray) -> np.ndarray:
        """Exact footprint distances (m) of agents a[k] and b[k] [chunk] at the entries
        (k, sample, step) of `where` [chunk, n, T], in its order."""
        k, i, t = np.nonzero(where)
        ka, kb = a[k], b[k]
        return rectangles_distance(self.paths[ka, i, t], self.yaws[ka, i, t], self.length[ka], self.width[ka],
                                   self.paths[kb, i, t], self.yaws[kb, i, t], self.length[kb], self.width[kb])

    def within(self, ka: np.ndarray, kb: np.ndarray, i: np.ndarray, t: np.ndarray, margin_m: float) -> np.ndarray:
        """[M] whether the footprints of agents ka and kb [M] in sample i [M] at step t [M]
        are within margin_m: rectangles_distance <= margin_m, for less work."""
        return rectangles_within(self.paths[ka, i, t], self.yaws[ka, i, t], self.length[ka], self.width[ka],
                                 self.paths[kb, i, t], self.yaws[kb, i, t], self.length[kb], self.width[kb], margin_m)


def _probabilities_within(footprints: _Footprints, pairs: np.ndarray, margin_m: float, chunk: int) -> np.ndarray:
    """[P] the share of samples in which each pair [P, 2] comes within margin_m at some
    step: exactly, but the footprints are tested only where neither the enclosing discs
    (too far) nor the discs inside them (near enough) decide it, for samples not already
    within the margin at another step, and only for pairs _may_come_within keeps."""
    p = np.zeros(len(pairs))
    todo = np.flatnonzero(_may_come_within(footprints, pairs, margin_m))
    for start in range(0, len(todo), chunk):
        rows = todo[start:start + chunk]
        a, b = pairs[rows, 0], pairs[rows, 1]
        gap = footprints.paths[a] - footprints.paths[b]
        # compared squared, which spares the square roots
        centres2 = gap[..., 0] ** 2 + gap[..., 1] ** 2                                     # [chunk, n, T]
        # a footprint holds the disc of its half-width: within the margin those surely are
        hit = centres2 <= ((footprints.inner[a] + footprints.inner[b] + margin_m) ** 2)[:, None, None]
        unsure = centres2 <= ((footprints.radius[a] + footprints.radius[b] + margin_m) ** 2)[:, None, None]
        # a sample surely within the margin at one step needs no exact test at any
        unsure &= ~hit.any(-1, keepdims=True)
        k, i, t = np.nonzero(unsure)
        hit[k, i, t] = footprints.within(a[k], b[k], i, t, margin_m)
        p[rows] = hit.any(-1).mean(-1)
    return p


def _may_come_within(footprints: _Footprints, pairs: np.ndarray, margin_m: float) -> np.ndarray:
    """[P] whether a pair's sampled footprints could come within margin_m at some step: the
    gap between the boxes that hold each agent's sampled centres at a step, less both
    enclosing discs' radii, is a lower bound on every sample's distance."""
    low, high = footprints.paths.min(1), footprints.paths.max(1)      # [N, T, 2]
    a, b = pairs[:, 0], pairs[:, 1]
    gap = np.maximum(np.maximum(low[b] - high[a], low[a] - high[b]), 0.0)
    return (np.hypot(gap[..., 0], gap[..., 1]).min(-1) - footprints.radius[a] - footprints.radius[b]) <= margin_m


def realised_min_distance(path_a: np.ndarray, yaw_a: np.ndarray, size_a: tuple[float, float],
                          path_b: np.ndarray, yaw_b: np.ndarray, size_b: tuple[float, float]) -> float:
    """Least footprint distance (m) over the steps of two realised paths [T, 2], yaw [T]."""
    return float(rectangles_distance(path_a, yaw_a, *size_a, path_b, yaw_b, *size_b).min())


def conflict_type(yaw_a: float, yaw_b: float) -> str:
    """following (headings within 30 degrees), crossing (more than 60 degrees apart and not
    opposite), else merging; opposite headings (more than 150 degrees) are oncoming."""
    d = abs((yaw_a - yaw_b + np.pi) % (2 * np.pi) - np.pi)
    if d < np.radians(30):
        return "following"
    if d > np.radians(150):
        return "oncoming"
    return "crossing" if d > np.radians(60) else "merging"


def brier(p: np.ndarray, y: np.ndarray) -> float:
    """Mean squared difference of predicted probabilities [N] and outcomes [N] (0/1)."""
    return float(np.mean((np.asarray(p, float) - np.asarray(y, float)) ** 2)) if len(p) else float("nan")


def roc_auc(p: np.ndarray, y: np.ndarray) -> float:
    """Area under the ROC curve (ties count half); NaN unless both outcomes occur."""
    p, y = np.asarray(p, float), np.asarray(y, bool)
    pos, neg = p[y], p[~y]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    # tied probabilities share their average rank (scipy's rankdata, without importing
    # scipy.stats, which takes half a second: a short online run's whole summary)
    _, which, counts = np.unique(np.r_[pos, neg], return_inverse=True, return_counts=True)
    ranks = (np.cumsum(counts) - (counts - 1) / 2.0)[which]
    return float((ranks[:len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def average_precision(p: np.ndarray, y: np.ndarray) -> float:
    """Area under the precision-recall curve as the mean precision at each distinct
    threshold, weighted by the recall it adds (AUPRC; tied probabilities form one
    threshold); NaN without a realised conflict. A chance predictor scores the share of
    positives, not 0.5: the figure to read where positives are rare."""
    p, y = np.asarray(p, float), np.asarray(y, bool)
    if not y.any():
        return float("nan")
    order = np.argsort(-p, kind="stable")
    p, y = p[order], y[order]
    last = np.r_[np.flatnonzero(np.diff(p)), len(p) - 1]          # the last row of each threshold
    true_pos = np.cumsum(y)[last]
    precision = true_pos / (last + 1)
    recall_gain = np.diff(np.r_[0, true_pos]) / y.sum()
    return float((precision * recall_gain).sum())


def expected_calibration_error(p: np.ndarray, y: np.ndarray, bins: int = 10) -> float:
    """Expected calibration error over `bins` equal-width bins of predicted probability."""
    p, y = np.asarray(p, float), np.asarray(y, float)
    if len(p) == 0:
        return float("nan")
    which = np.minimum((p * bins).astype(int), bins - 1)
    return float(sum(abs(p[which == b].mean() - y[which == b].mean()) * (which == b).mean()
                     for b in range(bins) if (which == b).any()))


def reliability(p: np.ndarray, y: np.ndarray, bins: int = 10) -> list[dict]:
    """Per equal-width bin: mean predicted probability, realised frequency and count."""
    p, y = np.asarray(p, float), np.asarray(y, float)
    which = np.minimum((p * bins).astype(int), bins - 1)
    return [{"bin": b, "predicted": float(p[which == b].mean()), "realised": float(y[which == b].mean()),
             "n": int((which == b).sum())} for b in range(bins) if (which == b).any()]
