"""Summaries of target predictions: the metrics of docs/formats.md per whole second of horizon, as a
typed result with the JSON form that `evaluate` and `simulate` write.

The summary is accumulated chunk by chunk (in float64), so memory stays flat however many
instances are scored: offline evaluation adds everything at once, the online scorer adds
each batch of resolved predictions as it goes.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from dipa.eval import metrics
from dipa.eval.evaluation import StackedRows, TargetPredictions, horizon_steps

# Python field -> the name in the JSON outputs and tables (the field's usual spelling)
JSON_NAMES = {"n_instances": "n_instances", "k": "K", "min_ade": "minADE", "min_fde": "minFDE",
              "miss_rate": "MR", "miss_rate_interpret": "MR_interpret", "brier_min_fde": "brier_minFDE",
              "pred_rms": "predRMS", "nll": "NLL", "nll_raw": "NLL_raw", "offroad_rate": "offroad_rate",
              "offroad_rate_realised": "offroad_rate_realised"}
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

    def to_json(self) -> dict:
        """The evaluate JSON: metric names as the field writes them, horizons as '3.0'."""
        out: dict = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[JSON_NAMES[f.name]] = ({f"{s:.1f}": v for s, v in value.items()} if isinstance(value, dict)
                                       else value)
        return out | {"units": UNITS}

    @classmethod
    def from_json(cls, data: dict) -> MetricsSummary:
        """Read back to_json's form (other keys, such as the online breakdowns, are ignored)."""
        values = {}
        for f in fields(cls):
            value = data.get(JSON_NAMES[f.name])
            values[f.name] = {float(s): v for s, v in value.items()} if isinstance(value, dict) else value
        return cls(**values)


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


class MetricsAccumulator:
    """Sums of every metric over the instances added so far; `result()` turns them into a
    MetricsSummary. Adding in any number of parts gives the same summary, up to rounding."""

    def __init__(self) -> None:
        self.n_instances = 0
        self.k = 0
        self._n_full = 0
        self._sums = dict.fromkeys(("min_ade", "min_fde", "miss_rate", "miss_rate_interpret", "brier_min_fde"), 0.0)
        self._per_step: dict[str, torch.Tensor] = {}
        self._known: torch.Tensor | None = None
        self._offroad = {"n": 0, "mass": 0.0, "realised": 0}

    def add(self, tp: TargetPredictions) -> None:
        for start in range(0, int(tp.mu.shape[0]), SUMMARY_CHUNK):
            part = tp.subset(slice(start, start + SUMMARY_CHUNK))
            self.add_values(instance_metrics(part), int(tp.mu.shape[1]))

    def add_values(self, values: InstanceMetrics, k: int) -> None:
        """Add instances already scored by instance_metrics (K modes each)."""
        self.k = k
        self.n_instances += len(values.full)
        if self._known is None:
            steps = values.mask.shape[1]
            self._known = torch.zeros(steps, dtype=torch.float64)
            self._per_step = {key: torch.zeros(steps, dtype=torch.float64) for key in ("sq", "nll", "nll_raw")}
        m = values.mask.double()
        self._known += m.sum(0)
        for key, per_step in (("sq", values.sq_error), ("nll", values.nll), ("nll_raw", values.nll_raw)):
            self._per_step[key] += (per_step * m).sum(0)
        full = values.full
        self._n_full += int(full.sum())
        for key, per in (("min_ade", values.min_ade), ("min_fde", values.min_fde), ("miss_rate", values.missed),
                         ("miss_rate_interpret", values.missed_interpret), ("brier_min_fde", values.brier_min_fde)):
            self._sums[key] += float(per[full].sum())

    def add_offroad(self, mass: np.ndarray, realised: np.ndarray) -> None:
        """Add instances' off-road mode mass [N] and whether their realised future left the
        road [N] (dipa.eval.evaluation.offroad_scores); only instances with a map."""
        self._offroad["n"] += len(mass)
        self._offroad["mass"] += float(np.sum(mass))
        self._offroad["realised"] += int(np.sum(realised))

    def result(self) -> MetricsSummary:
        steps = horizon_steps(len(self._known)) if self._known is not None else {}

        def at_seconds(key: str, fn=lambda v: v) -> dict[float, float]:
            return {float(s): float(fn(self._per_step[key][i] / self._known[i])) for s, i in steps.items()}

        means = {k: (v / self._n_full if self._n_full else None) for k, v in self._sums.items()}
        n_map = self._offroad["n"]
        return MetricsSummary(self.n_instances, self.k, **means, pred_rms=at_seconds("sq", torch.sqrt),
                              nll=at_seconds("nll"), nll_raw=at_seconds("nll_raw"),
                              offroad_rate=self._offroad["mass"] / n_map if n_map else None,
                              offroad_rate_realised=self._offroad["realised"] / n_map if n_map else None)


def summarise(tp: TargetPredictions, offroad: tuple[np.ndarray, np.ndarray] | None = None) -> MetricsSummary:
    """Every metric of `tp`, computed in chunks of SUMMARY_CHUNK instances; with `offroad`
    (mode mass [M] and realised [M] of the instances with a map), the off-road rates too."""
    acc = MetricsAccumulator()
    acc.add(tp)
    if offroad is not None:
        acc.add_offroad(*offroad)
    return acc.result()


def format_table(results: dict[str, MetricsSummary]) -> str:
    """A paper-style markdown table, one row per method: predRMS and NLL per second, then
    minADE, minFDE, MR, with units in the header."""
    secs = list(next(iter(results.values())).pred_rms)
    offroad = any(r.offroad_rate is not None for r in results.values())
    head = (["method", "N", "K"] + [f"predRMS@{s:.1f}s (m)" for s in secs] + [f"NLL@{s:.1f}s (ln m^-2)" for s in secs]
            + ["minADE (m)", "minFDE (m)", "MR (>2 m)"] + (["off-road", "off-road (realised)"] if offroad else []))
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in results.items():
        cells = [name, str(r.n_instances), str(r.k)]
        cells += [_fmt(r.pred_rms.get(s)) for s in secs] + [_fmt(r.nll.get(s)) for s in secs]
        cells += [_fmt(r.min_ade), _fmt(r.min_fde), _fmt(r.miss_rate)]
        cells += [_fmt(r.offroad_rate), _fmt(r.offroad_rate_realised)] if offroad else []
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f}"
