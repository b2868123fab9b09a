"""Cluster bootstrap intervals for metrics that are ratios of sums (a mean over instances,
or over the instances observed at a step).

Predictions made close in time share their traffic, so instances are not independent: the
bootstrap resamples whole clusters (time blocks of a recording offline, simulated minutes
of a seed online) with replacement, and recomputes each ratio from the resampled clusters'
sums. The interval is the 2.5th to 97.5th percentile of the replicates.

Every predictor of one run is resampled with the same draws, so the replicates of a
difference between two predictors on the same instances are the differences of their
replicates: a paired interval.
"""

from __future__ import annotations

import numpy as np

BOOTSTRAP_REPLICATES = 2000
# Offline clusters: a recording cut into blocks of this many seconds. Instances a few
# seconds apart share vehicles and their manoeuvres; half a minute holds most of one
# vehicle's passage through a junction.
OFFLINE_CLUSTER_S = 30.0
# Online clusters: whole simulated minutes of one seed.
ONLINE_CLUSTER_S = 60.0
CLUSTER_RULE = {"offline": f"time blocks of {OFFLINE_CLUSTER_S:g} s of each recording",
                "online": f"{ONLINE_CLUSTER_S:g} s of simulated time of each seed"}
# counts matrices of at most this many cells at a time: flat memory for any number of clusters
_CELLS_PER_PASS = 1 << 22


class ClusterBootstrap:
    """Resampling of `n_clusters` clusters, `replicates` times, from `seed`: the same draws
    for every call, so that ratios of different predictors are paired. With `strata` [C]
    (e.g. each cluster's scenario), clusters are resampled within their stratum, so that a
    pooled figure keeps each stratum's share."""

    def __init__(self, n_clusters: int, seed: int = 0, replicates: int = BOOTSTRAP_REPLICATES,
                 strata: np.ndarray | None = None):
        self.n_clusters = n_clusters
        self.seed = seed
        self.replicates = replicates
        self._groups = [np.arange(n_clusters)] if strata is None else [
            np.flatnonzero(np.asarray(strata) == s) for s in dict.fromkeys(np.asarray(strata).tolist())]

    def counts(self):
        """Chunks [r, C] of how often each cluster is drawn in each replicate."""
        rng = np.random.default_rng(self.seed)
        per_pass = max(1, _CELLS_PER_PASS // max(self.n_clusters, 1))
        for start in range(0, self.replicates, per_pass):
            r = min(per_pass, self.replicates - start)
            counts = np.zeros((r, self.n_clusters))
            for group in self._groups:
                counts[:, group] = rng.multinomial(len(group), np.full(len(group), 1.0 / len(group)), size=r)
            yield counts

    def ratio(self, numerator: np.ndarray, denominator: np.ndarray) -> np.ndarray:
        """Replicates [R, ...] of sum(numerator) / sum(denominator) over resampled clusters;
        numerator and denominator [C, ...] per cluster (NaN where a replicate's denominator
        is 0)."""
        num = np.asarray(numerator, np.float64).reshape(self.n_clusters, -1)
        den = np.broadcast_to(np.asarray(denominator, np.float64).reshape(self.n_clusters, -1), num.shape)
        out = []
        for counts in self.counts():
            top, bottom = counts @ num, counts @ den
            with np.errstate(invalid="ignore", divide="ignore"):
                out.append(np.where(bottom > 0, top / np.where(bottom > 0, bottom, 1.0), np.nan))
        shape = np.shape(numerator)[1:]
        return np.concatenate(out).reshape((self.replicates, *shape))


def interval(replicates: np.ndarray, level: float = 0.95) -> np.ndarray:
    """[2, ...]: the (1 - level) / 2 and (1 + level) / 2 percentiles of replicates [R, ...]
    (NaN replicates left out; NaN where all are)."""
    reps = np.asarray(replicates, np.float64)
    lo, hi = 50.0 * (1.0 - level), 50.0 * (1.0 + level)
    with np.errstate(invalid="ignore"):
        flat = reps.reshape(len(reps), -1)
        out = np.full((2, flat.shape[1]), np.nan)
        ok = np.isfinite(flat).any(0)
        if ok.any():
            out[:, ok] = np.nanpercentile(flat[:, ok], [lo, hi], axis=0)
    return out.reshape((2, *reps.shape[1:]))
