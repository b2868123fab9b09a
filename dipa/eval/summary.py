"""Summaries of target predictions: the metrics of docs/formats.md per whole second of horizon, as a
typed result with the JSON form that `evaluate` and `simulate` write.

The summary is accumulated chunk by chunk (in float64), so memory stays flat however many
instances are scored: offline evaluation adds everything at once, the online scorer adds
each batch of resolved predictions as it goes.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import pandas as pd
import torch

from dipa.eval import metrics
from dipa.eval.evaluation import StackedRows, TargetPredictions, horizon_steps
from dipa.eval.intervals import ClusterBootstrap, interval

# Python field -> the name in the JSON outputs and tables (the field's usual spelling)
JSON_NAMES = {"n_instances": "n_instances", "k": "K", "min_ade": "minADE", "min_fde": "minFDE",
              "miss_rate": "MR", "miss_rate_interpret": "MR_interpret", "brier_min_fde": "brier_minFDE",
              "pred_rms": "predRMS", "nll": "NLL", "nll_raw": "NLL_raw", "offroad_rate": "offroad_rate",
              "offroad_rate_realised": "offroad_rate_realised", "ci95": "ci95", "n_clusters": "n_clusters"}
UNITS = {
    "minADE": "m", "minFDE": "m", "MR": "fraction of instances with minFDE > 2 m",
    "MR_interpret": "fraction of instances missed under the INTERPRET rule",
    "brier_minFDE": "m", "predRMS": "m", "NLL": "ln m^-2 (density capped at sigma = 0.1 m)",
    "NLL_raw": "ln m^-2",
    "offroad_rate": "share of mode weight whose mean path leaves the drivable area (lanes + 0.5 m) within the horizon",
    "offroad_rate_realised": "share of the same instances whose realised future leaves it",
}
# Instances added to a summary at a time (and the online scorer's buffer): a chunk's
# predictions [N, K, T, 2] and per-step values [N, T] are held at once, where the whole of
# an hour of a busy junction took GBs.
SUMMARY_CHUNK = 4096
# Values per [n, K, T] intermediate in one pass of the metric arithmetic: at 1 MB of
# float64 each they stay in the caches, where a whole chunk's (6 MB for 6 modes of 30
# steps) go out to memory and back at every elementwise step; passes much smaller than
# this pay per-operation overhead instead.
METRIC_PASS_VALUES = 2**17


@dataclass(frozen=True)
class MetricsSummary:
    """Metrics of N target predictions with K modes.

    min_ade, min_fde, brier_min_fde (m), miss_rate and miss_rate_interpret (fractions) are
    means over the fully observed instances, None when there are none. pred_rms (m), nll
    and nll_raw (ln m^-2) map each whole second of horizon (1.0, 2.0, ...) to the value at
    that step, over the instances observed there. offroad_rate and offroad_rate_realised
    (fractions) are over the instances whose recording has a map, None without one.
    ci95 holds the 95 % cluster-bootstrap interval [lo, hi] of each HEADLINE metric (per
    whole second '1.0', ... for predRMS and NLL) over n_clusters clusters; None with fewer
    than two.
    """

    n_instances: int
    k: int
    min_ade: float | None
    min_fde: float | None
    miss_rate: float | None
    miss_rate_interpret: float | None
    brier_min_fde: float | None
    pred_rms: dict[float, float]
    nll: dict[float, float]
    nll_raw: dict[float, float]
    offroad_rate: float | None = None
    offroad_rate_realised: float | None = None
    ci95: dict | None = None
    n_clusters: int = 0

    def to_json(self) -> dict:
        """The evaluate JSON: metric names as the field writes them, horizons as '3.0'."""
        out: dict = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[JSON_NAMES[f.name]] = ({f"{s:.1f}": v for s, v in value.items()}
                                       if isinstance(value, dict) and f.name != "ci95" else value)
        return out | {"units": UNITS}

    @classmethod
    def from_json(cls, data: dict) -> MetricsSummary:
        """Read back to_json's form (other keys, such as the online breakdowns, are ignored)."""
        values = {}
        for f in fields(cls):
            value = data.get(JSON_NAMES[f.name])
            values[f.name] = ({float(s): v for s, v in value.items()}
                              if isinstance(value, dict) and f.name != "ci95" else value)
        return cls(**(values | {"n_clusters": values["n_clusters"] or 0}))


@dataclass
class InstanceMetrics(StackedRows):
    """Each instance's metric values (float64): full [N] bool (every future step observed);
    min_ade, min_fde, brier_min_fde [N] (m) and missed, missed_interpret [N] (0 or 1), NaN
    where not full; sq_error [N, T] (m^2, most probable mode), nll and nll_raw [N, T]
    (ln m^-2, capped and raw), mask [N, T] (the steps that count)."""

    full: torch.Tensor
    min_ade: torch.Tensor
    min_fde: torch.Tensor
    brier_min_fde: torch.Tensor
    missed: torch.Tensor
    missed_interpret: torch.Tensor
    sq_error: torch.Tensor
    nll: torch.Tensor
    nll_raw: torch.Tensor
    mask: torch.Tensor

    def mean_nll(self) -> torch.Tensor:
        """[N] capped NLL averaged over each instance's observed steps (NaN where none)."""
        m = self.mask.double()
        return (self.nll * m).sum(1) / m.sum(1)


def instance_metrics(tp: TargetPredictions) -> InstanceMetrics:
    """Every metric of every instance of `tp`, in passes of about METRIC_PASS_VALUES values
    per mode and step (each instance's values do not depend on the others)."""
    parts = []
    n, k, steps = tp.mu.shape[:3]
    per_pass = max(METRIC_PASS_VALUES // (k * steps), 1)
    for start in range(0, int(n), per_pass):
        c = tp.subset(slice(start, start + per_pass))
        mu, gt, w = c.mu.double(), c.gt.double(), c.weights.double()
        full = c.mask.bool().all(1)

        def where_full(values: torch.Tensor, full: torch.Tensor = full) -> torch.Tensor:
            return torch.where(full, values.double(), torch.nan)

        fde = metrics.min_fde(mu, gt)
        raw = metrics.nll_per_instance(mu, c.sigma.double(), c.rho.double(), w, gt, thresholded=False)
        parts.append(InstanceMetrics(
            full, where_full(metrics.min_ade(mu, gt)), where_full(fde), where_full(metrics.brier_min_fde(mu, w, gt)),
            where_full(~(fde <= 2.0)),
            where_full(metrics.missed_interpret(mu, gt, c.end_yaw.double(), c.end_speed.double())),
            metrics.best_mode_sq_error(mu, w, gt), raw.clamp_min(metrics.NLL_MIN), raw, c.mask.bool()))
    return InstanceMetrics.concat(parts)


# per cluster: sums over the fully observed instances, over those with a map (off-road),
# and per step over the instances observed there
_FULL_SUMS = ("min_ade", "min_fde", "miss_rate", "miss_rate_interpret", "brier_min_fde")
SCALAR_SUMS = ("n", "n_full", *_FULL_SUMS, "offroad_n", "offroad_mass", "offroad_realised")
STEP_SUMS = ("known", "sq", "nll", "nll_raw")
# the ratios a summary reports, as (JSON name, numerator, denominator); per step for the STEP_SUMS
_SCALAR_RATIOS = (*((JSON_NAMES[k], k, "n_full") for k in _FULL_SUMS), ("offroad_rate", "offroad_mass", "offroad_n"),
                  ("offroad_rate_realised", "offroad_realised", "offroad_n"))
_STEP_RATIOS = (("predRMS", "sq"), ("NLL", "nll"), ("NLL_raw", "nll_raw"))


@dataclass
class ClusterSums:
    """Each cluster's sums of every metric: keys [C] (cluster names), scalars
    {name: [C]} for SCALAR_SUMS, steps {name: [C, T]} for STEP_SUMS (float64). The
    metrics are ratios of these sums, so clusters add up and resample (dipa.eval.intervals)."""

    keys: list[str]
    scalars: dict[str, np.ndarray]
    steps: dict[str, np.ndarray]

    @classmethod
    def empty(cls, steps: int) -> ClusterSums:
        return cls([], {k: np.zeros(0) for k in SCALAR_SUMS}, {k: np.zeros((0, steps)) for k in STEP_SUMS})

    @classmethod
    def concat(cls, parts: list[ClusterSums]) -> ClusterSums:
        """The clusters of every part (their names must differ: a study prefixes them)."""
        keys = [k for p in parts for k in p.keys]
        if len(set(keys)) != len(keys):
            raise ValueError("ClusterSums.concat: two parts share a cluster name")
        return cls(keys, {k: np.concatenate([p.scalars[k] for p in parts]) for k in SCALAR_SUMS},
                   {k: np.vstack([p.steps[k] for p in parts]) for k in STEP_SUMS})

    def _grow(self, keys: list[str]) -> np.ndarray:
        """Row index of each key, appending rows for new ones."""
        index = {k: i for i, k in enumerate(self.keys)}
        new = [k for k in dict.fromkeys(keys) if k not in index]
        if new:
            self.keys += new
            index.update({k: len(index) + i for i, k in enumerate(new)})
            self.scalars = {k: np.r_[v, np.zeros(len(new))] for k, v in self.scalars.items()}
            self.steps = {k: np.vstack([v, np.zeros((len(new), v.shape[1]))]) for k, v in self.steps.items()}
        return np.array([index[k] for k in keys], dtype=np.int64)

    def add(self, clusters: np.ndarray, scalars: dict[str, np.ndarray], steps: dict[str, np.ndarray]) -> None:
        """Add per-instance values: clusters [N] (names), scalars {name: [N]} and steps
        {name: [N, T]}, any subset of the names."""
        names, inverse = np.unique(np.asarray(clusters).astype(str), return_inverse=True)
        rows = self._grow(list(names))
        # per-cluster sums by one sort and reduceat: np.add.at over [N, T] values costs the
        # online scorer several times more
        order = np.argsort(inverse, kind="stable")
        starts = np.searchsorted(inverse[order], np.arange(len(names)))
        for key, values in scalars.items():
            self.scalars[key][rows] += np.add.reduceat(np.asarray(values, np.float64)[order], starts)
        for key, values in steps.items():
            self.steps[key][rows] += np.add.reduceat(np.asarray(values, np.float64)[order], starts, axis=0)

    def total(self) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        return ({k: float(v.sum()) for k, v in self.scalars.items()}, {k: v.sum(0) for k, v in self.steps.items()})

    def ratios(self, bootstrap: ClusterBootstrap | None = None) -> dict[str, np.ndarray]:
        """Every reported ratio by JSON name: the point value (bootstrap None) as a float
        array [] or [T], else its replicates [R] or [R, T]."""
        num = np.column_stack([self.scalars[n] for _, n, _ in _SCALAR_RATIOS]
                              + [self.steps[s] for _, s in _STEP_RATIOS])
        den = np.column_stack([self.scalars[d] for _, _, d in _SCALAR_RATIOS]
                              + [self.steps["known"]] * len(_STEP_RATIOS))
        if bootstrap is None:
            with np.errstate(invalid="ignore", divide="ignore"):
                values = np.where(den.sum(0) > 0, num.sum(0) / np.where(den.sum(0) > 0, den.sum(0), 1), np.nan)[None]
        else:
            values = bootstrap.ratio(num, den)
        steps = self.steps["known"].shape[1]
        out = {name: values[:, i] for i, (name, _, _) in enumerate(_SCALAR_RATIOS)}
        for j, (name, _) in enumerate(_STEP_RATIOS):
            start = len(_SCALAR_RATIOS) + j * steps
            out[name] = values[:, start:start + steps]
        out["predRMS"] = np.sqrt(out["predRMS"])
        return out if bootstrap is not None else {k: v[0] for k, v in out.items()}

    def to_frame(self) -> pd.DataFrame:
        """One row per cluster: `cluster`, the SCALAR_SUMS, and `NAME@STEP` per step sum
        (the cluster-sums parquet of evaluate and simulate, docs/formats.md)."""
        columns = {"cluster": self.keys, **self.scalars}
        for key, values in self.steps.items():
            columns |= {f"{key}@{t}": values[:, t] for t in range(values.shape[1])}
        return pd.DataFrame(columns)

    @classmethod
    def from_frame(cls, frame: pd.DataFrame) -> ClusterSums:
        steps = sum(1 for c in frame.columns if str(c).startswith("known@"))
        return cls([str(k) for k in frame["cluster"]], {k: frame[k].to_numpy(np.float64) for k in SCALAR_SUMS},
                   {k: frame[[f"{k}@{t}" for t in range(steps)]].to_numpy(np.float64) for k in STEP_SUMS})


class MetricsAccumulator:
    """Sums of every metric per cluster over the instances added so far; `result()` turns
    them into a MetricsSummary with cluster-bootstrap intervals. Adding in any number of
    parts gives the same summary, up to rounding."""

    def __init__(self) -> None:
        self.k = 0
        self.sums: ClusterSums | None = None

    @property
    def n_instances(self) -> int:
        return 0 if self.sums is None else int(self.sums.scalars["n"].sum())

    def add(self, tp: TargetPredictions, clusters: np.ndarray | None = None) -> None:
        """Add target predictions; clusters [N] names each instance's cluster (None: one
        cluster for all, which gives no interval)."""
        for start in range(0, int(tp.mu.shape[0]), SUMMARY_CHUNK):
            part = tp.subset(slice(start, start + SUMMARY_CHUNK))
            self.add_values(instance_metrics(part), int(tp.mu.shape[1]),
                            None if clusters is None else clusters[start:start + SUMMARY_CHUNK])

    def add_values(self, values: InstanceMetrics, k: int, clusters: np.ndarray | None = None) -> None:
        """Add instances already scored by instance_metrics (K modes each), in clusters [N]."""
        self.k = k
        n, steps = values.mask.shape
        if self.sums is None:
            self.sums = ClusterSums.empty(steps)
        full = values.full.numpy()
        m = values.mask.double().numpy()

        def on_full(v: torch.Tensor) -> np.ndarray:
            return np.where(full, v.numpy(), 0.0)

        self.sums.add(np.full(n, "all") if clusters is None else clusters,
                      {"n": np.ones(n), "n_full": full.astype(np.float64),
                       **{key: on_full(getattr(values, attr)) for key, attr in (
                           ("min_ade", "min_ade"), ("min_fde", "min_fde"), ("miss_rate", "missed"),
                           ("miss_rate_interpret", "missed_interpret"), ("brier_min_fde", "brier_min_fde"))}},
                      {"known": m, "sq": values.sq_error.numpy() * m, "nll": values.nll.numpy() * m,
                       "nll_raw": values.nll_raw.numpy() * m})

    def add_offroad(self, mass: np.ndarray, realised: np.ndarray, clusters: np.ndarray | None = None) -> None:
        """Add instances' off-road mode mass [N] and whether their realised future left the
        road [N] (dipa.eval.evaluation.offroad_scores), in clusters [N]; NaN mass: no map."""
        mapped = np.isfinite(np.asarray(mass, np.float64))
        if self.sums is None or not mapped.any():
            return
        keys = np.full(len(mass), "all") if clusters is None else np.asarray(clusters)
        self.sums.add(keys[mapped], {"offroad_n": np.ones(int(mapped.sum())),
                                     "offroad_mass": np.asarray(mass, np.float64)[mapped],
                                     "offroad_realised": np.asarray(realised, np.float64)[mapped]}, {})

    def result(self, seed: int = 0) -> MetricsSummary:
        """The summary, its intervals from a cluster bootstrap seeded with `seed`."""
        if self.sums is None:
            return MetricsSummary(0, self.k, None, None, None, None, None, {}, {}, {})
        return summary_of(self.sums, self.k, seed)


def summary_of(sums: ClusterSums, k: int, seed: int = 0, strata: np.ndarray | None = None) -> MetricsSummary:
    """The MetricsSummary of cluster sums, with 95 % cluster-bootstrap intervals where there
    are two clusters or more (resampled within `strata` [C] where given)."""
    point = sums.ratios()
    steps = horizon_steps(sums.steps["known"].shape[1])
    totals, _ = sums.total()

    def value(name: str) -> float | None:
        v = float(point[name])
        return None if not np.isfinite(v) else v

    def at_seconds(name: str) -> dict[float, float]:
        return {float(s): float(point[name][i]) for s, i in steps.items()}

    ci95 = None
    if len(sums.keys) >= 2:
        bounds = {name: interval(reps) for name, reps in sums.ratios(ClusterBootstrap(len(sums.keys), seed,
                                                                                          strata=strata)).items()}
        ci95 = {name: _json_interval(b, steps) for name, b in bounds.items()
                if name in HEADLINE and (b.ndim == 2 or value(name) is not None)}
    return MetricsSummary(int(totals["n"]), k, *(value(JSON_NAMES[f]) for f in _FULL_SUMS),
                          pred_rms=at_seconds("predRMS"), nll=at_seconds("NLL"), nll_raw=at_seconds("NLL_raw"),
                          offroad_rate=value("offroad_rate"), offroad_rate_realised=value("offroad_rate_realised"),
                          ci95=ci95, n_clusters=len(sums.keys))


# the metrics that carry an interval and a paired difference
HEADLINE = ("minADE", "minFDE", "MR", "brier_minFDE", "predRMS", "NLL", "offroad_rate")


def _json_interval(bounds: np.ndarray, steps: dict[str, int]):
    """[lo, hi] (None where undefined), per whole second for a per-step metric."""
    def pair(lo: float, hi: float) -> list[float] | None:
        return [float(lo), float(hi)] if np.isfinite(lo) and np.isfinite(hi) else None

    if bounds.ndim == 1:
        return pair(*bounds)
    return {s: pair(bounds[0, i], bounds[1, i]) for s, i in steps.items()}


def paired_differences(sums: dict[str, ClusterSums], seed: int = 0, strata: np.ndarray | None = None) -> dict:
    """Each predictor's metrics minus the first one's on the same instances, with 95 %
    paired cluster-bootstrap intervals (resampled within `strata` [C] of the first's
    clusters where given): the `paired` block of evaluate and simulate (docs/formats.md).
    Predictors not scored on the same instances (other clusters or other counts) get a
    `skipped` reason instead."""
    (reference, ref), *others = sums.items()
    block: dict = {"reference": reference, "n_clusters": len(ref.keys),
                   "definition": "metric of the predictor minus the reference's, on the same instances; "
                                 "ci95 from a paired cluster bootstrap", "differences": {}}
    order = {k: i for i, k in enumerate(ref.keys)}
    for label, other in others:
        if set(other.keys) != set(order):
            block["differences"][label] = {"skipped": "not scored on the same clusters as the reference"}
            continue
        aligned = _reordered(other, [other.keys.index(k) for k in ref.keys])
        if not (np.array_equal(aligned.scalars["n_full"], ref.scalars["n_full"])
                and np.array_equal(aligned.steps["known"], ref.steps["known"])):
            block["differences"][label] = {"skipped": "not scored on the same instances as the reference"}
            continue
        point_a, point_r = aligned.ratios(), ref.ratios()
        diff_point = {n: point_a[n] - point_r[n] for n in HEADLINE}
        steps = horizon_steps(ref.steps["known"].shape[1])
        if len(ref.keys) >= 2:
            boot = ClusterBootstrap(len(ref.keys), seed, strata=strata)
            reps_a, reps_r = aligned.ratios(boot), ref.ratios(boot)
            bounds_of = {n: interval(reps_a[n] - reps_r[n]) for n in HEADLINE}
        else:      # one cluster: no interval
            bounds_of = {n: np.full((2, *np.shape(diff_point[n])), np.nan) for n in HEADLINE}
        entry = {}
        for name in HEADLINE:
            point, bounds = diff_point[name], bounds_of[name]
            if np.ndim(point) == 0:
                if np.isfinite(point):
                    entry[name] = {"difference": float(point), "ci95": _json_interval(bounds, steps)}
            else:
                entry[name] = {s: {"difference": float(point[i]), "ci95": _json_interval(bounds[:, i:i + 1], {s: 0})[s]}
                               for s, i in steps.items()}
        block["differences"][label] = entry
    return block


def _reordered(sums: ClusterSums, rows: list[int]) -> ClusterSums:
    return ClusterSums([sums.keys[i] for i in rows], {k: v[rows] for k, v in sums.scalars.items()},
                       {k: v[rows] for k, v in sums.steps.items()})


def summarise(tp: TargetPredictions, offroad: tuple[np.ndarray, np.ndarray] | None = None,
              clusters: np.ndarray | None = None, seed: int = 0) -> MetricsSummary:
    """Every metric of `tp`, computed in chunks of SUMMARY_CHUNK instances; with `offroad`
    (mode mass [N], NaN where the recording has no map, and realised [N]), the off-road
    rates too; with clusters [N] (cluster names), 95 % cluster-bootstrap intervals."""
    acc = MetricsAccumulator()
    acc.add(tp, clusters)
    if offroad is not None:
        acc.add_offroad(*offroad, clusters)
    return acc.result(seed)


def format_table(results: dict[str, MetricsSummary]) -> str:
    """A paper-style markdown table, one row per method: predRMS and NLL per second, then
    minADE, minFDE, MR, with units in the header and each value's 95 % interval where the
    summary has one."""
    secs = list(next(iter(results.values())).pred_rms)
    offroad = any(r.offroad_rate is not None for r in results.values())
    head = (["method", "N", "K"] + [f"predRMS@{s:.1f}s (m)" for s in secs] + [f"NLL@{s:.1f}s (ln m^-2)" for s in secs]
            + ["minADE (m)", "minFDE (m)", "MR (>2 m)"] + (["off-road", "off-road (realised)"] if offroad else []))
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in results.items():
        ci = r.ci95 or {}

        def cell(value: float | None, key: str, second: float | None = None, ci: dict = ci) -> str:
            bounds = ci.get(key)
            if isinstance(bounds, dict):
                bounds = bounds.get(f"{second:.1f}")
            return _fmt(value) + (f" [{bounds[0]:.3f}, {bounds[1]:.3f}]" if value is not None and bounds else "")

        cells = [name, str(r.n_instances), str(r.k)]
        cells += [cell(r.pred_rms.get(s), "predRMS", s) for s in secs] + [cell(r.nll.get(s), "NLL", s) for s in secs]
        cells += [cell(r.min_ade, "minADE"), cell(r.min_fde, "minFDE"), cell(r.miss_rate, "MR")]
        cells += [cell(r.offroad_rate, "offroad_rate"), _fmt(r.offroad_rate_realised)] if offroad else []
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_paired(paired: dict, metrics: tuple[str, ...] = ("minADE", "minFDE", "MR", "NLL")) -> str:
    """One line per predictor: its paired differences from the reference with their 95 %
    intervals (NLL at the last whole second), marking those whose interval excludes 0."""
    n = paired["n_clusters"]
    lines = [f"paired differences from {paired['reference']} " + (
        f"(95 % cluster-bootstrap intervals over {n} clusters; * excludes 0):" if n >= 2
        else "(no interval: one cluster only):")]
    for label, entry in paired["differences"].items():
        if "skipped" in entry:
            lines.append(f"  {label}: {entry['skipped']}")
            continue
        parts = []
        for metric in metrics:
            d, shown = entry.get(metric), metric
            if isinstance(d, dict) and "difference" not in d and d:
                second = list(d)[-1]
                d, shown = d[second], f"{metric}@{second}s"
            if not d:
                continue
            if d.get("ci95") is None:
                parts.append(f"{shown} {d['difference']:+.3f}")
                continue
            lo, hi = d["ci95"]
            parts.append(f"{shown} {d['difference']:+.3f} [{lo:+.3f}, {hi:+.3f}]" + ("*" if lo > 0 or hi < 0 else ""))
        lines.append(f"  {label}: " + ", ".join(parts))
    return "\n".join(lines)


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f}"
