"""Faults in each writing phase of generate, simulate, train, evaluate and report: SIGINT,
SIGTERM and SIGKILL to the command alone and to its whole process group, and a file-size
limit. After each: the command said what happened in one line (or nothing, when killed),
no process of it is left, nothing half-written is trusted, and a rerun succeeds and leaves
no temporary, staging folder or lock behind."""

from __future__ import annotations

import json
import signal
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

from dipa.runtime.cpu import usable_cores
from tests.faults.harness import (
    EXIT_STATUS,
    appears,
    command,
    fault_with_signal,
    leftovers,
    one_line_or_none,
    run,
    survivors,
)

pytestmark = [pytest.mark.integration, pytest.mark.slow]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> dict:
    """A shared cache, a generated shard to train and evaluate on, and a simulate run to
    report on; each command below runs against these."""
    root = tmp_path_factory.mktemp("faults")
    env = {"DIPA_SUMO_CACHE": str(root / "cache"), "DIPA_SUMO_SCENARIOS": str(root / "scenarios")}
    done = run(command("generate", "--scenario", "junction_priority", "--seeds", "0", "--minutes", "2",
                       "--warmup", "30", "--out", str(root / "data")), env)
    assert done.returncode == 0, done.stderr
    done = run(command("simulate", "--scenario", "t_junction", "--predictor", "cv", "--predictor", "dipa",
                       "--minutes", "1", "--warmup", "20", "--out", str(root / "sim")), env)
    assert done.returncode == 0, done.stderr
    data = f"sumo:{root / 'data'}"
    warm = run(command("evaluate", "--predictor", "cv", "--data", data), env)     # the instance cache filled
    assert warm.returncode == 0, warm.stderr
    return {"root": root, "env": env, "data": data, "sim": root / "sim"}


@dataclass(frozen=True)
class Phase:
    """A command's faulted form and its rerun, in output folder `out` (what `ready(out)`
    watches to know the command is in its writing phase), the check that a faulted run
    stopped where it was (`stopped`: it did not go on to finish its work first) and the check
    of a finished output."""

    faulted: Callable[[dict, Path], list[str]]
    ready: Callable[[Path], Callable[[], bool]]
    rerun: Callable[[dict, Path], list[str]]
    finished: Callable[[Path], None]
    stopped: Callable[[Path], bool]


def _generate(w: dict, out: Path) -> list[str]:
    return command("generate", "--scenario", "t_junction", "--seeds", "0-5", "--minutes", "1", "--warmup", "10",
                   "--workers", "2", "--out", str(out))


def _generate_finished(out: Path) -> None:
    from dipa.data.specs import load_spec, parse_spec

    assert sorted(p.name for p in (out / "t_junction").iterdir()) == [f"seed_{s:04d}" for s in range(6)]
    tracks, _ = load_spec(parse_spec(f"sumo:{out}"))
    assert tracks["scene"].nunique() == 6


def _complete_shards(out: Path) -> int:
    return len(list(out.glob("t_junction/seed_*/manifest.json")))


def _simulate(w: dict, out: Path) -> list[str]:
    return command("simulate", "--scenario", "t_junction", "--predictor", "cv", "--minutes", "30", "--force",
                   "--warmup", "10", "--out", str(out))


def _simulate_rerun(w: dict, out: Path) -> list[str]:
    return command("simulate", "--scenario", "t_junction", "--predictor", "cv", "--minutes", "0.5", "--warmup", "10",
                   "--out", str(out), "--overwrite")


def _simulate_finished(out: Path) -> None:
    from dipa.io.prediction_file import read_predictions

    metrics = json.loads((out / "online_metrics.json").read_text())
    assert metrics["run"]["stopped_early"] is None and metrics["predictors"]["cv"]["n_instances"] > 0
    assert len(read_predictions(out / "predictions.parquet", "cv").frame) > 0


def _train(w: dict, out: Path) -> list[str]:
    return command("train", "--data", w["data"] + "?split=train", "--val", w["data"] + "?split=val", "--epochs", "3",
                   "--steps-per-epoch", "25", "--hidden", "8", "--threads", "1", "--out", str(out))


def _train_finished(out: Path) -> None:
    from dipa.model.checkpoint import load_model

    assert len(json.loads((out / "history.json").read_text())["epochs"]) == 3
    load_model(out / "best.pt")
    load_model(out / "last.pt")


def _evaluate(w: dict, out: Path) -> list[str]:
    return command("evaluate", "--predictor", "cv", "--predictor", "dipa", "--data", w["data"], "--conflicts",
                   "--threads", "1", "--out", str(out / "metrics.json"))


def _evaluate_finished(out: Path) -> None:
    from dipa.io.prediction_file import predictor_names

    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["predictors"]) == {"cv", "dipa"} and "conflicts" in metrics and "paired" in metrics
    assert predictor_names(out / "metrics.predictions.parquet") == ["cv", "dipa"]


def _report(w: dict, out: Path) -> list[str]:
    return command("report", str(w["sim"]), "--out", str(out))


def _report_finished(out: Path) -> None:
    text = (out / "report.md").read_text()
    assert all((out / png).is_file() for png in ("metrics_vs_horizon.png", "timeline_sim.png") if f"]({png})" in text)


def _simulate_ready(out: Path) -> Callable[[], bool]:
    """simulate holds its folder's lock and has forked its prediction worker."""
    def ready() -> bool:
        lock = out / ".dipa-sumo.lock"
        try:
            pid = int(lock.read_text())
        except (OSError, ValueError):
            return False
        children = Path(f"/proc/{pid}/task/{pid}/children")
        return children.exists() and bool(children.read_text().split())
    return ready


PHASES = {
    # the first shard being written by a worker (two workers, six shards)
    "generate": Phase(_generate, lambda out: appears("t_junction/.seed_*.partial-*", out), _generate,
                      _generate_finished, lambda out: _complete_shards(out) <= 3),
    # stepping SUMO with its prediction worker forked beside it
    "simulate": Phase(_simulate, _simulate_ready, _simulate_rerun, _simulate_finished,
                      lambda out: not (out / "online_metrics.json").exists() or json.loads(
                          (out / "online_metrics.json").read_text())["run"]["stopped_early"] is not None),
    # after the first epoch's checkpoints, during the second
    "train": Phase(_train, lambda out: appears("history.json", out), _train, _train_finished,
                   lambda out: len(json.loads((out / "history.json").read_text())["epochs"]) < 3),
    # predicting and scoring conflicts, with the output's lock held
    "evaluate": Phase(_evaluate, lambda out: appears(".metrics.json.lock", out), _evaluate, _evaluate_finished,
                      lambda out: not (out / "metrics.json").exists()),
    # drawing the figures into the report's staging folder
    "report": Phase(_report, lambda out: appears(".report.partial-*/*.png", out), _report, _report_finished,
                    lambda out: not (out / "report.md").exists()),
}
SIGNALS = [signal.SIGINT, signal.SIGTERM, signal.SIGKILL]


@pytest.mark.skipif(usable_cores() < 2, reason="simulate forks its prediction worker only on two cores or more")
@pytest.mark.parametrize("group", [False, True], ids=["to-the-command", "to-its-group"])
@pytest.mark.parametrize("sig", SIGNALS, ids=[s.name for s in SIGNALS])
@pytest.mark.parametrize("name", list(PHASES))
def test_a_signal_in_the_writing_phase_leaves_nothing_a_rerun_trusts(workspace, tmp_path, name, sig, group):
    phase = PHASES[name]
    out = tmp_path / name
    faulted = fault_with_signal(phase.faulted(workspace, out), phase.ready(out), sig, group, workspace["env"])
    assert faulted.returncode == EXIT_STATUS[sig], faulted.stderr
    assert one_line_or_none(faulted.stderr), faulted.stderr
    assert not survivors(faulted), f"processes outlived {name} after {sig.name}"
    assert phase.stopped(out), f"{name} went on with its work after {sig.name}"
    if sig != signal.SIGKILL:         # a graceful stop cleans up itself; a kill leaves it to the rerun
        assert not leftovers(out), leftovers(out)
    done = run(phase.rerun(workspace, out), workspace["env"])
    assert done.returncode == 0, done.stderr
    phase.finished(out)
    assert not leftovers(out), leftovers(out)


# A limit each command passes in its writing phase: shards' csv, the predictions and tracks
# of a run, a checkpoint, evaluate's predictions, a report's figures.
LIMITS = {"generate": 20_000, "simulate": 20_000, "train": 8_000, "evaluate": 20_000, "report": 20_000}


@pytest.mark.parametrize("name", list(PHASES))
def test_a_file_size_limit_is_one_line_and_a_rerun_succeeds(workspace, tmp_path, name):
    phase = PHASES[name]
    out = tmp_path / name
    args = phase.faulted(workspace, out) if name != "simulate" else _simulate_rerun(workspace, out)
    limited = run(args, workspace["env"], file_size_limit=LIMITS[name])
    assert limited.returncode == 2, limited.stderr
    assert "Traceback" not in limited.stderr and len(limited.stderr.strip().splitlines()) == 1, limited.stderr
    assert "File too large" in limited.stderr or "could not write" in limited.stderr, limited.stderr
    assert not leftovers(out), leftovers(out)
    done = run(phase.rerun(workspace, out), workspace["env"])
    assert done.returncode == 0, done.stderr
    phase.finished(out)
    assert not leftovers(out), leftovers(out)
