"""NGSIM-layout trajectory files generated for tests (NGSIM itself is not redistributable here)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dipa.data.ngsim import NGSIM_COLUMNS


def ngsim_rows(vehicle_id: int, frames: np.ndarray, x_ft: float, y0_ft: float, v_ftps: float,
               a_ftps2: float = 0.0, length_ft: float = 15.0, v_class: int = 2) -> list[list[float]]:
    """A vehicle driving +y in its lane: front at y0 + v t + a t^2 / 2 (feet), 10 Hz."""
    t = (frames - frames[0]) * 0.1
    y = y0_ft + v_ftps * t + 0.5 * a_ftps2 * t**2
    v = v_ftps + a_ftps2 * t
    return [[vehicle_id, f, len(frames), 1118846980200 + 100 * f, x_ft, yi, 6042000.0, 2133000.0, length_ft, 6.0,
             v_class, vi, a_ftps2, 2, 0, 0, 0.0, 0.0] for f, yi, vi in zip(frames, y, v)]


def write_ngsim(path: Path, rows: list[list[float]], sep: str = " ", header: bool = False) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = [sep.join(NGSIM_COLUMNS)] if header else []
    lines += [sep.join(f"{v:.3f}" if isinstance(v, float) else str(int(v)) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path
