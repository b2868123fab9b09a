"""Lane context: a map's lanes cut into short pieces, and each agent's nearest pieces, the
predictor's map input.

Every lane centre line (dipa.data.lanes, from a lanelet2 map or a SUMO network alike) is
cut into pieces of PIECE_POINTS points PIECE_SPACING_M apart. An agent's context is the
LANES_PER_AGENT pieces within LANE_RADIUS_M nearest to where it would be LANE_LOOKAHEAD_S
after t0 at its velocity then (lane_anchor): the road it is heading for, as a raster
placed ahead of the agent shows, rather than the road behind it. Instances hold
piece indices, not points: a piece near twenty agents is stored once, and the points are
turned into each instance's frame only when a batch is built (dipa.data.batch).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dipa.data.lanes import STEP_M, Lanes, lanelet2_lanes, resample

PIECE_POINTS = 8
PIECE_SPACING_M = 2.0
LANES_PER_AGENT = 12
LANE_RADIUS_M = 40.0
# Half the 3 s horizon: at 8 m/s the pieces centre 12 m ahead of the agent, near enough
# that the lane it stands on is still among the 12 held.
LANE_LOOKAHEAD_S = 1.5
# positions whose candidate pieces are found at once: bounds the [agents, pieces] temporaries
_AGENTS_PER_CHUNK = 2048


class LanePieces:
    """C lane pieces of one map or several: points [C, PIECE_POINTS, 2] float64 (world m, in
    driving direction, every point distinct) and widths [C] float64 (m)."""

    def __init__(self, points: np.ndarray, widths_m: np.ndarray):
        self.points = np.asarray(points, np.float64).reshape(-1, PIECE_POINTS, 2)
        self.widths_m = np.asarray(widths_m, np.float64).reshape(-1)
        self._boxes: tuple[np.ndarray, np.ndarray] | None = None
        self._segments: tuple[np.ndarray, ...] | None = None

    def __len__(self) -> int:
        return len(self.widths_m)

    def __getstate__(self) -> dict:
        # the search boxes are rebuilt where they are used (a worker process), not pickled
        return {"points": self.points, "widths_m": self.widths_m}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["points"], state["widths_m"])

    @classmethod
    def empty(cls) -> LanePieces:
        return cls(np.zeros((0, PIECE_POINTS, 2)), np.zeros(0))

    @classmethod
    def of_lanes(cls, lanes: Lanes) -> LanePieces:
        """Each lane's centre line taken every PIECE_SPACING_M and cut into pieces that share
        their end points; the last piece of a lane ends at the lane's end (overlapping the one
        before), and a lane shorter than one piece is resampled to PIECE_POINTS points."""
        step = max(1, round(PIECE_SPACING_M / STEP_M))
        points, widths = [], []
        for centre, width in zip(lanes.centres, lanes.widths_m):
            line = centre[::step] if (len(centre) - 1) % step == 0 else np.vstack([centre[::step], centre[-1:]])
            if len(line) < PIECE_POINTS:
                line = resample(centre, PIECE_POINTS)
            starts = list(range(0, len(line) - PIECE_POINTS + 1, PIECE_POINTS - 1))
            if starts[-1] + PIECE_POINTS < len(line):
                starts.append(len(line) - PIECE_POINTS)
            points.extend(line[s:s + PIECE_POINTS] for s in starts)
            widths.extend([float(width)] * len(starts))
        if not points:
            return cls.empty()
        return cls(np.stack(points), np.asarray(widths))

    @classmethod
    def of_lanelet2(cls, path: Path) -> LanePieces:
        """The road lanelets of a lanelet2 map file."""
        from dipa.data.lanelet2_maps import read_lanelet2_map

        return cls.of_lanes(lanelet2_lanes(read_lanelet2_map(path)))

    @staticmethod
    def joined(tables: list[LanePieces]) -> tuple[LanePieces, np.ndarray]:
        """One table holding `tables` one after another, and the index offset [len(tables)]
        at which each starts."""
        offsets = np.cumsum([0] + [len(t) for t in tables])[:-1].astype(np.int64)
        if len(tables) == 1:
            return tables[0], offsets
        return (LanePieces(np.concatenate([t.points for t in tables]) if tables else np.zeros((0, PIECE_POINTS, 2)),
                           np.concatenate([t.widths_m for t in tables]) if tables else np.zeros(0)), offsets)

    def nearest(self, xy: np.ndarray) -> np.ndarray:
        """[M, LANES_PER_AGENT] int64: the pieces nearest to each position xy [M, 2] (world
        m), nearest first (ties by piece index), within LANE_RADIUS_M; -1 pads.

        Candidates are the pieces whose bounding box, grown by the radius, holds the
        position; their exact distance is the least over the piece's segments. Written in
        numpy: for a busy junction's 150 agents it takes 2.1 ms where a shapely tree query
        and distances took 5.5 ms, and a prediction tick runs it."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        out = np.full((len(xy), LANES_PER_AGENT), -1, np.int64)
        if len(self) == 0 or len(xy) == 0:
            return out
        if self._boxes is None:
            self._boxes = (self.points.min(1) - LANE_RADIUS_M, self.points.max(1) + LANE_RADIUS_M)
        lo, hi = self._boxes
        for start in range(0, len(xy), _AGENTS_PER_CHUNK):
            part = xy[start:start + _AGENTS_PER_CHUNK]
            inside = ((part[:, None, 0] >= lo[None, :, 0]) & (part[:, None, 0] <= hi[None, :, 0])
                      & (part[:, None, 1] >= lo[None, :, 1]) & (part[:, None, 1] <= hi[None, :, 1]))
            agent, piece = np.nonzero(inside)
            dist = self._distances(part[agent], piece)
            keep = dist <= LANE_RADIUS_M
            agent, piece, dist = agent[keep], piece[keep], dist[keep]
            # nonzero lists pairs by agent, then piece: a stable sort by (agent, distance) in
            # one float key breaks ties in distance by piece, as a three-key sort would
            order = np.argsort(agent * (2.0 * LANE_RADIUS_M + 1.0) + dist, kind="stable")
            agent, piece = agent[order], piece[order]
            first = np.searchsorted(agent, np.arange(len(part)))
            rank = np.arange(len(agent)) - first[agent]
            ranked = rank < LANES_PER_AGENT
            out[start + agent[ranked], rank[ranked]] = piece[ranked]
        return out

    def _distances(self, xy: np.ndarray, piece: np.ndarray) -> np.ndarray:
        """[K] distance (m) from each point xy [K, 2] to the polyline of its piece [K]."""
        if self._segments is None:
            a = self.points[:, :-1]
            ab = self.points[:, 1:] - a
            self._segments = (a[..., 0], a[..., 1], ab[..., 0], ab[..., 1],
                              1.0 / np.maximum((ab * ab).sum(-1), 1e-12))           # each [C, P - 1]
        ax, ay, abx, aby, inv_len2 = (s[piece] for s in self._segments)              # [K, P - 1]
        # x and y apart: numpy sums over a trailing axis of two slowly
        apx, apy = xy[:, 0, None] - ax, xy[:, 1, None] - ay
        t = np.clip((apx * abx + apy * aby) * inv_len2, 0.0, 1.0)
        gx, gy = apx - t * abx, apy - t * aby
        return np.sqrt((gx * gx + gy * gy).min(-1))


def lane_anchor(xy: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """[..., 2] where the pieces of agents at xy [..., 2] (m) moving at velocity [..., 2]
    (m/s) are sought: LANE_LOOKAHEAD_S ahead at that velocity."""
    return xy + LANE_LOOKAHEAD_S * velocity


def base_scene(scene: str) -> str:
    """The recording a scene belongs to: a challenge case 'X/case7' is on X's map."""
    head, sep, tail = scene.rpartition("/case")
    return head if sep and tail.isdigit() else scene
