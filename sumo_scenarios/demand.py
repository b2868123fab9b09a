"""Seeded traffic demand: vehicle-type distributions (so behaviour varies) and flows.

Every passenger car type draws its own acceleration, deceleration, reaction time (tau),
driver imperfection (sigma), impatience, speed factor and junction-model parameters from
the seed; trucks, buses, motorcycles and bicycles get their own types. Flows insert
vehicles with exponential headways at the route's share of the total rate.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from sumo_scenarios.catalog import Scenario

TYPES_PER_CLASS = {"car": 8, "truck": 2, "bus": 1, "motorcycle": 2, "bicycle": 2}
VCLASS = {"car": "passenger", "truck": "truck", "bus": "bus", "motorcycle": "motorcycle", "bicycle": "bicycle"}


@dataclass(frozen=True)
class DemandConfig:
    """rate_scale multiplies the scenario's total vehicle rate (and pedestrian rate)."""

    duration_s: float
    rate_scale: float = 1.0


def _vtype(rng: np.random.Generator, cls: str, index: int, probability: float) -> dict:
    u = rng.uniform
    base = {"id": f"{cls}_{index}", "vClass": VCLASS[cls], "probability": f"{probability:.5f}",
            "sigma": f"{u(0.2, 0.7):.3f}", "tau": f"{u(0.8, 1.6):.3f}", "impatience": f"{u(0.0, 0.6):.3f}",
            "speedFactor": f"normc({u(0.9, 1.1):.3f},0.08,0.6,1.5)",
            "jmTimegapMinor": f"{u(0.5, 1.5):.3f}", "jmSigmaMinor": f"{u(0.0, 0.5):.3f}",
            "jmDriveAfterYellowTime": f"{u(0.0, 1.0):.3f}", "jmIgnoreFoeProb": "0"}
    size = {
        "car": dict(length=u(4.0, 5.0), width=u(1.7, 1.9), accel=u(2.0, 3.5), decel=u(3.5, 5.5)),
        "truck": dict(length=u(8.0, 12.0), width=2.5, accel=u(1.0, 1.5), decel=u(3.0, 4.0)),
        "bus": dict(length=12.0, width=2.5, accel=u(1.0, 1.4), decel=u(3.0, 4.0)),
        "motorcycle": dict(length=2.2, width=0.8, accel=u(3.0, 4.5), decel=u(5.0, 7.0)),
        "bicycle": dict(length=1.8, width=0.65, accel=u(0.8, 1.5), decel=u(2.5, 3.5), maxSpeed=u(4.5, 6.5)),
    }[cls]
    return base | {k: f"{v:.3f}" for k, v in size.items()}


def write_routes(scenario: Scenario, cfg: DemandConfig, seed: int, path: Path) -> dict:
    """Write the SUMO route file; returns a plain summary of the demand for the manifest."""
    rng = np.random.default_rng(seed)
    types = []
    for cls, share in scenario.vehicle_mix.items():
        n = TYPES_PER_CLASS[cls]
        types += [_vtype(rng, cls, i, share / n) for i in range(n)]
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>", '    <vTypeDistribution id="traffic">']
    lines += ["        <vType " + _attrs(t) + "/>" for t in types]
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
    return {"total_veh_per_h": rate, "flows": flows, "pedestrians_per_h": scenario.pedestrian_rate_ph * cfg.rate_scale,
            "vehicle_mix": scenario.vehicle_mix, "vtypes": types}


def _attrs(d: dict) -> str:
    return " ".join(f"{k}={quoteattr(v)}" for k, v in d.items())
