"""The conflict experiment: a `study --conflicts` of each scenario, grown by a batch of seeds
at a time until it holds a target number of realised conflicts (footprints within the
margin), or the seeds it may use run out. A scenario whose conflicts are rarer goes on
alone once the others have enough.

Every round is the same study with more seeds (cosim.study.differs_only_in_seeds), so its
runs go in parallel as a study's do, and an interrupted experiment resumes where it
stopped: the runs done are kept and each round's counts are read from them. The scores,
with their 95 % intervals over seeds x minutes, are each scenario's study's; the
experiment adds how many realised conflicts each scenario reached.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from cosim.study import StudyPlan, aggregate, check_plan, run_folder, run_study
from dipa.errors import UserInputError
from dipa.eval.conflict_scoring import CONFLICT_DEFINITION
from dipa.io.atomic import write_json_atomic

RESULT_FILE = "conflict_experiment.json"


def realised_conflicts(metrics: dict, scenarios: tuple[str, ...]) -> dict[str, int]:
    """Per scenario, the realised conflicts of a study's metrics (cosim.study.aggregate):
    the fewest any predictor scored, since every predictor scores the same pairs."""
    counts = {}
    for scenario in scenarios:
        block = (metrics["groups"].get(scenario) or {}).get("conflicts") or {}
        scored = [c["n_realised"] for c in block.values() if isinstance(c, dict) and "n_realised" in c]
        counts[scenario] = min(scored) if scored else 0
    return counts


def run_conflict_experiment(plan: StudyPlan, out: Path, target: int, batch: int = 8,
                            workers: int = 1, backend: str = "process", overwrite: bool = False, threads: int = 1,
                            seed: int = 0, on_round: Callable[[dict], None] | None = None) -> tuple[dict, dict]:
    """Run `plan` (its seeds: all the experiment may use, in order; conflicts scored) as one
    study per scenario in OUT/SCENARIO/, `batch` more seeds per round for each scenario
    still short of `target` realised conflicts; returns the experiment's result (also in
    OUT/conflict_experiment.json) and each scenario's study metrics of the seeds it used.
    `on_round` gets each round's entry of result["rounds"]."""
    for option, value in (("--target", target), ("--batch", batch)):
        if value < 1:
            raise UserInputError(f"{option} {value}: must be at least 1")
    studies = {s: replace(plan, scenarios=(s,), conflicts=True) for s in plan.scenarios}
    for scenario, study in studies.items():
        check_plan(out / scenario, replace(study, seeds=study.seeds[:batch]), overwrite)
        if overwrite:
            for _, s in study.runs():
                shutil.rmtree(run_folder(out / scenario, scenario, s), ignore_errors=True)
    used = dict.fromkeys(studies, ())
    counts = dict.fromkeys(studies, 0)
    metrics: dict[str, dict] = {}
    rounds: list[dict] = []
    for start in range(0, len(plan.seeds), batch):
        short = [s for s in studies if counts[s] < target]
        if not short:
            break
        failed = []
        for scenario in short:
            used[scenario] = plan.seeds[:start + batch]
            study = replace(studies[scenario], seeds=used[scenario])
            failed += run_study(study, out / scenario, workers, backend, False, threads)
            metrics[scenario] = aggregate(out / scenario, study, seed)
            counts[scenario] = realised_conflicts(metrics[scenario], (scenario,))[scenario]
        rounds.append({"seeds": {s: len(v) for s, v in used.items()}, "realised": dict(counts),
                       "failed": [str(f) for f in failed]})
        if on_round is not None:
            on_round(rounds[-1])
        if failed:
            break
    result = {"target": target, "batch": batch, "seeds_allowed": list(plan.seeds),
              "seeds_used": {s: list(v) for s, v in used.items()}, "realised": counts,
              "reached": {s: c >= target for s, c in counts.items()}, "definition": CONFLICT_DEFINITION,
              "rounds": rounds, "scores": {s: m["groups"][s].get("conflicts") for s, m in metrics.items()
                                           if s in m["groups"]}}
    write_json_atomic(out / RESULT_FILE, result)
    return result, metrics
