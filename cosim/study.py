"""Studies: `simulate` runs of the same predictors over scenarios x seeds, in parallel,
resumable, pooled into one set of metrics with cluster-bootstrap intervals and paired
differences (per scenario and over all of them).

Each run is a `dipa-sumo simulate` in a process of its own (libsumo holds one simulation
per process), writing its usual folder under OUT/runs/. A run whose online_metrics.json
exists and did not stop early is done; a rerun of the same study does the rest, and the
same study over more seeds runs only the new seeds' runs. The runs'
cluster sums (one cluster per simulated minute of a seed) are pooled: clusters are named
scenario/seedS/minute, and the pooled intervals resample seeds x minutes within each
scenario, so that every resample keeps each scenario's share.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cosim.pool import run_tasks
from dipa.errors import UserInputError
from dipa.eval.conflict_scoring import CONFLICT_DEFINITION, summarise_conflicts
from dipa.eval.intervals import CLUSTER_RULE, ONLINE_CLUSTER_S
from dipa.eval.summary import ClusterSums, MetricsSummary, paired_differences, summary_of
from dipa.io.atomic import write_json_atomic
from dipa.io.cluster_sums import CLUSTER_SUMS_FILE, read_cluster_sums
from dipa.runtime.progress import ProgressBar

PLAN_FILE = "study_plan.json"
METRICS_FILE = "study_metrics.json"


@dataclass(frozen=True)
class StudyPlan:
    """What a study runs: every scenario x seed, `minutes` recorded after `warmup_s`, each
    predictor (--predictor values, LABEL=SPEC allowed) on the same instances."""

    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    minutes: float
    predictors: tuple[str, ...]
    warmup_s: float = 60.0
    predict_every_s: float = 1.0
    fit: str | None = None
    conflicts: bool = False       # score conflict risk too (simulate --conflicts), pooled the same way

    def runs(self) -> list[tuple[str, int]]:
        return [(scenario, seed) for scenario in self.scenarios for seed in self.seeds]

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class _Run:
    command: list[str]
    folder: Path


def run_folder(out: Path, scenario: str, seed: int) -> Path:
    return out / "runs" / f"{scenario}_seed{seed}"


def is_done(folder: Path) -> bool:
    """A run that wrote its metrics and ran to its end."""
    metrics = folder / "online_metrics.json"
    if not metrics.is_file() or not (folder / CLUSTER_SUMS_FILE).is_file():
        return False
    try:
        return json.loads(metrics.read_text())["run"].get("stopped_early") is None
    except (ValueError, KeyError, TypeError):
        return False


def differs_only_in_seeds(earlier: object, plan: StudyPlan) -> bool:
    """Whether `plan` is the `earlier` one (as recorded) over other seeds: the runs of seeds
    in both are the same runs, so the study keeps them and runs only the others."""
    now = plan.to_json()
    return (isinstance(earlier, dict) and set(earlier) == set(now)
            and all(earlier[k] == v for k, v in now.items() if k != "seeds"))


def check_plan(out: Path, plan: StudyPlan, overwrite: bool) -> None:
    """Refuse to mix two plans in one folder (unless `overwrite`; a plan over other
    seeds is the same study, grown or cut), then record this one."""
    path = out / PLAN_FILE
    if path.is_file() and not overwrite:
        try:
            earlier = json.loads(path.read_text())
        except ValueError:
            earlier = None
        if earlier != plan.to_json() and not differs_only_in_seeds(earlier, plan):
            raise UserInputError(f"{out} holds a study of another plan ({path}); use another --out, or --overwrite "
                                 "to run this plan there from the start")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, plan.to_json())


def _simulate(run: _Run) -> tuple[Path, int]:
    """One run, its output in its folder's log; (folder, exit status)."""
    run.folder.mkdir(parents=True, exist_ok=True)
    with open(run.folder / "simulate.log", "w") as log:
        return run.folder, subprocess.run(run.command, stdout=log, stderr=subprocess.STDOUT).returncode


def run_study(plan: StudyPlan, out: Path, workers: int = 1, backend: str = "process", overwrite: bool = False,
              threads: int = 1) -> list[Path]:
    """Run every run of `plan` not yet done (every run with `overwrite`), `workers` at a
    time; returns the folders that failed (their simulate.log says why)."""
    check_plan(out, plan, overwrite)
    todo = []
    for scenario, seed in plan.runs():
        folder = run_folder(out, scenario, seed)
        if overwrite or not is_done(folder):
            command = [sys.executable, "-m", "dipa_sumo.cli", "simulate", "--scenario", scenario, "--seed", str(seed),
                       "--minutes", f"{plan.minutes:g}", "--warmup", f"{plan.warmup_s:g}",
                       "--predict-every", f"{plan.predict_every_s:g}", "--out", str(folder), "--overwrite",
                       "--threads", str(threads), "--force"]
            command += [a for p in plan.predictors for a in ("--predictor", p)]
            command += ["--fit", plan.fit] if plan.fit else []
            command += ["--conflicts"] if plan.conflicts else []
            # parallel runs each keep to one process: a prediction worker beside each would
            # put two processes on every core
            command += ["--in-process"] if workers > 1 else []
            todo.append(_Run(command, folder))
    bar = ProgressBar(total=len(todo), desc="study runs", unit="run", disable=None)
    failed = []

    def done(result: tuple[Path, int]) -> None:
        bar.update()
        if result[1] != 0:
            failed.append(result[0])

    run_tasks(_simulate, todo, backend="sequential" if workers == 1 else backend, workers=workers, on_result=done)
    bar.close()
    return failed


@dataclass(frozen=True)
class _RunResults:
    """What aggregation reads of one done run, once: its cluster sums and K per predictor
    (clusters named scenario/seedS/minute) and its conflict pairs (None without)."""

    scenario: str
    sums: dict[str, tuple[ClusterSums, int]]
    pairs: pd.DataFrame | None


def _read_done_runs(out: Path, plan: StudyPlan) -> list[_RunResults]:
    runs = []
    for scenario, seed in plan.runs():
        folder = run_folder(out, scenario, seed)
        if not is_done(folder):
            continue
        prefix = f"{scenario}/seed{seed}/"
        pairs = None
        if plan.conflicts and (folder / "conflicts.parquet").is_file():
            pairs = pd.read_parquet(folder / "conflicts.parquet")
            minute = (pairs["time_s"] // ONLINE_CLUSTER_S).astype(int)
            pairs = pairs.assign(cluster=[f"{prefix}min{m:04d}" for m in minute])
        runs.append(_RunResults(scenario, read_cluster_sums(folder / CLUSTER_SUMS_FILE, prefix), pairs))
    return runs


def pooled_sums(runs: list[_RunResults]) -> tuple[dict[str, ClusterSums], dict[str, int]]:
    """Every predictor's cluster sums over `runs`, and each predictor's K."""
    parts: dict[str, list[ClusterSums]] = {}
    k: dict[str, int] = {}
    for run in runs:
        for label, (sums, modes) in run.sums.items():
            parts.setdefault(label, []).append(sums)
            k[label] = modes
    return {label: ClusterSums.concat(p) for label, p in parts.items()}, k


def aggregate(out: Path, plan: StudyPlan, seed: int = 0) -> dict:
    """The study's metrics: per scenario and pooled, each predictor's summary (with 95 %
    intervals), the paired differences from the first predictor, and a ranking by minFDE;
    written to OUT/study_metrics.json."""
    done = _read_done_runs(out, plan)
    groups = {scenario: [r for r in done if r.scenario == scenario] for scenario in plan.scenarios} | {"pooled": done}
    result = {"plan": plan.to_json(), "cluster_rule": f"{CLUSTER_RULE['online']} (scenario x seed x minute)",
              "runs_done": len(done), "runs": len(plan.runs()), "groups": {}}
    for name, runs in groups.items():
        sums, k = pooled_sums(runs)
        if not sums:
            continue
        # pooled: each scenario keeps its share of the clusters in every resample
        strata = {label: np.array([key.split("/")[0] for key in s.keys]) for label, s in sums.items()}
        summaries = {label: summary_of(s, k[label], seed, strata[label]) for label, s in sums.items()}
        group = {"predictors": {label: s.to_json() for label, s in summaries.items()},
                 "ranking": ranking(summaries)}
        if len(sums) > 1:
            group["paired"] = paired_differences(sums, seed, next(iter(strata.values())))
        if plan.conflicts:
            group["conflicts"] = pooled_conflicts([r.pairs for r in runs if r.pairs is not None], seed)
        result["groups"][name] = group
    write_json_atomic(out / METRICS_FILE, result)
    return result


def study_pairs(out: Path, plan: StudyPlan) -> pd.DataFrame | None:
    """Every done run's conflict pairs (simulate's conflicts.parquet) with its `scenario`
    and bootstrap `cluster`; None without any."""
    parts = [r.pairs.assign(scenario=r.scenario) for r in _read_done_runs(out, plan) if r.pairs is not None]
    return pd.concat(parts, ignore_index=True) if parts else None


def pooled_conflicts(parts: list[pd.DataFrame], seed: int = 0) -> dict:
    """The conflict scores of runs' pairs pooled, with intervals over their `cluster`s
    (scenario/seedS/minute) resampled within each scenario, and against SUMO's SSM device
    where the runs have it."""
    if not parts:
        return {}
    pairs = pd.concat(parts, ignore_index=True)

    def clusters(g: pd.DataFrame) -> np.ndarray:
        return g["cluster"].to_numpy()

    block = summarise_conflicts(pairs, clusters=clusters, seed=seed, stratified=True)
    if "ssm_conflict" in pairs:
        against = summarise_conflicts(pairs.assign(realised=pairs["ssm_conflict"]), clusters=clusters, seed=seed,
                                      stratified=True)
        for name, c in block.items():
            c["ssm"] = against[name]
    return block | {"definition": CONFLICT_DEFINITION}


def ranking(summaries: dict[str, MetricsSummary]) -> list[dict]:
    """Predictors from the lowest minFDE up, each with its value and 95 % interval."""
    rows = [{"predictor": label, "minFDE": s.min_fde, "ci95": (s.ci95 or {}).get("minFDE")}
            for label, s in summaries.items()]
    return sorted(rows, key=lambda r: float("inf") if r["minFDE"] is None else r["minFDE"])
