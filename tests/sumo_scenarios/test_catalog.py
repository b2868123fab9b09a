import dataclasses

import pytest

from sumo_scenarios.build import build_network
from sumo_scenarios.catalog import SCENARIOS, T_ARMS, TURNS, get_scenario, turning_routes
from sumo_scenarios.errors import ScenarioError

pytestmark = pytest.mark.integration

REQUIRED = {"junction_priority", "junction_signalised", "t_junction", "roundabout_1lane", "roundabout_2lane", "merge"}


def test_catalog_has_the_six_scenarios():
    assert set(SCENARIOS) >= REQUIRED


def test_unknown_scenario_lists_known_ones():
    with pytest.raises(ScenarioError, match="unknown scenario 'roundabout_9lane'; known: junction_priority"):
        get_scenario("roundabout_9lane")


def test_route_shares_sum_to_one_and_t_junction_minor_arm_has_no_straight():
    for s in SCENARIOS.values():
        assert sum(r.share for r in s.routes) == pytest.approx(1.0), s.name
    routes = turning_routes(T_ARMS, TURNS)
    south = {r.to_edge: r.movement for r in routes if r.from_edge == "s_in"}
    assert south == {"e_out": "right", "w_out": "left"}


@pytest.mark.parametrize("name", sorted(REQUIRED))
def test_every_network_builds_with_its_own_coordinates(name, tmp_path, monkeypatch):
    import sumolib

    monkeypatch.setenv("DIPA_SUMO_CACHE", str(tmp_path))
    net_file = build_network(get_scenario(name))
    assert net_file.is_file() and net_file.parent.parent == tmp_path / "networks"
    net = sumolib.net.readNet(str(net_file))
    assert list(net.getLocationOffset()) == [0.0, 0.0]    # no normalisation shift
    (x0, y0), (x1, y1) = net.getBBoxXY()
    assert x0 < 500 < x1 and y0 <= 500 <= y1
    if name.startswith("roundabout"):
        assert net.getRoundabouts()
    if name == "junction_signalised":
        assert net.getTrafficLights()
        assert net_file.read_text().count('function="crossing"') == 4     # one per arm


def test_build_is_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("DIPA_SUMO_CACHE", str(tmp_path))
    first = build_network(get_scenario("t_junction"))
    mtime = first.stat().st_mtime_ns
    assert build_network(get_scenario("t_junction")) == first and first.stat().st_mtime_ns == mtime


def test_a_damaged_cached_network_is_built_again():
    from sumo_scenarios.build import build_network
    from sumo_scenarios.catalog import get_scenario

    net = build_network(get_scenario("t_junction"))
    good = net.read_bytes()
    net.write_bytes(good[: len(good) // 2])                   # truncated, as by a full disk
    rebuilt = build_network(get_scenario("t_junction")).read_bytes()
    # the same network; only netconvert's header comment (its timestamp) may differ
    assert rebuilt[rebuilt.index(b"<net "):] == good[good.index(b"<net "):]


def _ring_lane_bends_deg(name: str) -> list[float]:
    """The bend (degrees) at every inner vertex of the ring's lanes, as netconvert built them."""
    import numpy as np
    import sumolib

    net = sumolib.net.readNet(str(build_network(get_scenario(name))))
    bends = []
    for edge in net.getEdges():
        if edge.getID().startswith("ring_"):
            for lane in edge.getLanes():
                heading = np.arctan2(*np.diff(np.array(lane.getShape()), axis=0).T[::-1])
                bends += list(np.degrees(np.abs(np.angle(np.exp(1j * np.diff(heading))))))
    return bends


def test_a_two_lane_ring_bends_gently_so_lane_changers_do_not_jump():
    # a car 1.6 m off its lane's centre jumps 0.3 m at an 11 degree vertex (8-point quarter
    # arcs); a vertex every metre of the 25 m ring keeps each bend near 2 degrees
    assert max(_ring_lane_bends_deg("roundabout_2lane")) < 5.0


def test_a_one_lane_ring_keeps_its_eight_point_arcs():
    assert min(_ring_lane_bends_deg("roundabout_1lane")) > 5.0


def test_a_deleted_cached_network_is_built_again():
    net = build_network(get_scenario("t_junction"))
    net.unlink()                                    # the folder stays, its network is gone
    assert build_network(get_scenario("t_junction")) == net and net.is_file()


def test_an_unwritable_cache_builds_in_a_temporary_folder_and_says_so(tmp_path, monkeypatch, capsys):
    blocked = tmp_path / "file"
    blocked.write_text("")                          # a cache root under a file cannot be created
    monkeypatch.setenv("DIPA_SUMO_CACHE", str(blocked / "cache"))
    net = build_network(get_scenario("t_junction"))
    assert net.is_file() and not str(net).startswith(str(blocked))
    assert "network cache" in capsys.readouterr().err


def _imported(folder, stem: str, name: str):
    import json

    from sumo_scenarios.catalog import save_user_scenario

    payload = json.loads(save_user_scenario(
        dataclasses.replace(get_scenario("t_junction"), name="probe"), {}).read_text())
    (folder / "probe.json").unlink()
    (folder / f"{stem}.json").write_text(json.dumps({**payload, "name": name}))


@pytest.mark.parametrize("stem, name, match", [
    ("escape", "../../../../tmp/escape", "not allowed"),
    ("slash", "a/b", "not allowed"),
    ("other", "t_other", "under another file name"),
], ids=["parent-folders", "slash", "name-differs-from-file"])
def test_an_imported_scenario_name_that_would_leave_its_folder_is_refused(stem, name, match, tmp_path, monkeypatch):
    monkeypatch.setenv("DIPA_SUMO_SCENARIOS", str(tmp_path))
    _imported(tmp_path, stem, name)
    with pytest.raises(ScenarioError, match=match):
        get_scenario(stem)


def test_scenarios_lists_the_others_when_one_import_is_broken(tmp_path, monkeypatch, capsys):
    from dipa_sumo.cli import main

    monkeypatch.setenv("DIPA_SUMO_SCENARIOS", str(tmp_path))
    _imported(tmp_path, "good_one", "good_one")
    (tmp_path / "broken.json").write_text("{not json")
    assert main(["scenarios"]) == 0
    out = capsys.readouterr()
    assert "good_one" in out.out and "junction_priority" in out.out
    assert "skipped" in out.err and "broken.json" in out.err
