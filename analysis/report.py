"""`report`: PNGs and a report.md that embeds them, from any mix of run folders."""

from __future__ import annotations

import json
import os
import shutil
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from analysis import plots
from analysis.kn_sweep import kn_sweep
from analysis.road_map import draw_lanelet2_map, draw_sumo_network
from analysis.runs import RunOutputs, load_run, recipe_key, unique_labels
from analysis.scene_plot import plot_risky_pair, plot_scenes
from analysis.tables import (
    agent_type_table,
    conflict_table,
    methods_table,
    realism_table,
    seed_names,
    toy_fork_table,
    training_runs_table,
)
from dipa.data.interaction import load_interaction
from dipa.data.specs import load_spec, parse_spec
from dipa.data.tracks import FRAME_DT_S
from dipa.eval.summary import format_paired
from dipa.experiments.toy_fork import LEFT_SHARE
from dipa.io.atomic import remove_dead_temporaries, signals_held, staging_path, write_text_atomic
from dipa.io.prediction_file import predictor_names, read_prediction_metadata, read_predictions


def build_report(run_paths: list[Path], out: Path) -> Path:
    """Write the figures and report.md into `out`; returns the report's path. Everything is
    made in a staging folder first, so a run that cannot be read, or a full disk, leaves
    `out` as it was."""
    runs = [load_run(p) for p in run_paths]
    for r, label in zip(runs, unique_labels(run_paths)):
        r.label = label
    out.mkdir(parents=True, exist_ok=True)
    remove_dead_temporaries(out)     # a report stopped by Ctrl-C or a kill
    staging = staging_path(out / "report")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        _write_report(runs, staging)
        for made in sorted(staging.iterdir(), key=lambda p: p.name == "report.md"):   # report.md last
            os.replace(made, out / made.name)
    finally:
        with signals_held():
            shutil.rmtree(staging, ignore_errors=True)
    return out / "report.md"


def _write_report(runs: list[RunOutputs], out: Path) -> None:
    md = ["# dipa-sumo report", "", "Runs: " + ", ".join(f"`{r.path}`" for r in runs), ""]
    methods = {}
    for r in runs:
        for name, m in r.methods.items():
            methods[name if len(runs) == 1 else f"{r.label}/{name}"] = m
    if methods:
        plots.plot_horizon(methods, out / "metrics_vs_horizon.png")
        md += ["## Metrics against horizon", "", "![metrics against horizon](metrics_vs_horizon.png)", "",
               "Brackets: 95 % cluster-bootstrap intervals (docs/formats.md).", "", methods_table(methods), ""]
        for r in runs:
            if r.paired is not None:
                md += [f"Paired differences of `{r.label}`:", "", "```", format_paired(r.paired), "```", ""]
    for r in runs:
        if r.online is not None:
            md += _online_section(r, out)
        if r.offline_predictions is not None:
            md += _offline_scenes_section(r, out)
        if r.history:
            plots.plot_training(r.history, out / f"training_{r.slug}.png", f"training: {r.label}")
            best = min(r.history, key=lambda h: h["val"]["minFDE"])
            md += [f"## Training: {r.label}", "", f"![training curves](training_{r.slug}.png)", "",
                   f"Best epoch {best['epoch']} of {len(r.history)} (kept as best.pt): validation minFDE "
                   f"{best['val']['minFDE']:.3f} m, minADE {best['val']['minADE']:.3f} m on "
                   f"{best['val'].get('n_instances', '?')} validation instances.", ""]
        if r.experiment and "outcomes" in r.experiment:   # experiment toy-fork
            plots.plot_toy_fork(r.experiment["outcomes"], out / f"toy_fork_{r.slug}.png")
            md += [f"## Toy fork: {r.label}", "", f"{r.experiment.get('epochs', '?')} epochs, seed "
                   f"{r.experiment.get('seed', '?')}.", "",
                   toy_fork_table(r.experiment["outcomes"], r.experiment.get("left_share", LEFT_SHARE)), "",
                   f"![toy fork](toy_fork_{r.slug}.png)", ""]
        if r.experiment and "table_md" in r.experiment:
            md += [f"## Experiment: {r.label}", "", r.experiment["table_md"], ""]
            if "summary" in r.experiment:
                plots.plot_augmentation(r.experiment["summary"], out / f"augmentation_{r.slug}.png",
                                        r.experiment.get("rows"))
                md += [f"![augmentation](augmentation_{r.slug}.png)", ""]
    for r in runs:
        if r.calibration is not None:
            md += _calibration_section(r, out)
        if r.shards and r.online is None:
            md += _shards_section(r, out)
        if r.whatif is not None:
            md += _whatif_section(r, out)
        if r.cv_parameters is not None:
            md += _cv_section(r)
        if r.realism is not None:
            plots.plot_realism(r.realism, out / f"realism_{r.slug}.png")
            md += [f"## Realism: {r.label}", "", f"Real {', '.join(r.realism.get('real', []))} against synthetic "
                   f"{', '.join(r.realism.get('synthetic', []))}.", "", f"![realism ECDFs](realism_{r.slug}.png)",
                   "", realism_table(r.realism), ""]
    trained = {r.label: r.history for r in runs if r.history}
    if len(trained) > 1:
        md += ["## Training runs compared", "", "Validation minFDE per epoch (the averaged weights that "
               "checkpoints hold).", "",
               training_runs_table(trained, {r.label: recipe_key(r.train_config) for r in runs if r.history}), ""]
    write_text_atomic(out / "report.md", "\n".join(md) + "\n")


def _whatif_section(r: RunOutputs, out: Path) -> list[str]:
    w = r.whatif
    means, ci = w.get("rank_agreement") or {}, w.get("rank_agreement_ci95") or {}
    md = [f"## What-if: {w['scenario']}, seed {w['seed']}, {w['predictor']}", "", w.get("definition", "") + ".", ""]
    for kind in ("conditioned", "unconditioned"):
        mean, interval = means.get(kind), ci.get(kind)
        md.append(f"- Mean rank agreement, {kind}: {'n/a' if mean is None else f'{mean:.2f}'}"
                  + ("" if interval is None else f" (95 % interval {interval[0]:.2f} to {interval[1]:.2f})")
                  + f" over {w.get('decisions_with_agreement', {}).get(kind, len(w['decisions']))} decisions.")
    if not w.get("reads_plans", False):
        md.append(f"- {w['predictor']} reads no plan: its conditioned and unconditioned predictions are the same.")
    if "causality" in w:
        c = w["causality"]
        md.append("- Causality check: predictions of agents that cannot react moved "
                  f"{c['cannot_react_change_m']:.3f} m ({c['cannot_react_count']} agent-plans), of those that can "
                  f"{c['can_react_change_m']:.3f} m "
                  f"({c['can_react_count']}): {c['definition']}.")
    md += ["", "| ego | t (s) | speed (m/s) | " + " | ".join(c["plan"] for c in w["decisions"][0]["candidates"])
           + " | rank agreement |", "|---|---|---|" + "---|" * (len(w["decisions"][0]["candidates"]) + 1)]
    for d in w["decisions"]:
        cells = []
        for c in d["candidates"]:
            dist = c["realised"]["min_distance_m"]
            cells.append(f"{c['predicted_risk']:.2f} / {'-' if dist is None else f'{dist:.1f} m'}")
        ra = d["rank_agreement"]["conditioned"]
        md.append(f"| {d['ego']} | {d['time_s']:.1f} | {d['ego_speed_mps']:.1f} | " + " | ".join(cells)
                  + f" | {'n/a' if ra is None else f'{ra:.2f}'} |")
    md += ["", "Cells: predicted conflict risk (conditioned on the plan) / realised least footprint distance.", ""]
    if w["decisions"]:
        plots.plot_whatif(w, out / f"whatif_{r.slug}.png")
        plots.plot_rank_agreement(w, out / f"rank_agreement_{r.slug}.png")
        md += [f"![predicted risk against realised closeness](whatif_{r.slug}.png)", "",
               f"![rank agreement conditioned and unconditioned](rank_agreement_{r.slug}.png)", ""]
    return md


def _cv_section(r: RunOutputs) -> list[str]:
    c = r.cv_parameters
    steps = {s: i for s, i in ((1.0, 9), (2.0, 19), (3.0, 29)) if i < len(c["sigma_lon_m"])}
    return [f"## Constant-velocity parameters: {r.label}", "",
            "| horizon (s) | " + " | ".join(f"{s:g}" for s in steps) + " |", "|---|" + "---|" * len(steps),
            "| spread along the heading (m) | "
            + " | ".join(f"{c['sigma_lon_m'][i]:.2f}" for i in steps.values()) + " |",
            "| spread across it (m) | " + " | ".join(f"{c['sigma_lat_m'][i]:.2f}" for i in steps.values()) + " |", ""]


def _shards_section(r: RunOutputs, out: Path) -> list[str]:
    """generate's output: one row per shard, and where each shard's agents were on its own map."""
    rows = ["| shard | layout | minutes | vehicles | pedestrians and bicycles | rows | teleports |",
            "|---|---|---|---|---|---|---|"]
    for shard in r.shards:
        m = json.loads((shard / "manifest.json").read_text())
        c = m.get("counts", {})
        name = shard.relative_to(r.path) if shard != r.path else shard.name
        rows.append(f"| {name} | {m.get('layout', 'recording')} "
                    f"| {m.get('minutes')} | {c.get('vehicle_tracks', '')} | {c.get('pedestrian_tracks', '')} | "
                    f"{c.get('vehicle_rows', 0) + c.get('pedestrian_rows', 0) or ''} | {m.get('teleports', '')} |")
    md = [f"## Synthetic data: {r.label}", "", f"{len(r.shards)} shards.", "", *rows, ""]
    drawn = [s for s in r.shards if (s / "map.osm").is_file() and list(s.glob("vehicle_tracks_*.csv"))]
    firsts, further, scenarios = [], [], set()
    for s in drawn:              # one shard of each scenario first, then further seeds
        (further if s.parent in scenarios else firsts).append(s)
        scenarios.add(s.parent)
    drawn = firsts + further
    if drawn:
        panels = [(str(s.relative_to(r.path)) if s != r.path else s.name, load_interaction(s), s / "map.osm")
                  for s in drawn[:plots.SHARD_PANELS]]
        plots.plot_shards_on_maps(panels, out / f"shard_{r.slug}.png")
        md += [f"![where each shard's agents were](shard_{r.slug}.png)", ""]
    return md


def _seeds(c: dict, key: str, single: str) -> str:
    """A calibration's pooled seeds ('seeds 0-1'); files written before seeds were pooled
    name one ('seed 0')."""
    if key in c:
        return seed_names(c[key])
    return f"seed {c.get(single, c.get('plan', {}).get(single, '?'))}"


def _calibration_section(r: RunOutputs, out: Path) -> list[str]:
    c = r.calibration
    md = [f"## Calibration: {c.get('scenario', r.label)}", "",
          f"Realism score {c['uncalibrated_score']:.2f} uncalibrated -> {c['score']:.2f} calibrated "
          f"({_seeds(c, 'search_seeds', 'seed')})"
          + (f"; held-out {_seeds(c, 'held_out_seeds', 'held_out_seed')}: {c['held_out_uncalibrated_score']:.2f} -> "
             f"{c['held_out_score']:.2f}" if "held_out_score" in c else "") + ".", ""]
    if c["trials"]:
        plots.plot_calibration(c["trials"], c["uncalibrated_score"], out / f"calibration_{r.slug}.png")
        md += [f"![calibration trials](calibration_{r.slug}.png)", ""]
    default = c["trials"][0]["params"] if c["trials"] else {}
    chosen = c["behaviour"] | {"rate_scale": c["rate_scale"]}
    md += ["| parameter | default | calibrated |", "|---|---|---|"]
    md += [f"| {k} | {_fmt(default.get(k, ''))} | {_fmt(v)} |" for k, v in chosen.items()]
    return md + [""]


def _fmt(v) -> str:
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _offline_scenes_section(r: RunOutputs, out: Path) -> list[str]:
    """Chosen moments of an evaluate run, drawn on the recording's own lanelet2 map."""
    meta = read_prediction_metadata(r.offline_predictions)
    names = predictor_names(r.offline_predictions)
    if not names or "data" not in meta:
        return []
    arrays = {n: read_predictions(r.offline_predictions, n) for n in names}
    name = next((n for n, a in arrays.items() if a.weights.shape[1] > 1), names[0])
    preds = arrays[name]
    maps = meta.get("maps", {})
    scene = next((s for s in dict.fromkeys(preds.scene) if s in maps), preds.scene[0])
    tracks, _ = load_spec(parse_spec(meta["data"]))
    tracks = tracks[tracks["scene"] == scene]
    road = partial(draw_lanelet2_map, osm_file=Path(maps[scene])) if scene in maps else None
    plot_scenes(tracks, preds.subset(preds.scene == scene), name, out / f"scenes_{r.slug}.png",
                meta["history_frames"], road=road)
    where = f"on its map `{Path(maps[scene]).name}`" if scene in maps else "(no map found for it)"
    return [f"## Chosen moments: {r.label}", "", f"Recording `{scene}` {where}.", "",
            f"![scenes](scenes_{r.slug}.png)", ""]


def _online_section(r: RunOutputs, out: Path) -> list[str]:
    run = r.online["run"]
    md = [f"## Online co-simulation: {run['scenario']}, seed {run['seed']}", "",
          f"{run['minutes']:.1f} simulated minutes, predictions every {run['predict_every_s']:.1f} s, "
          f"{run['history_frames'] * FRAME_DT_S:.1f} s observed and "
          f"{run['future_frames'] * FRAME_DT_S:.1f} s predicted. "
          "Predictors are scored on the same instances.", ""]
    plots.plot_timeline(r.online, out / f"timeline_{r.slug}.png")
    md += [f"![online timeline](timeline_{r.slug}.png)", "", "Per target agent type:", "",
           agent_type_table(r.online), "",
           "*Censored*: predictions whose target left the network (or was teleported) before its horizon "
           "ended. Their realised steps count in predRMS and NLL; they are left out of minADE, minFDE, MR "
           "and brier-minFDE, which need the whole future.", ""]
    preds_file = r.path / "predictions.parquet"
    tracks = r.tracks()
    road = partial(draw_sumo_network, net_file=r.network) if r.network else None
    multi = [n for n, m in r.online["predictors"].items() if m["K"] > 1] or list(r.online["predictors"])
    for name in multi[:1]:
        preds = read_predictions(preds_file, name)
        plot_scenes(tracks, preds, name, out / f"scenes_{r.slug}.png", run["history_frames"], road=road)
        md += ["### Chosen moments", "", f"![scenes](scenes_{r.slug}.png)", ""]
        if not np.allclose(preds.weights_s, preds.weights_n):
            k, rms, nll = kn_sweep(preds, tracks, run["future_frames"])
            model_k_n = read_prediction_metadata(preds_file).get("predictors", {}).get(name, {}).get("k_n")
            plots.plot_kn_tradeoff(k, rms, nll, run["future_frames"] * FRAME_DT_S, out / f"kn_tradeoff_{r.slug}.png",
                                   name, model_k_n)
            md += ["### The k_n trade-off", "", f"![k_n trade-off](kn_tradeoff_{r.slug}.png)", "",
                   "| k_n | " + " | ".join(f"{v:.1f}" for v in k) + " |", "|---|" + "---|" * len(k),
                   "| predRMS@last (m) | " + " | ".join(f"{v:.2f}" for v in rms) + " |",
                   "| NLL@last (ln m^-2) | " + " | ".join(f"{v:.2f}" for v in nll) + " |", ""]
    if "conflicts" in r.online and (r.path / "conflicts.parquet").is_file():
        md += _conflicts_section(r, out)
    return md


def _conflicts_section(r: RunOutputs, out: Path) -> list[str]:
    """Reliability diagram, ROC curve and a table of the conflict scores per type."""
    block = r.online["conflicts"]
    pairs = pd.read_parquet(r.path / "conflicts.parquet")
    plots.plot_conflict_scores(block, pairs, out / f"conflicts_{r.slug}.png")

    rows = conflict_table(block).splitlines()
    scene = []
    multi = [n for n, m in r.online["predictors"].items() if m["K"] > 1] or list(r.online["predictors"])
    risky = pairs[pairs["predictor"] == multi[0]].sort_values("probability", ascending=False).head(1)
    if not risky.empty:
        top = risky.iloc[0]
        road = partial(draw_sumo_network, net_file=r.network) if r.network else None
        plot_risky_pair(r.tracks(), read_predictions(r.path / "predictions.parquet", multi[0]), multi[0],
                        out / f"risky_pair_{r.slug}.png", r.online["run"]["history_frames"], int(top["frame"]),
                        (str(top["track_a"]), str(top["track_b"])), float(top["probability"]),
                        float(top["realised_min_distance_m"]), road=road)
        scene = [f"![the riskiest predicted pair](risky_pair_{r.slug}.png)", ""]
    ssm = next((c["ssm"]["thresholds"] for c in block.values() if isinstance(c, dict) and "ssm" in c), None)
    against = (f" The SUMO SSM device rows score the same probabilities against the device's conflicts "
               f"(TTC < {ssm['TTC']} s, DRAC > {ssm['DRAC']} m/s², PET < {ssm['PET']} s within the horizon)."
               if ssm else "")
    intervals = (" Brackets: 95 % intervals over simulated minutes (whole minutes of pairs resampled). Over a few "
                 "minutes and a handful of realised conflicts they understate the uncertainty: pool many seeds "
                 "(`study --conflicts`) before resting on a score."
                 if any(isinstance(c, dict) and c.get("ci95") for c in block.values()) else "")
    return ["### Conflict risk", "", f"Conflict: {block.get('definition', '')}.{against}{intervals}", "",
            f"![conflict reliability and ROC](conflicts_{r.slug}.png)", "", *rows, "", *scene]
