"""Scenes: every agent present at one frame featurised once, in its own frame, and the
instances over them as lists of agent indices.

The same instances make_instances builds (same targets, same neighbours in the same order,
same features), in the form online prediction wants: an agent that is a neighbour in 20
instances is gathered, featurised and encoded once instead of 20 times. The network is
independent of the batch frame (dipa.model.network), so predicting from a scene equals
predicting from the instances up to float rounding.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import torch

from dipa.data.batch import AgentBatch, collate
from dipa.data.features import HISTORY_FEATURES
from dipa.data.instances import InstanceSet, WindowConfig, featurise
from dipa.data.lane_context import LanePieces
from dipa.data.neighbours import neighbour_codes
from dipa.data.track_columns import TrackColumns
from dipa.geometry import from_frame, to_frame


@dataclass
class SceneSet:
    """S agents of one scene at one frame, and N instances over them.

    agents: S one-agent instances, each in its own frame: history [S, 1, Th, F], origin
    [S, 2] and yaw [S] its world pose (m, rad) at the frame, track_ids / agent_types [S, 1].
    members [N, A] int64: agent indices of each instance, its target first, then its
    neighbours nearest first; -1 pads.
    """

    agents: InstanceSet
    members: np.ndarray

    def __len__(self) -> int:
        return int(self.members.shape[0])

    @property
    def targets(self) -> np.ndarray:
        """[N] agent index of each instance's target."""
        return self.members[:, 0]

    def target_instances(self) -> InstanceSet:
        """The targets alone as one-agent instances in their own frames: the keys (scene,
        frame, track id), poses and histories of the N instances."""
        return self.agents.subset(self.targets)

    def subset(self, index: np.ndarray) -> SceneSet:
        """The instances at `index` over the same agents."""
        return SceneSet(self.agents, self.members[index])

    def tensors(self) -> SceneBatch:
        return SceneBatch(collate(self.agents), torch.from_numpy(self.members))


@dataclass
class SceneBatch:
    """A SceneSet as torch tensors: agents an AgentBatch of S one-agent instances (own
    frames; origin [S, 2] world m, yaw [S] rad), members [N, A] int64 (-1 pads)."""

    agents: AgentBatch
    members: torch.Tensor

    def to(self, device: torch.device | str) -> SceneBatch:
        return SceneBatch(self.agents.to(device), self.members.to(device))

    def target_batch(self) -> AgentBatch:
        """The targets alone [N, 1, ...], each in its own frame: what a predictor that
        ignores neighbours needs."""
        t = self.members[:, 0]
        return AgentBatch(**{f.name: getattr(self.agents, f.name)[t] for f in fields(AgentBatch)})

    def instance_batch(self) -> AgentBatch:
        """The N instances [N, A, ...] in each target's frame, as collate(make_instances(...))
        builds them up to float rounding: for a predictor that reads only batches. Each
        agent's features move from its own frame into its target's (positions, headings,
        velocities, futures and lane points turn by the yaw difference and shift by the
        agent's offset; speeds, sizes and masks stay)."""
        a = self.agents
        members = self.members
        real = members >= 0
        j = members.clamp_min(0)                                                   # [N, A]
        t = members[:, 0]
        ct, st = torch.cos(a.yaw[t]), torch.sin(a.yaw[t])                          # [N]
        offset = to_frame(a.origin[j] - a.origin[t][:, None], ct[:, None], st[:, None]).to(a.history.dtype)
        d = (a.yaw[j] - a.yaw[t][:, None]).to(a.history.dtype)                     # [N, A]
        cd, sd = torch.cos(d)[..., None], torch.sin(d)[..., None]

        def moved(points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:       # [N, A, X, 2], [N, A, X]
            out = from_frame(points, cd, sd) + offset[:, :, None]
            return torch.where(mask[..., None], out, torch.zeros_like(out))

        history_mask = a.history_mask[j, 0] & real[..., None]
        hist = a.history[j, 0]
        x, y, c, s, vx, vy = (HISTORY_FEATURES.index(n) for n in ("x", "y", "cos_yaw", "sin_yaw", "vx", "vy"))
        history = hist.clone()
        history[..., [x, y]] = moved(hist[..., [x, y]], history_mask)
        history[..., [c, s]] = from_frame(hist[..., [c, s]], cd, sd)
        history[..., [vx, vy]] = from_frame(hist[..., [vx, vy]], cd, sd)
        history = torch.where(history_mask[..., None], history, torch.zeros_like(history))
        future_mask = a.future_mask[j, 0] & real[..., None]
        lane_mask = a.lane_mask[j, 0] & real[..., None]
        lanes = a.lane_points[j, 0]                                                # [N, A, L, P, 2]
        n, na, nl, npts, _ = lanes.shape
        lane_points = moved(lanes.reshape(n, na, nl * npts, 2),
                            lane_mask[..., None].expand(n, na, nl, npts).reshape(n, na, nl * npts))
        return AgentBatch(
            history=history, history_mask=history_mask,
            attributes=torch.where(real[..., None], a.attributes[j, 0], torch.zeros_like(a.attributes[j, 0])),
            agent_mask=a.agent_mask[j, 0] & real, future=moved(a.future[j, 0], future_mask), future_mask=future_mask,
            target_end=a.target_end[t], origin=a.origin[t], yaw=a.yaw[t],
            lane_points=lane_points.reshape(n, na, nl, npts, 2),
            lane_widths=torch.where(lane_mask, a.lane_widths[j, 0], torch.zeros_like(a.lane_widths[j, 0])),
            lane_mask=lane_mask, ego=a.ego[j, 0] & real)


def make_scene(cols: TrackColumns, cfg: WindowConfig, frame: int, is_target: np.ndarray | None = None,
               lanes: LanePieces | None = None) -> SceneSet:
    """The scene of `cols` at `frame` (one scene only): every agent with a row at `frame`,
    and one instance per agent where `is_target` (bool per such agent, in row order;
    default: every agent), with lane context from the scene's map `lanes` (None: none).

    Neighbours follow WindowConfig exactly as make_instances does (nearest first within
    neighbour_radius_m, at most max_neighbours, agents present at `frame`)."""
    idx = cols.index
    rows = np.flatnonzero(cols.frame == frame)
    codes = cols.track_code[rows]
    t0 = np.full(len(codes), frame, np.int64)
    maps = None if lanes is None else {str(cols.track_scene[0]): lanes}
    agents = featurise(cols, idx, replace(cfg, max_neighbours=0), t0, codes[:, None], maps)
    target_codes = codes if is_target is None else codes[np.asarray(is_target, bool)]
    neighbours = neighbour_codes(cols, idx, target_codes, t0[:len(target_codes)], cfg.max_neighbours,
                                 cfg.neighbour_radius_m)                                    # [N, A] track codes
    agent_of_code = np.full(len(idx.start), -1, np.int64)
    agent_of_code[codes] = np.arange(len(codes))
    members = np.where(neighbours >= 0, agent_of_code[np.maximum(neighbours, 0)], -1)
    return SceneSet(agents, members)
