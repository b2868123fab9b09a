import numpy as np
import pandas as pd
import pytest

from dipa.data import neighbours
from dipa.data.instances import WindowConfig, make_instances
from dipa.data.track_columns import Anchors
from tests.conftest import straight_track

CFG = WindowConfig(history_frames=10, future_frames=30, stride=10)


def brute_force_neighbours(table: pd.DataFrame, track: str, frame: int, cfg: WindowConfig) -> list[str]:
    """Every other agent at `frame` within the radius, nearest first, ties by table order
    (squared distances, as the featuriser compares them)."""
    now = table[table["frame"] == frame]
    me = now[now["track_id"] == track].iloc[0]
    others = now[now["track_id"] != track].assign(d=lambda t: (t["x"] - me["x"]) ** 2 + (t["y"] - me["y"]) ** 2)
    others = others[others["d"] <= cfg.neighbour_radius_m ** 2]
    return list(others.sort_values("d", kind="stable")["track_id"][:cfg.max_neighbours])


@pytest.mark.parametrize("seed, extent_m", [
    pytest.param(0, 60.0, id="dense-scene-within-two-cells"),
    pytest.param(1, 600.0, id="sparse-scene-over-many-cells"),
    pytest.param(2, 100.0, id="integer-positions-with-tied-distances"),
])
def test_grid_neighbour_search_finds_what_comparing_every_pair_finds(seed, extent_m):
    rng = np.random.default_rng(seed)
    cfg = WindowConfig(history_frames=2, future_frames=1, stride=1, max_neighbours=5, neighbour_radius_m=25.0)
    xy = rng.uniform(-extent_m, extent_m, size=(80, 2))
    if seed == 2:
        xy = np.round(xy / 10.0) * 10.0                                    # many equal distances
    table = pd.concat([straight_track(f"t{i:02d}", x, y, 1.0, 0.0, range(3)) for i, (x, y) in enumerate(xy)])
    table = table.sort_values(["scene", "track_id", "frame"], ignore_index=True)
    inst = make_instances(table, cfg)
    # rows of one frame are in track order, which is the table's order at that frame
    for i in range(len(inst)):
        got = [t for t in inst.track_ids[i, 1:] if t]
        assert got == brute_force_neighbours(table, inst.track_ids[i, 0], int(inst.frame[i]), cfg), i


@pytest.mark.parametrize("dense_pairs", [0, neighbours.DENSE_NEIGHBOUR_PAIRS], ids=["grid", "every-pair"])
@pytest.mark.parametrize("seed, extent_m", [
    pytest.param(0, 60.0, id="dense-scene"),
    pytest.param(2, 100.0, id="integer-positions-with-tied-distances"),
])
def test_one_frames_neighbours_are_the_nearest_by_either_search(seed, extent_m, dense_pairs, monkeypatch):
    # every target at one frame, as online: small scenes compare every pair, larger ones use
    # the grid; both must choose what comparing every pair by hand chooses
    monkeypatch.setattr(neighbours, "DENSE_NEIGHBOUR_PAIRS", dense_pairs)
    rng = np.random.default_rng(seed)
    cfg = WindowConfig(history_frames=2, future_frames=1, stride=1, max_neighbours=5, neighbour_radius_m=25.0)
    xy = rng.uniform(-extent_m, extent_m, size=(80, 2))
    if seed == 2:
        xy = np.round(xy / 10.0) * 10.0
    table = pd.concat([straight_track(f"t{i:02d}", x, y, 1.0, 0.0, range(3)) for i, (x, y) in enumerate(xy)])
    table = table.sort_values(["scene", "track_id", "frame"], ignore_index=True)
    anchors = Anchors(np.array(["s"] * 80, object), np.array([f"t{i:02d}" for i in range(80)], object), np.full(80, 2))
    inst = make_instances(table, cfg, anchors=anchors, require_future=False)
    for i in range(len(inst)):
        got = [t for t in inst.track_ids[i, 1:] if t]
        assert got == brute_force_neighbours(table, inst.track_ids[i, 0], 2, cfg), i


def test_neighbours_whose_distances_rounding_merges_are_still_nearest_first_then_by_row():
    # a target with a high code puts its sort keys where 1e-13 m^2 is below their rounding:
    # the three keys are equal, and the nearest-first order must come from the distances
    target = np.arange(1001)
    first = np.full(1001, 0)
    got = neighbours._nearest_first(target, np.array([1000, 1000, 1000]), np.array([5, 3, 7]), np.array([50, 30, 70]),
                                    np.array([1.0 + 1e-13, 1.0, 1.0]), first, max_neighbours=3, radius_m=50.0)
    assert got[1000].tolist() == [1000, 30, 70, 50]
    assert (got[:1000, 1:] == -1).all()
