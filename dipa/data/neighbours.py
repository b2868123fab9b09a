"""The neighbour search: for each target at its frame, the nearest other agents present
then, within a radius, nearest first (ties by row). One ranking (`_nearest_first`) over
candidates that come from a uniform grid or, for the targets of one small frame, from
every pair, whichever is faster at that size."""

from __future__ import annotations

import numpy as np

from dipa.data.track_columns import TrackColumns, TrackIndex

# Targets x agents of one frame up to which neighbour_codes compares every pair instead of
# searching a grid: at a busy junction's density the pairwise form is the faster one up to
# at least this size (`benchmarks/bench_featurise.py` prints both, by pairs)
DENSE_NEIGHBOUR_PAIRS = 90_000


def neighbour_codes(cols: TrackColumns, idx: TrackIndex, target: np.ndarray, t0: np.ndarray,
                    max_neighbours: int, radius_m: float) -> np.ndarray:
    """[N, 1 + k] track codes: each target [N] (track codes) at its frame t0 [N], then up to
    `max_neighbours` other agents present then within `radius_m` (m), nearest first (ties
    by row order); -1 pads.

    A uniform grid of neighbour_radius_m cells indexes the agents present at each target's
    frame: only the 3 x 3 cells around a target can hold agents within the radius, so the
    work per target follows the local density, not the number of agents in the frame.
    Distances are compared squared (dx * dx + dy * dy, m^2), by the grid and by the search
    over every pair alike, so that ties and the radius fall the same way in both."""
    if max_neighbours == 0 or len(target) == 0:
        return target[:, None]
    radius = radius_m
    # the rows at the targets' frames, keyed by (scene, frame, cell x, cell y)
    scene_of_track = cols.scene_code[idx.start]
    frame_key = cols.scene_code.astype(np.int64) << 32 | cols.frame
    query_key = scene_of_track[target].astype(np.int64) << 32 | t0
    # every target has a row at its frame, so these are exactly the frames the rows hold;
    # a scene's targets share one, which a comparison finds faster than isin
    frames = np.unique(query_key)
    rows = np.flatnonzero(frame_key == frames[0] if len(frames) == 1 else np.isin(frame_key, frames))
    if len(frames) == 1 and len(target) * len(rows) <= DENSE_NEIGHBOUR_PAIRS:
        return _neighbours_in_one_frame(cols, idx, target, t0, rows, max_neighbours, radius_m)
    cell = np.floor(cols.xy[rows] / radius).astype(np.int64)
    lo_cell = cell.min(0) - 1
    span = cell.max(0) - lo_cell + 2                                      # room for the +-1 neighbours
    frame_id = np.searchsorted(frames, frame_key[rows])

    def key(frame_ids: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> np.ndarray:
        return (frame_ids.astype(np.int64) * span[0] + (cx - lo_cell[0])) * span[1] + (cy - lo_cell[1])

    row_key = key(frame_id, cell[:, 0], cell[:, 1])
    order = np.argsort(row_key, kind="stable")                            # by cell, then row
    sorted_key, sorted_rows = row_key[order], rows[order]
    target_row = idx.rows(target, t0)
    target_xy = cols.xy[target_row]
    target_cell = np.floor(target_xy / radius).astype(np.int64)
    target_frame = np.searchsorted(frames, query_key)
    offsets = np.array([(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)])
    keys = key(target_frame[:, None], target_cell[:, None, 0] + offsets[:, 0], target_cell[:, None, 1] + offsets[:, 1])
    lo = np.searchsorted(sorted_key, keys, "left").ravel()               # [N * 9] segments of candidates
    count = np.searchsorted(sorted_key, keys, "right").ravel() - lo
    # ragged, not padded to the fullest cell: a crowded cell then costs its own agents once
    # per target near it, not once per target of the scene
    seg_end = np.cumsum(count)
    cand_pos = np.arange(seg_end[-1] if len(seg_end) else 0) + np.repeat(lo - (seg_end - count), count)
    cand_of = np.repeat(np.arange(len(target)), count.reshape(len(target), -1).sum(1))   # target of each
    sorted_x, sorted_y = cols.xy[sorted_rows, 0], cols.xy[sorted_rows, 1]
    dx, dy = sorted_x[cand_pos] - target_xy[cand_of, 0], sorted_y[cand_pos] - target_xy[cand_of, 1]
    dist = dx * dx + dy * dy                                               # squared, m^2
    cand_rows = sorted_rows[cand_pos]
    cand_track = idx.codes[cand_rows]
    ok = (cand_track != target[cand_of]) & (dist <= radius * radius)
    cand_of, cand_rows, cand_track, dist = cand_of[ok], cand_rows[ok], cand_track[ok], dist[ok]
    k = max_neighbours
    first = np.searchsorted(cand_of, np.arange(len(target)))
    per_target = np.diff(first, append=len(cand_of))
    if per_target.max(initial=0) > k:
        # only candidates no farther than a target's k-th nearest can be kept: one partition
        # of a [N, most candidates] block instead of sorting every candidate
        block = np.full((len(target), per_target.max()), np.inf)
        block[cand_of, np.arange(len(cand_of)) - first[cand_of]] = dist
        kth = np.partition(block, k - 1, axis=1)[:, k - 1]
        near = dist <= kth[cand_of]
        cand_of, cand_rows, cand_track, dist = cand_of[near], cand_rows[near], cand_track[near], dist[near]
        first = np.searchsorted(cand_of, np.arange(len(target)))
    return _nearest_first(target, cand_of, cand_rows, cand_track, dist, first, max_neighbours, radius_m)


def _neighbours_in_one_frame(cols: TrackColumns, idx: TrackIndex, target: np.ndarray, t0: np.ndarray,
                             rows: np.ndarray, max_neighbours: int, radius_m: float) -> np.ndarray:
    """neighbour_codes for targets that share one frame, whose agents are `rows` (ascending):
    every target-agent distance at once, which for a junction's hundred-odd agents takes
    fewer numpy calls than the grid; the candidates within the radius are ranked as the
    grid's are."""
    target_xy = cols.xy[idx.rows(target, t0)]
    xy, track = cols.xy[rows], idx.codes[rows]
    dx, dy = xy[None, :, 0] - target_xy[:, None, 0], xy[None, :, 1] - target_xy[:, None, 1]
    dist = dx * dx + dy * dy                                  # [N, R] squared, as the grid search
    within = dist <= radius_m ** 2
    within[track[None, :] == target[:, None]] = False
    flat = np.flatnonzero(within)                             # by target, then row: as the grid's candidates
    cand_of, j = np.divmod(flat, len(rows))
    first = np.searchsorted(cand_of, np.arange(len(target)))
    return _nearest_first(target, cand_of, rows[j], track[j], dist.ravel()[flat], first, max_neighbours, radius_m)


def _nearest_first(target: np.ndarray, cand_of: np.ndarray, cand_rows: np.ndarray, cand_track: np.ndarray,
                   dist: np.ndarray, first: np.ndarray, max_neighbours: int, radius_m: float) -> np.ndarray:
    """[N, 1 + k] track codes: each target, then its nearest max_neighbours candidates, ties
    by row. Candidates [C] come grouped by target (cand_of ascending; `first` [N]: where each
    target's candidates start), with their rows, track codes and squared distances (m^2)."""
    radius = radius_m
    # one float sort of (target, distance) in one key, since targets' keys lie further
    # apart than any squared distance within the radius, and a quicksort of floats is much
    # faster than a stable or a multi-key sort. Equal keys (a tie in distance, which
    # millimetre positions make common, or two distances that rounding merged) are put
    # in (distance, row) order among themselves, not the whole frame re-sorted.
    key = cand_of * (radius * radius + 1.0) + dist
    order = np.argsort(key)
    sorted_key = key[order]
    tied = np.flatnonzero(sorted_key[1:] == sorted_key[:-1])
    if len(tied):
        runs = np.union1d(tied, tied + 1)     # positions in runs of equal keys, ascending
        members = order[runs]
        order[runs] = members[np.lexsort((cand_rows[members], dist[members], key[members]))]
    cand_of, cand_track = cand_of[order], cand_track[order]
    k = max_neighbours
    rank = np.arange(len(cand_of)) - first[cand_of]
    keep = rank < k
    used = int(rank[keep].max(initial=-1)) + 1
    neighbours = np.full((len(target), used), -1, np.int64)
    neighbours[cand_of[keep], rank[keep]] = cand_track[keep]
    return np.concatenate([target[:, None], neighbours], 1)
