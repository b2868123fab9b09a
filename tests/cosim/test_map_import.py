"""Real maps into SUMO: lanelet succession, the imported network, demand from tracks."""

import numpy as np
import pandas as pd
import pytest

from cosim.bumper_paths import PATH_CENTRE_MIN_LENGTH_M
from cosim.map_import import (
    MapLane,
    estimate_demand,
    lanelet_chains,
    map_lanes,
    plain_network,
    scenario_from_map,
    share_on_network,
)
from dipa.data.interaction import load_interaction
from dipa.data.lanelet2_maps import Lanelet2Map, read_lanelet2_map
from dipa.eval.realism import kinematic_checks
from sumo_scenarios.build import build_network

pytestmark = pytest.mark.integration


def fork_map() -> Lanelet2Map:
    """Lane A (x 0..20 m, 3.5 m wide, eastwards) splits into B (straight on) and C (bending
    north); C's bounds are stored against its direction, as lanelet2 allows."""
    ways = {"a_l": [(0, 1.75), (20, 1.75)], "a_r": [(0, -1.75), (20, -1.75)],
            "b_l": [(20, 1.75), (40, 1.75)], "b_r": [(20, -1.75), (40, -1.75)],
            "c_l": [(30, 20), (25, 8), (20, 1.75)], "c_r": [(33.5, 20), (28.5, 7), (20, -1.75)]}
    road = {"type": "lanelet", "subtype": "road"}
    return Lanelet2Map({k: np.asarray(v, float) for k, v in ways.items()}, {},
                       [("1", "a_l", "a_r", road), ("2", "b_l", "b_r", road), ("3", "c_l", "c_r", road)])


def vehicle(track_id: str, points: list[tuple[float, float]], first_frame: int) -> pd.DataFrame:
    return pd.DataFrame({"scene": "s", "track_id": track_id, "frame": np.arange(first_frame, first_frame + len(points)),
                         "x": [p[0] for p in points], "y": [p[1] for p in points], "agent_type": "car"})


def test_succession_and_direction_on_a_hand_made_fork():
    lanes = {lane.id: lane for lane in map_lanes(fork_map())}
    assert lanes["ll1"].successors == ["ll2", "ll3"] and lanes["ll3"].predecessors == ["ll1"]
    assert lanes["ll3"].centre[0] == pytest.approx([20.0, 0.0]) and lanes["ll3"].centre[-1][1] == pytest.approx(20.0)
    assert lanes["ll1"].width_m == pytest.approx(3.5)


def chain_map() -> Lanelet2Map:
    """Lanelets 1 -> 2 -> 3 in a row (x 0..10..25..30 m), then 3 splits into 4 and 5: one
    run of lanelets that continue only one another, then two branches."""
    xs = {"1": (0, 10), "2": (10, 25), "3": (25, 30), "4": (30, 50)}
    ways = {f"{k}_{side}": [(a, y), (b, y)] for k, (a, b) in xs.items() for side, y in (("l", 1.75), ("r", -1.75))}
    ways |= {"5_l": [(30, 1.75), (40, 20)], "5_r": [(30, -1.75), (43.5, 20)]}
    road = {"type": "lanelet", "subtype": "road"}
    return Lanelet2Map({k: np.asarray(v, float) for k, v in ways.items()}, {},
                       [(k, f"{k}_l", f"{k}_r", road) for k in ("1", "2", "3", "4", "5")])


def test_lanelets_that_continue_only_one_another_are_one_edge():
    lanes = map_lanes(chain_map())
    assert [[lane.id for lane in chain] for chain in lanelet_chains(lanes)] == [["ll1", "ll2", "ll3"], ["ll4"], ["ll5"]]
    net, edge_of = plain_network(lanes)
    assert edge_of == {"ll1": "ll1", "ll2": "ll1", "ll3": "ll1", "ll4": "ll4", "ll5": "ll5"}
    xs = [float(p.split(",")[0]) for p in net.edges[0]["shape"].split()]
    assert xs[0] == 0.0 and xs[-1] == 30.0 and len(xs) == len(set(xs))     # joint points not repeated
    assert sorted((c["from"], c["to"]) for c in net.connections) == [("ll1", "ll4"), ("ll1", "ll5")]


def test_a_closed_loop_of_continuations_is_cut_in_two():
    ring = [MapLane(f"ll{k}", np.array([[k, 0.0], [k + 1, 0.0]]), 3.5, [f"ll{(k + 1) % 4}"], [f"ll{(k - 1) % 4}"])
            for k in range(4)]
    assert [[lane.id for lane in chain] for chain in lanelet_chains(ring)] == [["ll0", "ll1"], ["ll2", "ll3"]]


def test_demand_counts_entry_exit_pairs_over_the_recording():
    straight = [(2.0 + i, 0.0) for i in range(30)]
    north = [(2.0 + i, 0.0) for i in range(18)] + [(21.0, 3.0), (24.0, 8.0), (28.0, 16.0)]
    tracks = pd.concat([vehicle("1", straight, 1), vehicle("2", straight, 200), vehicle("3", straight, 500),
                        vehicle("4", north, 970)])
    routes, rate = estimate_demand(map_lanes(fork_map()), tracks)
    assert {(r.from_edge, r.to_edge): r.share for r in routes} == {("ll1", "ll2"): 0.75, ("ll1", "ll3"): 0.25}
    assert rate == pytest.approx(4 / 11.1 * 3600.0)            # 4 tracks seen in 30 + 30 + 30 + 21 frames


def test_shared_map_succession_matches_lanelet2(interaction_dir):
    pytest.importorskip("lanelet2")
    import lanelet2.routing
    import lanelet2.traffic_rules
    from lanelet2.io import Origin
    from lanelet2.projection import UtmProjector

    path = interaction_dir / "maps" / "DR_DEU_Roundabout_OF.osm"
    reference, _ = lanelet2.io.loadRobust(str(path), UtmProjector(Origin(0, 0)))
    rules = lanelet2.traffic_rules.create(lanelet2.traffic_rules.Locations.Germany,
                                          lanelet2.traffic_rules.Participants.Vehicle)
    graph = lanelet2.routing.RoutingGraph(reference, rules)
    ours = {lane.id: lane for lane in map_lanes(read_lanelet2_map(path))}
    for ll in reference.laneletLayer:
        assert sorted(ours[f"ll{ll.id}"].successors) == sorted(f"ll{x.id}" for x in graph.following(ll))
        centre = np.array([(p.x, p.y) for p in ll.centerline])
        assert np.linalg.norm(centre[0] - ours[f"ll{ll.id}"].centre[0]) < 0.5     # same driving direction


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    from tests.conftest import INTERACTION_DIR

    if not INTERACTION_DIR.is_dir():
        pytest.skip(f"real INTERACTION excerpts not found at {INTERACTION_DIR}")
    lanelet_map = read_lanelet2_map(INTERACTION_DIR / "maps" / "DR_DEU_Roundabout_OF.osm")
    tracks = load_interaction(INTERACTION_DIR / "recorded_trackfiles" / "DR_DEU_Roundabout_OF")
    scenario = scenario_from_map("deu_of_test", lanelet_map, tracks, "imported")
    return scenario, lanelet_map, tracks


def test_recorded_vehicles_drive_on_the_imported_lanes(imported):
    scenario, _, tracks = imported
    vehicles = tracks[tracks["agent_type"] != "pedestrian"]
    assert share_on_network(build_network(scenario), vehicles[["x", "y"]].to_numpy()) >= 0.85


def test_imported_scenario_simulates_on_the_real_map(imported):
    from cosim.simulation import SumoSimulation

    scenario, lanelet_map, _tracks = imported
    assert 900 < scenario.total_rate_vph < 1300                      # ~99 vehicles in ~5.5 minutes
    with SumoSimulation(scenario, 2.0, warmup_s=30.0) as sim:
        sim.reset(0)
        synthetic = sim.run()
    assert synthetic["track_id"].nunique() >= 20 and sim.teleports == 0
    assert lanelet_map.share_inside(synthetic[["x", "y"]].to_numpy()) >= 0.95
    # one edge per lanelet made stubs joined backwards: 6.6 m/s jumps, a p99 of 1.1 m/s here;
    # a bus entering on a lane shorter than itself jumped 2.2 m/s here when its centre moved
    # from its heading onto its bumper's path (cosim.bumper_paths)
    assert (synthetic["length"] >= PATH_CENTRE_MIN_LENGTH_M).any()
    checks = kinematic_checks(synthetic)
    assert checks["speed_error_p99_mps"] < 0.5 and checks["speed_error_max_mps"] < 1.0


def test_import_map_command_joins_the_catalog_and_refuses_clashes(interaction_dir, capsys):
    from dipa_sumo.cli import main
    from sumo_scenarios.catalog import get_scenario

    osm = str(interaction_dir / "maps" / "DR_DEU_Roundabout_OF.osm")
    spec = f"interaction:{interaction_dir / 'recorded_trackfiles' / 'DR_DEU_Roundabout_OF'}?split=train"
    assert main(["import-map", "--lanelet2", osm, "--name", "deu_cli", "--tracks", spec]) == 0
    assert "of the recorded vehicle positions lie on the imported lanes" in capsys.readouterr().out
    assert get_scenario("deu_cli").routes
    assert main(["import-map", "--lanelet2", osm, "--name", "deu_cli"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert main(["import-map", "--lanelet2", osm, "--name", "roundabout_1lane"]) == 2
    assert main(["import-map", "--lanelet2", osm, "--name", "a b"]) == 2
