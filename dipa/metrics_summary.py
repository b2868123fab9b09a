"""Summaries of target predictions: DESIGN.md's metrics per whole second of horizon, as a
typed result with the JSON form that `evaluate` and `simulate` write.

The summary is accumulated chunk by chunk (in float64), so memory stays flat however many
instances are scored: offline evaluation adds everything at once, the online scorer adds
each batch of resolved predictions as it goes.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from dipa import metrics
from dipa.evaluation import TargetPredictions, horizon_steps

# Python field -> the name in the JSON outputs and tables (the field's usual spelling)
JSON_NAMES = {"n_instances": "n_instances", "k": "K", "min_ade": "minADE", "min_fde": "minFDE",
              "miss_rate": "MR", "miss_rate_interpret": "MR_interpret", "brier_min_fde": "brier_minFDE",
              "pred_rms": "predRMS", "nll": "NLL", "nll_raw": "NLL_raw"}
UNITS = {
    "minADE": "m", "minFDE": "m", "MR": "fraction of instances with minFDE > 2 m",
    "MR_interpret": "fraction of instances missed under the INTERPRET rule",
    "brier_minFDE": "m", "predRMS": "m", "NLL": "ln m^-2 (density capped at sigma = 0.1 m)",
    "NLL_raw": "ln m^-2",
}
# Instances scored at a time: the metrics' float64 intermediates are [N, K, T, 2]; whole
# they took GBs for an hour of a busy junction.
SUMMARY_CHUNK = 4096


@dataclass(frozen=True)
class MetricsSummary:
    """Metrics of N target predictions with K modes.

    min_ade, min_fde, brier_min_fde (m), miss_rate and miss_rate_interpret (fractions) are
    means over the fully observed instances, None when there are none. pred_rms (m), nll
    and nll_raw (ln m^-2) map each whole second of horizon (1.0, 2.0, ...) to the value at
    that step, over the instances observed there.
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

    def to_json(self) -> dict:
        """The evaluate JSON: metric names as the field writes them, horizons as '3.0'."""
        out: dict = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[JSON_NAMES[f.name]] = ({f"{s:.1f}": v for s, v in value.items()} if isinstance(value, dict)
                                       else value)
        return out | {"units": UNITS}

    @classmethod
    def from_json(cls, data: dict) -> "MetricsSummary":
        """Read back to_json's form (other keys, such as the online breakdowns, are ignored)."""
        values = {}
        for f in fields(cls):
            value = data.get(JSON_NAMES[f.name])
            values[f.name] = {float(s): v for s, v in value.items()} if isinstance(value, dict) else value
        return cls(**values)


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

    def add(self, tp: TargetPredictions) -> None:
        n, self.k = int(tp.mu.shape[0]), int(tp.mu.shape[1])
        self.n_instances += n
        if self._known is None:
            steps = tp.gt.shape[1]
            self._known = torch.zeros(steps, dtype=torch.float64)
            self._per_step = {k: torch.zeros(steps, dtype=torch.float64) for k in ("sq", "nll", "nll_raw")}
        for start in range(0, n, SUMMARY_CHUNK):
            self._add_chunk(tp.subset(slice(start, start + SUMMARY_CHUNK)))

    def _add_chunk(self, tp: TargetPredictions) -> None:
        mu_all, gt_all, w_all = tp.mu.double(), tp.gt.double(), tp.weights.double()
        sigma, rho, mask = tp.sigma.double(), tp.rho.double(), tp.mask.bool()
        m = mask.double()
        self._known += m.sum(0)
        self._per_step["sq"] += (metrics.best_mode_sq_error(mu_all, w_all, gt_all) * m).sum(0)
        self._per_step["nll"] += (metrics.nll_per_instance(mu_all, sigma, rho, w_all, gt_all) * m).sum(0)
        self._per_step["nll_raw"] += (metrics.nll_per_instance(mu_all, sigma, rho, w_all, gt_all, thresholded=False)
                                      * m).sum(0)
        full = mask.all(1)
        n = int(full.sum())
        if n == 0:
            return
        mu, w, gt = mu_all[full], w_all[full], gt_all[full]
        self._n_full += n
        self._sums["min_ade"] += float(metrics.min_ade(mu, gt).sum())
        self._sums["min_fde"] += float(metrics.min_fde(mu, gt).sum())
        self._sums["miss_rate"] += metrics.miss_rate(mu, gt) * n
        self._sums["miss_rate_interpret"] += metrics.miss_rate_interpret(
            mu, gt, tp.end_yaw[full].double(), tp.end_speed[full].double()) * n
        self._sums["brier_min_fde"] += float(metrics.brier_min_fde(mu, w, gt).sum())

    def result(self) -> MetricsSummary:
        steps = horizon_steps(len(self._known)) if self._known is not None else {}

        def at_seconds(key: str, fn=lambda v: v) -> dict[float, float]:
            return {float(s): float(fn(self._per_step[key][i] / self._known[i])) for s, i in steps.items()}

        means = {k: (v / self._n_full if self._n_full else None) for k, v in self._sums.items()}
        return MetricsSummary(self.n_instances, self.k, **means, pred_rms=at_seconds("sq", torch.sqrt),
                              nll=at_seconds("nll"), nll_raw=at_seconds("nll_raw"))


def summarise(tp: TargetPredictions) -> MetricsSummary:
    """Every metric of `tp`, computed in chunks of SUMMARY_CHUNK instances."""
    acc = MetricsAccumulator()
    acc.add(tp)
    return acc.result()


def format_table(results: dict[str, MetricsSummary]) -> str:
    """A paper-style markdown table, one row per method: predRMS and NLL per second, then
    minADE, minFDE, MR, with units in the header."""
    secs = list(next(iter(results.values())).pred_rms)
    head = (["method", "N", "K"] + [f"predRMS@{s:.1f}s (m)" for s in secs] + [f"NLL@{s:.1f}s (ln m^-2)" for s in secs]
            + ["minADE (m)", "minFDE (m)", "MR (>2 m)"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in results.items():
        cells = [name, str(r.n_instances), str(r.k)]
        cells += [_fmt(r.pred_rms.get(s)) for s in secs] + [_fmt(r.nll.get(s)) for s in secs]
        cells += [_fmt(r.min_ade), _fmt(r.min_fde), _fmt(r.miss_rate)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _fmt(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f}"
