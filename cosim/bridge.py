"""The bridge: the simulation's recent states -> DiPA agent-set instances, through the very
featuriser offline datasets use (dipa.data.instances), in scene form (dipa.data.scenes):
each agent is featurised once per prediction time however many instances hold it."""

from __future__ import annotations

import numpy as np

from cosim.network_lanes import network_lane_pieces
from cosim.simulation import SumoSimulation
from dipa.data.instances import WindowConfig
from dipa.data.lane_context import LanePieces
from dipa.data.scenes import SceneSet, make_scene
from dipa.data.track_columns import TrackColumns


def current_scene(sim: SumoSimulation, cfg: WindowConfig, cols: TrackColumns | None = None) -> SceneSet | None:
    """One instance per vehicle (not pedestrian) present now with a full history window.

    Neighbours are every agent present now, pedestrians included, as offline; lane context
    comes from the network's lanes. `cols`: the recorded states of at least the history
    window, when the caller has them already."""
    if cols is None:
        cols = sim.recorder.columns(since_frame=sim.frame - cfg.history_frames + 1)
    return scene_at(cols, sim.frame, cfg, None if sim.net_file is None else network_lane_pieces(sim.net_file))


def scene_at(cols: TrackColumns | None, now: int, cfg: WindowConfig, lanes: LanePieces | None = None
             ) -> SceneSet | None:
    """current_scene at frame `now` from recorded states `cols` that end at `now` and
    cover at least its history window, with lane context from `lanes` (None: none)."""
    if cols is None:
        return None
    in_window = cols.frame >= now - cfg.history_frames + 1
    rows_in_window = np.bincount(cols.track_code[in_window], minlength=int(cols.track_code[-1]) + 1)
    present = cols.frame == now       # a track's newest row: nothing is recorded after now
    vehicle = (cols.track_type != "pedestrian")[cols.track_code]
    full = present & vehicle & (rows_in_window[cols.track_code] == cfg.history_frames)
    if not full.any():
        return None
    return make_scene(cols, cfg, now, full[present], lanes)

