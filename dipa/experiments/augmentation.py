"""Does synthetic SUMO traffic help a model trained on real data?

Four recipes ("arms"), each trained with the same number of optimiser steps and over
several seeds, every model evaluated on the same real data:

- real only;
- a mix: each batch draws `mix_share` of its instances from the synthetic data;
- synthetic pre-training, then real fine-tuning: the synthetic-only model of the same seed
  is fine-tuned on real data for the same budget (so it sees as many real instances as
  real only, after its synthetic steps);
- synthetic only.

The synthetic-only run (the pre-trained model) may have a budget of its own
(`pretrain_steps`): synthetic steps are cheap, and every arm still sees the same number of
real instances.

Epochs are selected on the real validation set (best.pt); figures are reported on the
evaluation set (a separate real test split when given). Every run folder resumes.

Cross-validation over time blocks runs the whole plan once per fold (its own real train,
validation and test blocks; dipa.data.splits.fold_blocks), each fold's runs in runs/fold<K>/.
Besides mean ± std per arm, the summary pairs each run with the real-only run of the same
variant, fold and seed: those paired changes separate the recipes' effect from how hard a
fold's test blocks are and how lucky a seed is.

A variant named with MAP_SUFFIX ('dipa+map') is that variant's map-aware network; its runs
are also paired with the map-free variant's runs of the same arm, fold and seed. Where the
evaluation recordings have maps, every row carries the off-road rates.
"""

from __future__ import annotations

import functools
import logging
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from dipa.data.batch import collate
from dipa.data.datasets import drivable_areas, load_instances
from dipa.data.instances import InstanceSet
from dipa.data.specs import DataSpec, parse_spec
from dipa.eval.evaluation import instance_offroad, predict_targets, time_block_clusters
from dipa.eval.intervals import BOOTSTRAP_REPLICATES, ClusterBootstrap, interval
from dipa.eval.summary import MetricsAccumulator
from dipa.experiments.arms import ARM_SLUGS, ARMS, MAP_SUFFIX
from dipa.model.checkpoint import load_model
from dipa.model.config import OFFROAD_LOSS_WEIGHT, DiPAConfig
from dipa.model.predictor import DiPAPredictor
from dipa.predictors.constant_velocity import ConstantVelocity
from dipa.training.trainer import TrainConfig, train

log = logging.getLogger(__name__)


CV_ROW = "cv (fitted on real)"
# Summary columns: key in the evaluate metrics, and the seconds for per-horizon ones.
SUMMARY_METRICS: tuple[str, ...] = ("minADE", "minFDE", "MR", "NLL@3.0", "offroad_rate", "offroad_rate_realised")


def variant_config(cfg: DiPAConfig, label: str) -> DiPAConfig:
    """The network a variant label names: 'dipa' the paper's, 'dipa+map' its map-aware form."""
    return replace(cfg, variant=label.removesuffix(MAP_SUFFIX), lanes=label.endswith(MAP_SUFFIX))


def variant_label(cfg: DiPAConfig) -> str:
    return cfg.variant + (MAP_SUFFIX if cfg.lanes else "")


@dataclass(frozen=True)
class AugmentationPlan:
    """What to train: the budget per arm (optimiser steps over `epochs`), the seeds, the
    synthetic share of the mix arm, and the training variants (DiPA and its ablations)."""

    budget_steps: int
    seeds: tuple[int, ...] = (0, 1, 2)
    mix_share: float = 0.5
    epochs: int = 5
    batch_size: int = 64
    variants: tuple[str, ...] = ("dipa",)
    pretrain_steps: int | None = None   # steps of the synthetic-only run; None: budget_steps
    arms: tuple[str, ...] = ARM_SLUGS   # the arms to run (slugs); fine-tuning needs synthetic only
    offroad_weight: float = OFFROAD_LOSS_WEIGHT   # the map-aware networks' off-road term (TrainConfig)


def source_shares(real: list[InstanceSet], synthetic_share: float) -> list[float]:
    """Per-source batch shares: the real share split among real sources by size, then synthetic."""
    total = sum(len(r) for r in real)
    return [(1.0 - synthetic_share) * len(r) / total for r in real] + [synthetic_share]


def run_augmentation(real: list[InstanceSet], synthetic: InstanceSet, val: InstanceSet, evaluation: InstanceSet,
                     out: Path, plan: AugmentationPlan, model_cfg: DiPAConfig, data: dict | None = None,
                     fold: int | None = None, areas: dict | None = None) -> list[dict]:
    """Train and evaluate every arm, variant and seed. Returns one row per run (arm,
    variant, seed, fold, metrics on `evaluation`) after a cv reference row fitted on the real
    data. `data` (specs, file digests) is recorded in every run's config and checkpoints;
    with a cross-validation `fold`, the real sets are that fold's and the runs go to
    out/runs/fold<K>/. `areas`: the evaluation recordings' drivable areas by scene
    (datasets.drivable_areas), for the off-road rates."""
    rows = [cv_row(real, evaluation, fold, areas)]
    for label in plan.variants:
        for seed in plan.seeds:
            rows += train_seed(real, synthetic, val, evaluation, out, plan, variant_config(model_cfg, label), seed,
                               data, fold, areas)
    return rows


def evaluated(predictor, evaluation: InstanceSet, areas: dict | None) -> dict:
    """The predictor's metrics on `evaluation` (with 95 % cluster-bootstrap intervals, and
    the off-road rates where `areas` has maps), and under `cluster_sums` its minFDE sums
    per cluster, from which the paired changes get their intervals."""
    tp = predict_targets(predictor, evaluation)
    clusters = time_block_clusters(evaluation.scene, evaluation.frame)
    acc = MetricsAccumulator()
    acc.add(tp, clusters)
    if areas:
        acc.add_offroad(*instance_offroad(tp, evaluation.origin, evaluation.yaw, evaluation.scene, areas), clusters)
    return acc.result().to_json() | {"cluster_sums": {"keys": acc.sums.keys,
                                                      "min_fde": acc.sums.scalars["min_fde"].tolist(),
                                                      "n_full": acc.sums.scalars["n_full"].tolist()}}


def cv_row(real: list[InstanceSet], evaluation: InstanceSet, fold: int | None = None, areas: dict | None = None
           ) -> dict:
    """The reference row: constant velocity with its spreads fitted on the real training data."""
    cv = ConstantVelocity(evaluation.future.shape[2]).fit(collate(InstanceSet.concat(real), lanes=False))
    return {"arm": CV_ROW, "variant": "cv", "seed": None, "fold": fold, "metrics": evaluated(cv, evaluation, areas)}


def train_seed(real: list[InstanceSet], synthetic: InstanceSet, val: InstanceSet, evaluation: InstanceSet,
               out: Path, plan: AugmentationPlan, cfg: DiPAConfig, seed: int, data: dict | None = None,
               fold: int | None = None, areas: dict | None = None) -> list[dict]:
    """The plan's arms of one seed and variant (cfg.variant, map-aware where cfg.lanes), in
    ARMS order: synthetic only first, since fine-tuning starts from it. One row per arm."""
    steps = max(1, plan.budget_steps // plan.epochs)
    runs = out / "runs" / ("" if fold is None else f"fold{fold}")
    label = variant_label(cfg)
    where = ("" if fold is None else f"fold {fold}, ") + f"seed {seed}, {label}"
    arms = [a for a in ARMS if a.slug in plan.arms]
    rows = []
    for i, arm in enumerate(arms):
        arm_steps = max(1, plan.pretrain_steps // plan.epochs) if plan.pretrain_steps and arm is ARMS[0] else steps
        train_cfg = TrainConfig(epochs=plan.epochs, batch_size=plan.batch_size, seed=seed, steps_per_epoch=arm_steps,
                                offroad_weight=plan.offroad_weight)
        run_dir = runs / f"{arm.slug}-{label}-seed{seed}"
        log.info("[%s: %d/%d] %s, %d steps", where, i + 1, len(arms), arm.name, plan.epochs * arm_steps)
        share = plan.mix_share if arm.synthetic_share is None else arm.synthetic_share
        init = runs / f"{ARMS[0].slug}-{label}-seed{seed}" / "best.pt" if arm.pretrained else None
        train(run_dir, cfg, train_cfg, real + [synthetic], val, shares=source_shares(real, share),
              data={**(data or {}), "arm": arm.name}, init=init)
        model = DiPAPredictor(load_model(run_dir / "best.pt"))
        rows.append({"arm": arm.name, "variant": label, "seed": seed, "fold": fold, "synthetic_share": share,
                     "metrics": evaluated(model, evaluation, areas)})
    return rows


@dataclass(frozen=True)
class ExperimentSpecs:
    """The experiment's data specs as given (a fold is applied on loading)."""

    real: tuple[str, ...]
    synthetic: tuple[str, ...]
    val: str
    test: str | None = None

    def in_fold(self, fold: int | None) -> tuple[list[DataSpec], DataSpec, DataSpec]:
        """Real training, validation and evaluation specs of `fold` (None: as given)."""
        def spec(text: str) -> DataSpec:
            return parse_spec(text) if fold is None else parse_spec(text).in_fold(fold)
        val = spec(self.val)
        return [spec(t) for t in self.real], val, spec(self.test) if self.test else val

    def areas(self, fold: int | None) -> dict:
        """The evaluation recordings' drivable areas by scene ({} without maps)."""
        return drivable_areas(self.in_fold(fold)[2])

    def load(self, fold: int | None) -> tuple[list[InstanceSet], InstanceSet, InstanceSet, InstanceSet]:
        """(real, synthetic, val, evaluation) instance sets of `fold`, each loaded once per
        process (the synthetic set, the same in every fold, is the large one)."""
        real, val, evaluation = self.in_fold(fold)
        return ([_load(s) for s in real], _load_synthetic(self.synthetic), _load(val), _load(evaluation))


@functools.cache
def _load(spec: DataSpec) -> InstanceSet:
    return load_instances(spec)


@functools.lru_cache(maxsize=1)
def _load_synthetic(specs: tuple[str, ...]) -> InstanceSet:
    return InstanceSet.concat([load_instances(parse_spec(t)) for t in specs])


def release_loaded_synthetic() -> None:
    """Free this process's synthetic set (before handing the training to worker processes)."""
    _load_synthetic.cache_clear()


@dataclass(frozen=True)
class SeedTask:
    """train_seed's work for a worker process, which loads its data from the specs (the
    instance cache makes that quick)."""

    specs: ExperimentSpecs
    fold: int | None
    seed: int
    out: str
    plan: AugmentationPlan
    cfg: DiPAConfig
    data: dict
    threads: int


def run_seed_task(task: SeedTask) -> list[dict]:
    """Run one SeedTask in this process with its own torch threads; its log lines name the
    fold and seed, since workers' lines interleave."""
    torch.set_num_threads(task.threads)
    prefix = ("" if task.fold is None else f"fold {task.fold} ") + f"seed {task.seed}"
    # force: a worker runs several tasks, and each one's lines must name its own fold and seed
    logging.basicConfig(level=logging.INFO, format=f"[{prefix}] %(message)s", stream=sys.stdout, force=True)
    real, synthetic, val, evaluation = task.specs.load(task.fold)
    return train_seed(real, synthetic, val, evaluation, Path(task.out), task.plan, task.cfg, task.seed, task.data,
                      task.fold, task.specs.areas(task.fold))


def metric_value(metrics: dict, name: str) -> float:
    """One SUMMARY_METRICS value from evaluate metrics ('NLL@3.0' reads NLL at 3.0 s); NaN
    for an off-road rate that was not measured (no map)."""
    key, _, seconds = name.partition("@")
    value = metrics[key][seconds] if seconds else metrics.get(key) if key.startswith("offroad") else metrics[key]
    return float("nan") if value is None else float(value)


def summarise_arms(rows: list[dict]) -> list[dict]:
    """Mean and sample standard deviation over the runs (seeds, and folds) per (arm,
    variant), and the change in minFDE against the real-only run of the same variant, fold
    and seed: {"arm", "variant", "n_seeds", "n_folds", "mean": {metric: v}, "std": {metric: v},
    "paired_minFDE_change": {"mean_percent", "std_percent", "better", "pairs", "ci95_percent"} or None
    (ci95_percent from change_interval),
    "by_fold": [{"fold", "minFDE", "paired_percent"}, ...] (means over seeds; cross-validated
    rows only), "vs_map_free": the same paired change against the map-free variant's run of
    the same arm, fold and seed, for map-aware variants (else None)}."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["arm"], r["variant"]), []).append(r)
    real_rows = {(r["variant"], r.get("fold"), r["seed"]): r for r in rows if r["arm"] == "real only"}
    real_only = {key: metric_value(r["metrics"], "minFDE") for key, r in real_rows.items()}
    by_run = {(r["arm"], r["variant"], r.get("fold"), r["seed"]): metric_value(r["metrics"], "minFDE") for r in rows}
    out = []
    for (arm, variant), rs in groups.items():
        values = {m: np.array([metric_value(r["metrics"], m) for r in rs]) for m in SUMMARY_METRICS}
        changes = {id(r): 100.0 * (metric_value(r["metrics"], "minFDE") / real_only[key] - 1.0) for r in rs
                   if (key := (variant, r.get("fold"), r["seed"])) in real_only}
        paired = None if arm in ("real only", CV_ROW) else _paired(np.array(list(changes.values())))
        if paired is not None:
            paired["ci95_percent"] = change_interval([(r, real_rows[(variant, r.get("fold"), r["seed"])]) for r in rs
                                                      if (variant, r.get("fold"), r["seed"]) in real_rows])
        map_free = [100.0 * (metric_value(r["metrics"], "minFDE") / by_run[key] - 1.0) for r in rs
                    if variant.endswith(MAP_SUFFIX)
                    and (key := (arm, variant.removesuffix(MAP_SUFFIX), r.get("fold"), r["seed"])) in by_run]
        out.append({"arm": arm, "variant": variant, "n_seeds": len({r["seed"] for r in rs}),
                    "n_folds": len({r.get("fold") for r in rs}),
                    "mean": {m: float(np.mean(v)) for m, v in values.items()},
                    "std": {m: float(np.std(v, ddof=1)) if len(v) > 1 else 0.0 for m, v in values.items()},
                    "paired_minFDE_change": paired, "by_fold": _by_fold(rs, changes if paired else {}),
                    "vs_map_free": _paired(np.array(map_free))})
    return out


def change_interval(pairs: list[tuple[dict, dict]], seed: int = 0) -> list[float] | None:
    """95 % interval of the mean paired minFDE change (percent) of (run, real-only run)
    pairs: each replicate resamples the evaluation's clusters (time blocks; the same draws
    for both runs of a pair, and for every pair of a fold) and the pairs themselves (seeds
    and folds). None where a row lacks its cluster sums (results of version 0.1.0)."""
    if not pairs or any("cluster_sums" not in r["metrics"] for pair in pairs for r in pair):
        return None
    rng = np.random.default_rng(seed)
    changes = np.empty((BOOTSTRAP_REPLICATES, len(pairs)))
    boots: dict = {}
    for j, (run, real) in enumerate(pairs):
        a, b = run["metrics"]["cluster_sums"], real["metrics"]["cluster_sums"]
        if a["keys"] != b["keys"] or len(a["keys"]) < 2:
            return None
        boot = boots.setdefault(run.get("fold"), ClusterBootstrap(len(a["keys"]), seed))
        ratio = boot.ratio(np.array(a["min_fde"]), np.array(a["n_full"])) / boot.ratio(np.array(b["min_fde"]),
                                                                                       np.array(b["n_full"]))
        changes[:, j] = 100.0 * (ratio - 1.0)
    picks = rng.integers(0, len(pairs), size=changes.shape)
    lo, hi = interval(np.take_along_axis(changes, picks, 1).mean(1))
    return [float(lo), float(hi)]


def _paired(change: np.ndarray) -> dict | None:
    """Mean and std of paired changes (percent), and how many are improvements; None if none."""
    if not len(change):
        return None
    return {"mean_percent": float(change.mean()), "std_percent": float(change.std(ddof=1)) if len(change) > 1 else 0.0,
            "better": int((change < 0).sum()), "pairs": len(change)}


def _by_fold(rs: list[dict], changes: dict[int, float]) -> list[dict]:
    """Per cross-validation fold: mean minFDE over seeds, and the mean paired change."""
    folds = sorted({r["fold"] for r in rs if r.get("fold") is not None})
    out = []
    for f in folds:
        of_fold = [r for r in rs if r.get("fold") == f]
        paired = [changes[id(r)] for r in of_fold if id(r) in changes]
        out.append({"fold": f, "minFDE": float(np.mean([metric_value(r["metrics"], "minFDE") for r in of_fold])),
                    "paired_percent": float(np.mean(paired)) if paired else None})
    return out


def summary_table(summary: list[dict], n_instances: int) -> str:
    """Markdown: one row per arm and variant, mean ± std over the runs (seeds, and folds),
    units in the header; the last columns compare minFDE with real only (same variant):
    the change of the means, and the paired change per fold and seed (mean ± std, in how
    many of the pairs the arm was better, and its 95 % interval). Negative is better."""
    real_only = {s["variant"]: s["mean"]["minFDE"] for s in summary if s["arm"] == "real only"}
    folds = max(s.get("n_folds", 1) for s in summary)   # results written before folds have none
    head = ["arm", "variant", "seeds" if folds == 1 else "seeds x folds", "minADE (m)", "minFDE (m)", "MR (>2 m)",
            "NLL@3s (ln m^-2)", "off-road mass", "off-road realised", "minFDE vs real only", "paired (better / pairs)"]
    over = "seeds" if folds == 1 else f"seeds and {folds} cross-validation folds (each fold's own test blocks)"
    lines = [f"Evaluated on {n_instances} real instances; mean ± std over {over}.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in summary:
        cells = [s["arm"], s["variant"], str(s["n_seeds"]) if folds == 1 else f"{s['n_seeds']} x {s['n_folds']}"]
        cells += ["" if np.isnan(s["mean"].get(m, np.nan)) else f"{s['mean'][m]:.3f} ± {s['std'][m]:.3f}"
                  for m in SUMMARY_METRICS]
        base = real_only.get(s["variant"])
        cells.append(f"{100 * (s['mean']['minFDE'] / base - 1):+.1f} %" if base and s["arm"] != CV_ROW else "")
        paired = s.get("paired_minFDE_change")
        ci = (paired or {}).get("ci95_percent")
        cells.append(f"{paired['mean_percent']:+.1f} ± {paired['std_percent']:.1f} % ({paired['better']} / "
                     f"{paired['pairs']})" + (f", 95 % [{ci[0]:+.1f}, {ci[1]:+.1f}] %" if ci else "")
                     if paired else "")
        lines.append("| " + " | ".join(cells) + " |")
    map_aware = [s for s in summary if s.get("vs_map_free")]
    if map_aware:
        lines += ["", "Map-aware against map-free (minFDE, paired by arm, fold and seed; negative is better):", "",
                  "| arm | variant | paired change (better / pairs) |", "|---|---|---|"]
        lines += [f"| {s['arm']} | {s['variant']} | {s['vs_map_free']['mean_percent']:+.1f} ± "
                  f"{s['vs_map_free']['std_percent']:.1f} % "
                  f"({s['vs_map_free']['better']} / {s['vs_map_free']['pairs']}) |"
                  for s in map_aware]
    if folds > 1:   # does a recipe win on every fold, or only on average?
        fold_ids = sorted({b["fold"] for s in summary for b in s.get("by_fold", [])})
        lines += ["", "minFDE per fold (m, mean over seeds), and the paired change against real only:", "",
                  "| arm | variant | " + " | ".join(f"fold {f}" for f in fold_ids) + " |",
                  "|" + "---|" * (2 + len(fold_ids))]
        for s in summary:
            by = {b["fold"]: b for b in s.get("by_fold", [])}
            cells = [f"{by[f]['minFDE']:.3f}" + ("" if by[f]["paired_percent"] is None
                                                  else f" ({by[f]['paired_percent']:+.1f} %)") if f in by else ""
                     for f in fold_ids]
            lines.append("| " + " | ".join([s["arm"], s["variant"]] + cells) + " |")
    return "\n".join(lines)


# The paper's table columns (INTERACTION, K = 6): probabilistic scores per horizon, then
# closest-mode scores, and the off-road rate this project adds.
PAPER_COLUMNS: tuple[tuple[str, str], ...] = (
    ("predRMS@1.0", "predRMS@1s (m)"), ("predRMS@2.0", "predRMS@2s (m)"), ("predRMS@3.0", "predRMS@3s (m)"),
    ("NLL@1.0", "NLL@1s"), ("NLL@2.0", "NLL@2s"), ("NLL@3.0", "NLL@3s"),
    ("minADE", "minADE6 (m)"), ("minFDE", "minFDE6 (m)"), ("MR", "MR6"), ("offroad_rate", "off-road"))
# What the paper's INTERACTION tables say of DiPA against its training ablations (the
# closest-mode table) and against MFP-general (all three tables): the variant, the metric,
# and the paper's two values (DiPA's, the variant's); lower is better.
PAPER_RELATIONS: tuple[tuple[str, str, float, float], ...] = (
    ("standard-nll", "minADE", 0.11, 0.18), ("standard-nll", "minFDE", 0.34, 0.47), ("standard-nll", "MR", 0.02, 0.03),
    ("posterior", "minFDE", 0.34, 0.36),
    ("mfp-general", "minADE", 0.11, 0.43), ("mfp-general", "minFDE", 0.34, 1.20), ("mfp-general", "MR", 0.02, 0.19),
    ("mfp-general", "predRMS@1.0", 0.11, 0.21), ("mfp-general", "predRMS@2.0", 0.47, 0.95),
    ("mfp-general", "predRMS@3.0", 1.28, 2.37),
    ("mfp-general", "NLL@1.0", -2.09, -1.87), ("mfp-general", "NLL@2.0", -0.85, 0.46),
    ("mfp-general", "NLL@3.0", 0.76, 2.17))


def paper_table(rows: list[dict], arm: str = "pretrain + fine-tune") -> str:
    """Markdown in the form of the paper's INTERACTION tables: one row per variant of `arm`,
    each column mean ± std over its runs (seeds, and folds); then which of the paper's
    relations between DiPA and its ablations hold here, and how each map-aware variant
    compares with its map-free one, column by column."""
    by_variant: dict[str, list[dict]] = {}
    for r in rows:
        if r["arm"] == arm:
            by_variant.setdefault(r["variant"], []).append(r)
    if not by_variant:
        return f"(no {arm!r} runs)"
    means = {v: {key: float(np.nanmean([metric_value(r["metrics"], key) for r in rs])) for key, _ in PAPER_COLUMNS}
             for v, rs in by_variant.items()}
    lines = [f"{arm}, mean ± std over {max(len(rs) for rs in by_variant.values())} runs per variant "
             "(NLL in ln m^-2; lower is better throughout):", "",
             "| variant | runs | " + " | ".join(label for _, label in PAPER_COLUMNS) + " |",
             "|" + "---|" * (2 + len(PAPER_COLUMNS))]
    for variant, rs in by_variant.items():
        cells = []
        for key, _ in PAPER_COLUMNS:
            values = np.array([metric_value(r["metrics"], key) for r in rs])
            cells.append("" if np.isnan(values).all() else
                         f"{np.nanmean(values):.3f} ± {np.nanstd(values, ddof=1) if len(values) > 1 else 0.0:.3f}")
        lines.append(f"| {variant} | {len(rs)} | " + " | ".join(cells) + " |")
    notes = []
    for variant, key, ours, theirs in PAPER_RELATIONS:
        for suffix in ("", MAP_SUFFIX):
            base, other = "dipa" + suffix, variant + suffix
            if base in means and other in means:
                holds = means[base][key] < means[other][key]
                notes.append(f"- paper: DiPA's {key} below {variant}'s ({ours} vs {theirs}); here {base} "
                             f"{means[base][key]:.3f} vs {other} {means[other][key]:.3f}: "
                             + ("holds" if holds else "does not hold"))
    for variant in means:
        free = variant.removesuffix(MAP_SUFFIX)
        if variant.endswith(MAP_SUFFIX) and free in means:
            better = [label for key, label in PAPER_COLUMNS if means[variant][key] < means[free][key]]
            notes.append(f"- {variant} below {free} in {len(better)} of {len(PAPER_COLUMNS)} columns"
                         + (f" ({', '.join(better)})" if better else ""))
    return "\n".join(lines + ([""] + notes if notes else []))
