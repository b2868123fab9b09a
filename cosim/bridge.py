"""The bridge: the simulation's recent states -> DiPA agent-set instances, through the very
featuriser offline datasets use (dipa.data.instances.make_instances)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from cosim.simulation import SumoSimulation
from dipa.data.instances import InstanceSet, TrackColumns, WindowConfig, make_instances


def current_instances(sim: SumoSimulation, cfg: WindowConfig) -> InstanceSet | None:
    """One instance per vehicle (not pedestrian) present now with a full history window.

    Neighbours are every agent present now, pedestrians included, as offline.
    """
    now = sim.frame
    cols = sim.recorder.columns(since_frame=now - cfg.history_frames + 1)
    if cols is None:
        return None
    last = np.r_[cols.track_code[1:] != cols.track_code[:-1], True]        # each track's last row
    first = np.r_[True, cols.track_code[1:] != cols.track_code[:-1]]
    rows_per_track = np.diff(np.r_[np.flatnonzero(first), len(cols.frame)])
    full = last & (cols.frame == now) & (cols.agent_type != "pedestrian")
    full[last] &= rows_per_track == cfg.history_frames
    if not full.any():
        return None
    anchors = pd.DataFrame({"scene": cols.scene[full], "track_id": cols.track_id[full], "frame": now})
    return make_instances(cols, cfg, anchors=anchors, require_future=False)


def realised_futures(cols: TrackColumns, keys: pd.DataFrame, cfg: WindowConfig) -> tuple[np.ndarray, np.ndarray]:
    """Target futures [N, Tf, 2] (target frame, m) and masks [N, Tf] for (scene, track_id,
    frame) keys, from track columns that cover their windows. Neighbours play no part in
    a target's own future, so they are not gathered."""
    inst = make_instances(cols, replace(cfg, max_neighbours=0), anchors=keys, require_future=False)
    return inst.future[:, 0], inst.future_mask[:, 0]
