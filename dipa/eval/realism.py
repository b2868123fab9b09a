"""How close synthetic traffic moves to real traffic (docs/formats.md, "Realism").

Per quantity, the 1-Wasserstein distance between the real and the synthetic samples; the
summary score is the sum over quantities of distance / standard deviation of the real
quantity (0 for identical distributions; lower is more realistic). Kinematic checks say
whether exported motion is self-consistent at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from dipa.data.kinematics import footprint_overlaps, leader_headways, motion_quantities, post_encroachment_times


@dataclass(frozen=True)
class Quantity:
    name: str
    column: str
    unit: str
    absolute: bool = False   # compare magnitudes: the sign depends on the layout's turning direction


QUANTITIES: tuple[Quantity, ...] = (
    Quantity("speed", "speed_mps", "m/s"),
    Quantity("longitudinal acceleration", "lon_acc_mps2", "m/s^2"),
    Quantity("lateral acceleration", "lat_acc_mps2", "m/s^2", absolute=True),
    Quantity("jerk", "jerk_mps3", "m/s^3"),
    Quantity("yaw rate", "yaw_rate_radps", "rad/s", absolute=True),
    Quantity("gap to leader", "gap_m", "m"),
    Quantity("time headway to leader", "time_headway_s", "s"),
    Quantity("post-encroachment time", "pet_s", "s"),   # the accepted gap at entries and crossings
)


def wasserstein_1d(u: np.ndarray, v: np.ndarray) -> float:
    """1-Wasserstein distance between two 1-D samples [N], [M]: the area between their
    empirical CDFs (in the samples' unit)."""
    from scipy.stats import wasserstein_distance

    if len(u) == 0 or len(v) == 0:
        raise ValueError("wasserstein_1d needs two non-empty samples")
    return float(wasserstein_distance(np.asarray(u, float), np.asarray(v, float)))


@dataclass(frozen=True)
class TrafficProfile:
    """What realism needs of one side: each quantity's finite samples (vehicles only; one
    per row, one per vehicle pair for the post-encroachment time) and the kinematic checks.
    Computed once per track table, so a calibration reuses the real side's."""

    samples: dict[str, np.ndarray]
    checks: dict[str, float | int | None]


def profile(tracks: pd.DataFrame) -> TrafficProfile:
    motion = motion_quantities(tracks)
    table = pd.concat([motion, leader_headways(tracks)], axis=1)
    per_pair = {"pet_s": post_encroachment_times(tracks)}
    samples = {}
    for q in QUANTITIES:
        values = per_pair[q.column] if q.column in per_pair else table[q.column].to_numpy(float)
        values = values[np.isfinite(values)]
        samples[q.name] = np.abs(values) if q.absolute else values
    return TrafficProfile(samples, _kinematic_checks(motion, tracks))


def kinematic_checks(tracks: pd.DataFrame) -> dict[str, float | int | None]:
    """Self-consistency of the motion: speed from positions against recorded speed (99th
    percentile and max, m/s), lateral speed (m/s), frames where a standing vehicle slides
    sideways (speed < 0.1 m/s and lateral speed > 0.5 m/s), and overlapping footprints
    (shrunk by 10 %)."""
    return _kinematic_checks(motion_quantities(tracks), tracks)


def _kinematic_checks(m: pd.DataFrame, tracks: pd.DataFrame) -> dict[str, float | int | None]:
    err, lat = m["speed_error_mps"].dropna(), m["lateral_speed_mps"].dropna()
    sliding = (m["recorded_speed_mps"] < 0.1) & (m["lateral_speed_mps"] > 0.5)
    return {"speed_error_p99_mps": float(np.percentile(err, 99)) if len(err) else None,
            "speed_error_max_mps": float(err.max()) if len(err) else None,
            "lateral_speed_p99_mps": float(np.percentile(lat, 99)) if len(lat) else None,
            "lateral_speed_max_mps": float(lat.max()) if len(lat) else None,
            "standing_sliding_frames": int(sliding.sum()),
            "overlapping_footprints": footprint_overlaps(tracks)}


ECDF_LEVELS = np.linspace(0.0, 1.0, 101)


def compare(real: pd.DataFrame | TrafficProfile, synthetic: pd.DataFrame) -> dict:
    """realism.json's content: per quantity the distance, the real spread, medians and both
    samples' percentiles 0..100 (to draw ECDFs without the data); the score; the checks."""
    real_p = real if isinstance(real, TrafficProfile) else profile(real)
    synth_p = profile(synthetic)
    rs, ss = real_p.samples, synth_p.samples
    per = {}
    for q in QUANTITIES:
        r, s = rs[q.name], ss[q.name]
        if len(r) < 2 or len(s) == 0:
            per[q.name] = {"unit": q.unit, "n_real": len(r), "n_synthetic": len(s), "wasserstein": None,
                           "real_std": None, "normalised": None}
            continue
        w, sd = wasserstein_1d(r, s), float(np.std(r, ddof=1))
        per[q.name] = {"unit": q.unit, "n_real": len(r), "n_synthetic": len(s), "wasserstein": w,
                       "real_std": sd, "normalised": w / sd if sd > 0 else None,
                       "real_median": float(np.median(r)), "synthetic_median": float(np.median(s)),
                       "percentiles": {"real": np.quantile(r, ECDF_LEVELS).round(4).tolist(),
                                       "synthetic": np.quantile(s, ECDF_LEVELS).round(4).tolist()}}
    scored = [v["normalised"] for v in per.values() if v["normalised"] is not None]
    result = {"score": float(np.sum(scored)), "score_quantities": len(scored), "quantities": per,
              "kinematic_checks": {"real": real_p.checks, "synthetic": synth_p.checks},
              "definition": "score = sum over quantities of W1(real, synthetic) / std(real); lower is better"}
    return result
