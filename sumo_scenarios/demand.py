"""Seeded traffic demand: vehicle-type distributions (so behaviour varies) and flows.

Every passenger car type draws its own acceleration, deceleration, reaction time (tau),
driver imperfection (sigma), impatience, speed factor and junction-model parameters from
the seed; trucks, buses, motorcycles and bicycles get their own types. Flows insert
vehicles with exponential headways at the route's share of the total rate.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from sumo_scenarios.catalog import Scenario
from sumo_scenarios.plain_xml import xml_attributes

if TYPE_CHECKING:
    import numpy as np

TYPES_PER_CLASS = {"car": 8, "truck": 2, "bus": 1, "motorcycle": 2, "bicycle": 2}
VCLASS = {"car": "passenger", "truck": "truck", "bus": "bus", "motorcycle": "motorcycle", "bicycle": "bicycle"}


CAR_FOLLOW_MODELS: tuple[str, ...] = ("Krauss", "EIDM")
# What SUMO takes and drivers do, well around calibrate's search space: a value outside
# is a corrupt or hand-edited calibration, which SUMO would run as nonsense or refuse.
BEHAVIOUR_RANGES = {"speed_factor": (0.05, 3.0), "car_accel_mps2": (0.1, 15.0), "car_decel_mps2": (0.1, 15.0),
                    "tau_s": (0.05, 10.0), "sigma": (0.0, 1.0), "impatience": (0.0, 1.0),
                    "timegap_minor_s": (0.0, 10.0)}


@dataclass(frozen=True)
class DriverBehaviour:
    """Centres of the ranges every vehicle type draws its driver from (each type draws
    uniformly within a fixed half-width around them); the defaults are SUMO-typical.
    `dipa-sumo calibrate` searches these against a real recording."""

    speed_factor: float = 1.0        # of the lane's speed limit, +- 0.1 across types
    car_accel_mps2: float = 2.75     # +- 0.75
    car_decel_mps2: float = 4.5      # +- 1.0
    tau_s: float = 1.2               # +- 0.4 (desired time headway)
    sigma: float = 0.45              # +- 0.25 (driver imperfection, 0..1)
    impatience: float = 0.3          # +- 0.3
    timegap_minor_s: float = 1.0     # +- 0.5 (accepted gap when yielding at a junction)
    car_follow_model: str = "Krauss"

    def __post_init__(self) -> None:
        if self.car_follow_model not in CAR_FOLLOW_MODELS:
            raise ValueError(f"car_follow_model {self.car_follow_model!r}: expected one of {CAR_FOLLOW_MODELS}")
        for name, (low, high) in BEHAVIOUR_RANGES.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
                raise ValueError(f"{name} {value!r}: must be a number from {low:g} to {high:g}")


@dataclass(frozen=True)
class DemandConfig:
    """rate_scale multiplies the scenario's total vehicle rate (and pedestrian rate)."""

    duration_s: float
    rate_scale: float = 1.0
    behaviour: DriverBehaviour = DriverBehaviour()


def _vtype(rng: np.random.Generator, cls: str, index: int, probability: float, b: DriverBehaviour) -> dict:
    def around(centre: float, half_width: float) -> float:  # a type's draw around the behaviour's centre
        return rng.uniform(max(0.0, centre - half_width), centre + half_width)

    base = {"id": f"{cls}_{index}", "vClass": VCLASS[cls], "probability": f"{probability:.5f}",
            "carFollowModel": b.car_follow_model,
            "sigma": f"{min(around(b.sigma, 0.25), 1.0):.3f}", "tau": f"{around(b.tau_s, 0.4):.3f}",
            "impatience": f"{around(b.impatience, 0.3):.3f}",
            "speedFactor": f"normc({around(b.speed_factor, 0.1):.3f},0.08,0.2,1.5)",
            "jmTimegapMinor": f"{around(b.timegap_minor_s, 0.5):.3f}", "jmSigmaMinor": f"{rng.uniform(0.0, 0.5):.3f}",
            "jmDriveAfterYellowTime": f"{rng.uniform(0.0, 1.0):.3f}", "jmIgnoreFoeProb": "0"}
    u = rng.uniform
    size = {
        "car": {"length": u(4.0, 5.0), "width": u(1.7, 1.9), "accel": max(0.5, b.car_accel_mps2 + u(-0.75, 0.75)),
                    "decel": max(1.0, b.car_decel_mps2 + u(-1.0, 1.0))},
        "truck": {"length": u(8.0, 12.0), "width": 2.5, "accel": u(1.0, 1.5), "decel": u(3.0, 4.0)},
        "bus": {"length": 12.0, "width": 2.5, "accel": u(1.0, 1.4), "decel": u(3.0, 4.0)},
        "motorcycle": {"length": 2.2, "width": 0.8, "accel": u(3.0, 4.5), "decel": u(5.0, 7.0)},
        "bicycle": {"length": 1.8, "width": 0.65, "accel": u(0.8, 1.5), "decel": u(2.5, 3.5), "maxSpeed": u(4.5, 6.5)},
    }[cls]
    return base | {k: f"{v:.3f}" for k, v in size.items()}


def write_routes(scenario: Scenario, cfg: DemandConfig, seed: int, path: Path) -> dict:
    """Write the SUMO route file; returns a plain summary of the demand for the manifest."""
    # here, not at the top: the commands that only name DriverBehaviour (`generate --help`)
    # then answer without numpy (benchmarks/bench_cli.py)
    import numpy as np

    rng = np.random.default_rng(seed)
    types = []
    for cls, share in scenario.vehicle_mix.items():
        n = TYPES_PER_CLASS[cls]
        types += [_vtype(rng, cls, i, share / n, cfg.behaviour) for i in range(n)]
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>", '    <vTypeDistribution id="traffic">']
    lines += ["        <vType " + xml_attributes(t) + "/>" for t in types]
    lines.append("    </vTypeDistribution>")
    rate = scenario.total_rate_vph * cfg.rate_scale
    flows = []
    for r in scenario.routes:
        per_s = rate * r.share / 3600.0
        flows.append({"id": f"{r.from_edge}__{r.to_edge}", "movement": r.movement, "veh_per_h": rate * r.share})
        lines.append(f'    <flow id="{r.from_edge}__{r.to_edge}" type="traffic" begin="0" end="{cfg.duration_s:.1f}" '
                     f'period="exp({per_s:.6f})" from="{r.from_edge}" to="{r.to_edge}" departLane="best" '
                     'departSpeed="max" departPos="base"/>')
    if scenario.pedestrian_rate_ph > 0:
        ped = scenario.pedestrian_rate_ph * cfg.rate_scale / len(scenario.pedestrian_walks) / 3600.0
        for src, dst in scenario.pedestrian_walks:
            lines.append(f'    <personFlow id="ped_{src}__{dst}" begin="0" end="{cfg.duration_s:.1f}" '
                         f'period="exp({ped:.6f})"><walk from="{src}" to="{dst}"/></personFlow>')
    lines.append("</routes>")
    path.write_text("\n".join(lines) + "\n")
    return {"total_veh_per_h": rate, "behaviour": asdict(cfg.behaviour),
            "flows": flows, "pedestrians_per_h": scenario.pedestrian_rate_ph * cfg.rate_scale,
            "vehicle_mix": scenario.vehicle_mix, "vtypes": types}
