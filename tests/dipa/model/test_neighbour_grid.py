"""MFP-general's neighbour grid on hand-made lanes, target at the origin heading +x: cells
are row * 3 + column, rows floor(progress / 4.6 m + 6.5), columns right 0, centre 1, left 2."""

import numpy as np
import pytest
import torch

from dipa.data.lane_context import LanePieces
from dipa.data.lanes import Lanes, points_for, resample
from dipa.model.neighbour_grid import lane_columns, neighbour_cells


def lanes_of(*lines: np.ndarray, width: float = 3.5) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every piece of these centre lines, as one target's lane context [1, L, ...]."""
    lines = [resample(line, points_for(line)) for line in lines]
    pieces = LanePieces.of_lanes(Lanes(tuple(str(i) for i in range(len(lines))), tuple(lines),
                                       np.full(len(lines), width)))
    points = torch.from_numpy(pieces.points).float()[None]
    return points, torch.from_numpy(pieces.widths_m).float()[None], torch.ones(1, len(pieces), dtype=torch.bool)


def segment(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y1]], float)


def cells_of(positions: list[tuple[float, float]], lanes) -> list[int]:
    xy = torch.tensor([(0.0, 0.0)] + positions)[None]
    cells, _ = neighbour_cells(xy, torch.ones(1, len(xy[0]), dtype=torch.bool), *lanes)
    return cells[0].tolist()


# the centre lane in two lanes (one follows the other at the target), a lane each side,
# and a road crossing 10 m ahead
HIGHWAY = (segment(-40, 0, 0, 0), segment(0, 0, 40, 0), segment(-40, 3.5, 40, 3.5), segment(-40, -3.5, 40, -3.5),
           segment(10, -40, 10, 40))

CASES = {
    "ahead-in-lane": ((10.0, 0.0), 8 * 3 + 1),            # progress 10 m: row floor(2.17 + 6.5) = 8
    "behind-on-the-left": ((-5.0, 3.5), 5 * 3 + 2),       # floor(-1.09 + 6.5) = 5
    "far-ahead-on-the-right": ((20.0, -3.4), 10 * 3 + 0),  # floor(4.35 + 6.5) = 10
    "on-the-crossing-road": ((10.0, 15.0), -1),           # 11.5 m from the left lane: on none of the three
    "beyond-the-grid": ((40.0, 0.0), -1),                 # row floor(8.7 + 6.5) = 15
    "two-lanes-over": ((0.0, 7.0), -1),
}


@pytest.mark.parametrize("name", CASES)
def test_a_neighbour_lands_in_its_cell(name):
    position, cell = CASES[name]
    assert cells_of([position], lanes_of(*HIGHWAY)) == [-1, cell]


def test_the_nearer_of_two_neighbours_in_one_cell_keeps_it():
    # progress 4 m and 3 m: both row floor(0.87 + 6.5) = floor(0.65 + 6.5) = 7, centre
    assert cells_of([(4.0, -0.2), (3.0, 0.3)], lanes_of(*HIGHWAY)) == [-1, -1, 7 * 3 + 1]


def test_rows_count_progress_along_a_bend_not_the_straight_line():
    # the centre lane turns left on a 20 m radius from the target on: a car 26 m along the
    # bend stands 19.3 m ahead in x, which would be row 10; along the lane it is row
    # floor(26 / 4.6 + 6.5) = 12
    theta = np.linspace(0, np.pi / 2, 60)
    bend = np.stack([20 * np.sin(theta), 20 - 20 * np.cos(theta)], 1)
    lanes = lanes_of(segment(-40, 0, 0, 0), bend)
    on_bend = (20 * np.sin(1.3), 20 - 20 * np.cos(1.3))
    assert cells_of([on_bend], lanes) == [-1, 12 * 3 + 1]


def test_pieces_ahead_and_behind_join_the_centre_lane_and_a_crossing_road_does_not():
    points, widths, mask = lanes_of(*HIGHWAY)
    member, offset, has_lane = lane_columns(points, widths, mask)
    first_x, first_y = points[0, :, 0, 0], points[0, :, 0, 1]
    centre = (first_y.abs() < 0.1)
    assert has_lane.tolist() == [True]
    assert member[0, 1].tolist() == centre.tolist()
    assert member[0, 2].tolist() == (first_y - 3.5).abs().lt(0.1).tolist()
    assert member[0, 0].tolist() == (first_y + 3.5).abs().lt(0.1).tolist()
    # a piece's offset is the progress of its first point: its x on these straight lanes
    torch.testing.assert_close(offset[0, 1][centre], first_x[centre], atol=1e-4, rtol=0)


def test_without_lanes_the_grid_is_mfps_own_in_the_targets_frame():
    # columns by lateral offset in 3.7 m lanes, rows by x
    none = (torch.zeros(1, 0, 8, 2), torch.zeros(1, 0), torch.zeros(1, 0, dtype=torch.bool))
    cells = cells_of([(10.0, 3.7), (-3.0, -4.0), (0.0, 9.0)], none)
    assert cells == [-1, 8 * 3 + 2, 5 * 3 + 0, -1]
    xy = torch.tensor([[[0.0, 0.0], [10.0, 3.7]]])
    _, uses_lanes = neighbour_cells(xy, torch.ones(1, 2, dtype=torch.bool), *none)
    assert uses_lanes.tolist() == [False]


def test_a_target_off_every_lane_falls_back_to_its_own_frame():
    far = lanes_of(segment(-40, 30, 40, 30))
    assert cells_of([(10.0, 3.7)], far) == [-1, 8 * 3 + 2]


def test_padding_and_the_target_take_no_cell():
    xy = torch.tensor([[[0.0, 0.0], [10.0, 0.0], [5.0, 0.0]]])
    cells, _ = neighbour_cells(xy, torch.tensor([[True, True, False]]), *lanes_of(*HIGHWAY))
    assert cells[0].tolist() == [-1, 8 * 3 + 1, -1]

