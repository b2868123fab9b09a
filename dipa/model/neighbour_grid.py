"""MFP-general's neighbour grid: GRID_ROWS x 3 cells over the target's lane and its left
and right neighbours, each row GRID_CELL_M of progress along the lane.

MFP places neighbours on a 13 x 3 grid of highway lanes. On junctions and roundabouts
the lanes curve, split and merge, so the grid is built from the target's lane pieces
(dipa.data.lane_context), in the target's frame (at the origin, heading +x):

- the central lane is the pieces the target stands on, heading its way, and every piece
  that follows them or precedes them (one piece follows another when it starts on it,
  heading the same way);
- the left and right lanes are the pieces alongside the target, half a lane to one and a
  half lanes off to that side, heading its way, and the pieces that follow and precede
  those;
- a neighbour belongs to the lane whose pieces pass nearest to it, if it is within half
  that lane's width (plus LANE_TOLERANCE_M); its row is its progress along that lane's
  centre line relative to the target's own progress there, so that a car ahead round a
  bend is ahead by the road, not by the straight line.

A target with no central lane (no map, lanes masked, or off every lane) gets MFP's own
grid in its frame: columns by lateral offset in lanes of FALLBACK_LANE_M, rows by the
offset along its heading. Two neighbours in one cell: the nearer to the target keeps it.
"""

from __future__ import annotations

import math

import torch

GRID_ROWS = 13
GRID_COLUMNS = 3          # right, centre, left
GRID_CELLS = GRID_ROWS * GRID_COLUMNS
GRID_CELL_M = 4.6         # about MFP's 15 ft (4.57 m) cells along the lane
FALLBACK_LANE_M = 3.7     # MFP's 12 ft highway lane, where there is no map
LANE_TOLERANCE_M = 0.5
_ALIGNED_COS = math.cos(math.radians(45.0))    # a piece heading the target's way
_FOLLOWS_COS = math.cos(math.radians(30.0))    # a piece continuing another
_JOIN_M = 0.5                                  # a piece starting this close to another continues it
_ALONGSIDE_SLACK_M = 0.5                       # alongside: the target projects inside the piece, within this
_MIN_WIDTH_M = 2.0


def project(q: torch.Tensor, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Each point q [B, M, 2] on each polyline points [B, L, P, 2]: distance [B, M, L] (m),
    arc length from the polyline's start to the nearest point [B, M, L] (m), signed lateral
    offset of q from the nearest segment's line [B, M, L] (m, + to the left of its
    direction), and that segment's unit direction [B, M, L, 2]."""
    a = points[:, None, :, :-1]                                                  # [B, 1, L, S, 2]
    ab = points[:, :, 1:] - points[:, :, :-1]
    length = torch.linalg.vector_norm(ab, dim=-1).clamp_min(1e-9)                # [B, L, S]
    start = torch.cumsum(length, -1) - length
    ab, length, start = ab[:, None], length[:, None], start[:, None]
    aq = q[:, :, None, None] - a                                                 # [B, M, L, S, 2]
    t = ((aq * ab).sum(-1) / length**2).clamp(0.0, 1.0)
    gap = aq - t[..., None] * ab
    dist, seg = torch.linalg.vector_norm(gap, dim=-1).min(-1)                    # [B, M, L]

    def at(v: torch.Tensor) -> torch.Tensor:
        return v.expand(*t.shape).gather(-1, seg[..., None])[..., 0]

    arc = at(start) + at(t) * at(length)
    direction = (ab.expand(*aq.shape).gather(-2, seg[..., None, None].expand(*seg.shape, 1, 2))[..., 0, :]
                 / at(length)[..., None])
    aq_seg = aq.gather(-2, seg[..., None, None].expand(*seg.shape, 1, 2))[..., 0, :]
    lateral = direction[..., 0] * aq_seg[..., 1] - direction[..., 1] * aq_seg[..., 0]
    return dist, arc, lateral, direction


def lane_columns(points: torch.Tensor, widths: torch.Tensor, mask: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Which of the target's pieces make up each grid column, and where they start.

    points [B, L, P, 2] (m, target frame), widths and mask [B, L]. Returns member [B, 3, L]
    bool (column right, centre, left), offset [B, 3, L] (m): the progress of the piece's
    first point relative to the target's along that column's lane (NaN where not a
    member), and has_lane [B] bool: whether the target has a central lane."""
    b, n_pieces = mask.shape
    width = widths.clamp_min(_MIN_WIDTH_M)
    origin = points.new_zeros(b, 1, 2)
    d0, arc0, lat0, dir0 = (v[:, 0] for v in project(origin, points))           # [B, L]
    aligned = mask & (dir0[..., 0] > _ALIGNED_COS)
    central = aligned & (d0 <= torch.maximum(0.5 * width, torch.full_like(width, 1.0)))
    alongside = aligned & ~central & (d0 - lat0.abs() < _ALONGSIDE_SLACK_M) \
        & (lat0.abs() > 0.5 * width) & (lat0.abs() < 1.5 * width)
    # lat0 is the target seen from the piece: the target to its left puts the piece on its right
    seeds = torch.stack([alongside & (lat0 > 0), central, alongside & (lat0 < 0)], 1)  # [B, 3, L]

    # piece j follows piece i where j's first point lies on i and j heads i's way there;
    # s[i, j] is the arc along i at which j starts
    ds, s, _, dir_on_i = project(points[:, :, 0], points)                           # [B, L(j), L(i)]
    first_dir = points[:, :, 1] - points[:, :, 0]
    first_dir = first_dir / torch.linalg.vector_norm(first_dir, dim=-1, keepdim=True).clamp_min(1e-9)
    same_way = (dir_on_i * first_dir[:, :, None]).sum(-1) > _FOLLOWS_COS
    eye = torch.eye(n_pieces, dtype=torch.bool, device=mask.device)
    follows = (ds <= _JOIN_M) & same_way & mask[:, :, None] & mask[:, None, :] & ~eye     # [B, j, i]
    follows, s = follows.transpose(1, 2), s.transpose(1, 2)                              # [B, i, j]

    inf = torch.tensor(math.inf, dtype=points.dtype, device=points.device)
    offset = torch.where(seeds, -arc0[:, None], inf)                                     # [B, 3, L]
    forward, backward = seeds.clone(), seeds.clone()
    for _ in range(n_pieces - 1):
        # successors of pieces reached forward, predecessors of those reached backward;
        # a piece reached by several ways takes the offset nearest the target
        fwd_cand = torch.where(forward[..., :, None] & follows[:, None], offset[..., :, None] + s[:, None], inf)
        bwd_cand = torch.where(backward[..., None, :] & follows[:, None], offset[..., None, :] - s[:, None], inf)
        new_fwd = fwd_cand.isfinite().any(-2) & ~forward & ~backward
        new_bwd = bwd_cand.isfinite().any(-1) & ~forward & ~backward
        if not (new_fwd.any() or new_bwd.any()):
            break
        fwd_best = _nearest_zero(fwd_cand, -2)
        bwd_best = _nearest_zero(bwd_cand, -1)
        offset = torch.where(new_fwd, fwd_best, torch.where(new_bwd, bwd_best, offset))
        forward, backward = forward | new_fwd, backward | (new_bwd & ~new_fwd)
    member = forward | backward
    return member, torch.where(member, offset, torch.nan), central.any(-1)


def _nearest_zero(values: torch.Tensor, dim: int) -> torch.Tensor:
    """The entry of least magnitude along `dim` (inf where all are inf)."""
    pick = values.abs().argmin(dim, keepdim=True)
    return values.gather(dim, pick).squeeze(dim)


def neighbour_cells(positions: torch.Tensor, agent_mask: torch.Tensor, points: torch.Tensor,
                    widths: torch.Tensor, lane_mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """[B, A] long: each agent's grid cell (row * GRID_COLUMNS + column), -1 for the target
    (agent 0), padding, and agents off the grid; and [B] bool: whether the grid follows the
    target's lanes (else it is the fallback grid).

    positions [B, A, 2] (m): the agents at t0 in the target's frame; agent_mask [B, A];
    the target's lane pieces points [B, L, P, 2] (m), widths and lane_mask [B, L]."""
    b, a = agent_mask.shape
    member, offset, has_lane = lane_columns(points, widths, lane_mask)
    if lane_mask.shape[1]:
        dist, arc, _, _ = project(positions, points)                                    # [B, A, L]
        reach = 0.5 * widths.clamp_min(_MIN_WIDTH_M)[:, None] + LANE_TOLERANCE_M
        inf = torch.tensor(math.inf, dtype=dist.dtype, device=dist.device)
        # per column: the agent's nearest member piece, if it is within the lane
        d = torch.where(member[:, None] & (dist <= reach)[:, :, None], dist[:, :, None], inf)   # [B, A, 3, L]
        d_col, piece = d.min(-1)                                                      # [B, A, 3]
        progress = offset[:, None].expand(b, a, GRID_COLUMNS, -1).gather(-1, piece[..., None])[..., 0] \
            + arc[:, :, None].expand(b, a, GRID_COLUMNS, -1).gather(-1, piece[..., None])[..., 0]
        # the nearest column; the centre first on a tie (a piece of two lanes where they merge)
        order = torch.tensor([1, 0, 2], device=d_col.device)
        best, pick = d_col[..., order].min(-1)
        column = order[pick]
        lane_progress = progress.gather(-1, column[..., None])[..., 0]
        on_lane = best.isfinite()
    else:
        column = torch.zeros(b, a, dtype=torch.long, device=agent_mask.device)
        lane_progress = positions.new_zeros(b, a)
        on_lane = torch.zeros(b, a, dtype=torch.bool, device=agent_mask.device)
    # no central lane: MFP's grid in the target's frame
    free_column = torch.round(positions[..., 1] / FALLBACK_LANE_M).long() + 1
    lanes_used = has_lane[:, None]
    column = torch.where(lanes_used, column, free_column)
    progress = torch.where(lanes_used, lane_progress, positions[..., 0])
    row = torch.floor(progress / GRID_CELL_M + GRID_ROWS / 2).long()
    inside = torch.where(lanes_used, on_lane, torch.ones_like(on_lane)) & agent_mask \
        & (row >= 0) & (row < GRID_ROWS) & (column >= 0) & (column < GRID_COLUMNS)
    inside[:, 0] = False
    cell = torch.where(inside, row * GRID_COLUMNS + column, -1)
    # the nearest agent keeps a shared cell (ties to the lower index)
    distance = torch.linalg.vector_norm(positions, dim=-1) + 1e-6 * torch.arange(a, device=positions.device)
    key = torch.where(inside, distance, math.inf)
    slot = torch.where(inside, cell, GRID_CELLS) + torch.arange(b, device=cell.device)[:, None] * (GRID_CELLS + 1)
    least = torch.full((b * (GRID_CELLS + 1),), math.inf, dtype=key.dtype, device=key.device)
    least = least.scatter_reduce(0, slot.reshape(-1), key.reshape(-1), reduce="amin")
    keeps = inside & (key == least[slot])
    return torch.where(keeps, cell, -1), has_lane
