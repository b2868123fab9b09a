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
from dipa.data.instances import InstanceSet, WindowConfig, featurise
from dipa.data.lane_context import LanePieces
from dipa.data.neighbours import neighbour_codes
from dipa.data.track_columns import TrackColumns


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
