"""study.md and its figures from a study's metrics (cosim.study.aggregate)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from analysis import plots
from analysis.tables import conflict_table
from dipa.eval.summary import MetricsSummary, format_paired, format_table
from dipa.io.atomic import write_text_atomic


def write_study_report(metrics: dict, out: Path, pairs: pd.DataFrame | None = None) -> Path:
    """OUT/study.md: the plan, then per scenario and pooled the table with intervals, the
    paired differences and metrics against horizon with bands; the ranking figure; with the
    runs' conflict `pairs` (cosim.study.study_pairs), each group's reliability and ROC."""
    plan = metrics["plan"]
    md = ["# Study", "",
          f"{len(plan['predictors'])} predictors x {len(plan['scenarios'])} scenarios x {len(plan['seeds'])} seeds "
          f"(seeds {', '.join(map(str, plan['seeds']))}), {plan['minutes']:g} simulated minutes per run after "
          f"{plan['warmup_s']:g} s of warm-up, a prediction every {plan['predict_every_s']:g} s; "
          f"{metrics['runs_done']} of {metrics['runs']} runs done. Intervals: 95 % cluster bootstrap over "
          f"{metrics['cluster_rule']}.", ""]
    groups = metrics["groups"]
    if not groups:
        write_text_atomic(out / "study.md", "\n".join(md + ["No run is done yet.", ""]))
        return out / "study.md"
    plots.plot_ranking(groups, out / "study_ranking.png")
    md += ["## Ranking by minFDE", "", "![ranking](study_ranking.png)", ""]
    for name, group in groups.items():
        slug = name.replace("/", "--")
        summaries = {label: MetricsSummary.from_json(m) for label, m in group["predictors"].items()}
        plots.plot_horizon(group["predictors"], out / f"study_horizon_{slug}.png",
                           f"{name}: metrics against horizon, 95 % intervals")
        md += [f"## {'All scenarios pooled' if name == 'pooled' else name}", "",
               f"{next(iter(summaries.values())).n_clusters} clusters.", "", format_table(summaries), ""]
        if "paired" in group:
            md += ["```", format_paired(group["paired"]), "```", ""]
        md += [f"![metrics against horizon](study_horizon_{slug}.png)", ""]
        if group.get("conflicts"):
            md += [f"Conflict risk, {name}: " + group["conflicts"]["definition"] + ".", "",
                   conflict_table(group["conflicts"]), ""]
            if pairs is not None:
                plots.plot_conflict_scores(group["conflicts"], pairs if name == "pooled"
                                           else pairs[pairs["scenario"] == name], out / f"study_conflicts_{slug}.png")
                md += [f"![conflict reliability and ROC, {name}](study_conflicts_{slug}.png)", ""]
    write_text_atomic(out / "study.md", "\n".join(md))
    return out / "study.md"


def write_conflict_experiment_report(result: dict, out: Path) -> Path:
    """OUT/conflicts.md from a conflict experiment's result (cosim.conflict_experiment): per
    scenario the seeds used, the realised conflicts against the target, the scores' table
    with intervals and counts, and its study's reliability and ROC figure."""
    md = ["# Conflict risk", "", f"Realised conflict: {result['definition']}. Target: {result['target']} realised "
          "conflicts per scenario. Intervals: 95 % cluster bootstrap over simulated minutes of each seed.", ""]
    for scenario, scores in result["scores"].items():
        seeds = result["seeds_used"][scenario]
        reached = "reached" if result["reached"][scenario] else "not reached"
        md += [f"## {scenario}", "", f"The first {len(seeds)} seeds given (from {seeds[0]} to {seeds[-1]}); "
               f"{result['realised'][scenario]} realised conflicts, target {reached}.", ""]
        if scores:
            md += [conflict_table(scores), "",
                   f"![conflict reliability and ROC]({scenario}/study_conflicts_{scenario}.png)", ""]
    write_text_atomic(out / "conflicts.md", "\n".join(md))
    return out / "conflicts.md"
