"""Calibrate a scenario's driver behaviour and demand against a real recording.

A seeded optuna (TPE) search over `DriverBehaviour` and the rate scale minimises the
realism score (dipa.eval.realism) of a short simulation against the real tracks. Every trial
simulates the same seed, so trials differ only by their parameters; the best one is then
scored again on a held-out seed. Trials are appended to a JSON log as they finish, and a
rerun with the same log resumes the search where it stopped.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import optuna
import pandas as pd

from cosim.simulation import SumoSimulation, scratch_prefix
from dipa.eval.realism import TrafficProfile, compare, profile
from dipa.io.atomic import write_json_atomic
from sumo_scenarios.demand import CAR_FOLLOW_MODELS, DriverBehaviour

# (low, high) of each searched parameter; rate_scale multiplies the scenario's demand.
SEARCH_SPACE: dict[str, tuple[float, float]] = {
    "speed_factor": (0.4, 1.2), "car_accel_mps2": (1.0, 3.5), "car_decel_mps2": (2.5, 6.0), "tau_s": (0.6, 2.0),
    "sigma": (0.0, 1.0), "impatience": (0.0, 1.0), "timegap_minor_s": (0.3, 2.5), "rate_scale": (0.3, 2.0),
}


@dataclass(frozen=True)
class CalibrationPlan:
    scenario: str
    trials: int
    minutes: float = 3.0
    seed: int = 0                   # the search simulates this seed, the held-out check seed + 1
    view_radius_m: float | None = 55.0
    warmup_s: float = 60.0


def simulate_tracks(plan: CalibrationPlan, behaviour: DriverBehaviour, rate_scale: float, seed: int) -> pd.DataFrame:
    with tempfile.TemporaryDirectory(prefix=scratch_prefix("calib")) as work:
        with SumoSimulation(plan.scenario, plan.minutes, warmup_s=plan.warmup_s, rate_scale=rate_scale,
                            workdir=Path(work), behaviour=behaviour, view_radius_m=plan.view_radius_m) as sim:
            sim.reset(seed)
            return sim.run()


def score(plan: CalibrationPlan, real: TrafficProfile, behaviour: DriverBehaviour, rate_scale: float,
          seed: int) -> dict:
    tracks = simulate_tracks(plan, behaviour, rate_scale, seed)
    if tracks.empty:
        return {"score": float("inf"), "quantities": {}}
    return compare(real, tracks)


def _params_to_settings(params: dict) -> tuple[DriverBehaviour, float]:
    p = dict(params)
    rate = float(p.pop("rate_scale"))
    return DriverBehaviour(**p), rate


def calibrate(plan: CalibrationPlan, real_tracks: pd.DataFrame, log_path: Path,
              on_trial: Callable[[int, float, float], None] | None = None) -> dict:
    """Run (or resume) the search; returns the calibration file's content. `on_trial(n,
    score, best)` is called after each trial (progress)."""
    real = profile(real_tracks)   # the real side is the same for every trial
    sampler = optuna.samplers.TPESampler(seed=plan.seed)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    distributions = {k: optuna.distributions.FloatDistribution(lo, hi) for k, (lo, hi) in SEARCH_SPACE.items()}
    distributions["car_follow_model"] = optuna.distributions.CategoricalDistribution(CAR_FOLLOW_MODELS)
    def setting(p: dict) -> dict:  # what a resumed search must share; more trials just continue it
        return {k: v for k, v in p.items() if k != "trials"}

    log = json.loads(log_path.read_text()) if log_path.is_file() else {"plan": asdict(plan), "trials": []}
    if setting(log["plan"]) != setting(asdict(plan)):
        raise ValueError(f"{log_path} holds a search with another plan ({log['plan']}); use another --out")
    log["plan"] = asdict(plan)
    if not log["trials"]:
        # the uncalibrated defaults are trial 0: the search starts from SUMO's own behaviour
        default = {**{k: getattr(DriverBehaviour(), k) for k in SEARCH_SPACE if k != "rate_scale"},
                   "rate_scale": 1.0, "car_follow_model": DriverBehaviour().car_follow_model}
        study.enqueue_trial(default)
    for t in log["trials"]:
        study.add_trial(optuna.trial.create_trial(params=t["params"], distributions=distributions, value=t["score"]))
    # completed trials only: the enqueued default waits in study.trials until it is asked for
    while len(log["trials"]) < plan.trials:
        trial = study.ask(distributions)
        behaviour, rate = _params_to_settings(trial.params)
        value = score(plan, real, behaviour, rate, plan.seed)["score"]
        study.tell(trial, value)
        log["trials"].append({"params": trial.params, "score": value})
        write_json_atomic(log_path, log)
        if on_trial:
            on_trial(len(study.trials), value, study.best_value)
    best_behaviour, best_rate = _params_to_settings(study.best_params)
    baseline = log["trials"][0]["score"]
    held_out = score(plan, real, best_behaviour, best_rate, plan.seed + 1)
    held_out_default = score(plan, real, DriverBehaviour(), 1.0, plan.seed + 1)
    return {"scenario": plan.scenario, "behaviour": asdict(best_behaviour), "rate_scale": best_rate,
            "view_radius_m": plan.view_radius_m, "score": study.best_value, "uncalibrated_score": baseline,
            "held_out_seed": plan.seed + 1, "held_out_score": held_out["score"],
            "held_out_uncalibrated_score": held_out_default["score"], "trials": len(log["trials"]),
            "plan": asdict(plan),
            "held_out_quantities": {k: q["normalised"] for k, q in held_out.get("quantities", {}).items()}}

