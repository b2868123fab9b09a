"""Typed torch batches of instances, and the transform from the target frame back to world."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from dipa.data.instances import InstanceSet
from dipa.geometry import from_frame, to_frame


@dataclass
class AgentBatch:
    """B instances of A agents (agent 0 is the target), in each instance's target frame.

    history [B, A, Th, F], history_mask [B, A, Th], attributes [B, A, C], agent_mask [B, A],
    future [B, A, Tf, 2] (m), future_mask [B, A, Tf], target_end [B, 2] (the target's recorded
    yaw, rad in the target frame, and speed, m/s, at the last future step; NaN if unseen),
    origin [B, 2] (world m), yaw [B] (rad); lane_points [B, A, L, P, 2] (m), lane_widths
    [B, A, L] (m) and lane_mask [B, A, L]: each agent's nearest lane pieces, in the same
    frame, in driving direction (dipa.data.lane_context; masked where there are none); ego
    [B, A] bool: the agent whose future (its `future` and `future_mask`) is the plan an
    ego-conditioned network gives the others (none where no agent is marked).
    """

    history: torch.Tensor
    history_mask: torch.Tensor
    attributes: torch.Tensor
    agent_mask: torch.Tensor
    future: torch.Tensor
    future_mask: torch.Tensor
    target_end: torch.Tensor
    origin: torch.Tensor
    yaw: torch.Tensor
    lane_points: torch.Tensor
    lane_widths: torch.Tensor
    lane_mask: torch.Tensor
    ego: torch.Tensor

    def to(self, device: torch.device | str) -> AgentBatch:
        return AgentBatch(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    @property
    def size(self) -> int:
        return int(self.history.shape[0])

    def instances(self, start: int, stop: int) -> AgentBatch:
        """Instances start..stop-1 (views, no copies)."""
        return AgentBatch(**{f.name: getattr(self, f.name)[start:stop] for f in fields(self)})


def collate(instances: InstanceSet, index: np.ndarray | slice | None = None, lanes: bool = True) -> AgentBatch:
    """Batch the instances at `index` (all by default), trimming padding agents no one uses.
    `lanes` False: no lane pieces (L = 0), for users that read none and would otherwise
    turn every instance's pieces into its frame (fitting cv on a whole dataset)."""
    sub = instances if index is None else instances.subset(index)
    width = max(int(sub.agent_mask.sum(1).max(initial=1)), 1)
    points, widths, lane_mask = lane_tensors(sub if lanes else sub.without_lanes(), width)
    return AgentBatch(
        history=torch.from_numpy(np.ascontiguousarray(sub.history[:, :width])),
        history_mask=torch.from_numpy(np.ascontiguousarray(sub.history_mask[:, :width])),
        attributes=torch.from_numpy(np.ascontiguousarray(sub.attributes[:, :width])),
        agent_mask=torch.from_numpy(np.ascontiguousarray(sub.agent_mask[:, :width])),
        future=torch.from_numpy(np.ascontiguousarray(sub.future[:, :width])),
        future_mask=torch.from_numpy(np.ascontiguousarray(sub.future_mask[:, :width])),
        target_end=torch.from_numpy(sub.target_end),
        origin=torch.from_numpy(sub.origin),
        yaw=torch.from_numpy(sub.yaw),
        lane_points=points, lane_widths=widths, lane_mask=lane_mask,
        ego=torch.from_numpy(np.ascontiguousarray(sub.ego[:, :width])),
    )


def lane_tensors(instances: InstanceSet, width: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The first `width` agents' lane pieces in each instance's frame: points [N, width, L, P,
    2] float32 (m), widths [N, width, L] float32 (m) and mask [N, width, L] bool. Turned
    from the world in float64, so that a map's large coordinates keep their centimetres."""
    lanes = instances.lanes[:, :width]
    mask = lanes >= 0
    n, a, lmax = lanes.shape
    table = instances.lane_pieces
    p = table.points.shape[1]
    points = np.zeros((n, a, lmax, p, 2), np.float32)
    widths = np.zeros((n, a, lmax), np.float32)
    if mask.any():
        inst = np.nonzero(mask)[0]
        world = table.points[lanes[mask]] - instances.origin[inst][:, None]
        c, s = np.cos(instances.yaw[inst])[:, None], np.sin(instances.yaw[inst])[:, None]
        points[mask] = to_frame(world, c, s)
        widths[mask] = table.widths_m[lanes[mask]]
    return torch.from_numpy(points), torch.from_numpy(widths), torch.from_numpy(mask)


def frame_to_world(points: torch.Tensor, origin: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Target-frame points [B, ..., 2] -> world points [B, ..., 2] (float64), for each of B
    frames with origin [B, 2] (m) and yaw [B] (rad, counter-clockwise)."""
    shape = (points.shape[0],) + (1,) * (points.dim() - 2)
    yaw = yaw.double().reshape(shape)
    return from_frame(points.double(), torch.cos(yaw), torch.sin(yaw)) + origin.double().reshape(*shape, 2)
