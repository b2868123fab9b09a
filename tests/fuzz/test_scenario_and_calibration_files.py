"""Imported scenario JSON and calibration JSON, mutated or edited: a scenario whose network
builds inside the cache and whose demand is written, a calibration generate can use, or one
user error."""

import dataclasses
import json

from hypothesis import HealthCheck, given, settings

from cosim.generation import read_calibration
from dipa.errors import UserInputError
from sumo_scenarios.build import build_network, cache_root
from sumo_scenarios.catalog import get_scenario, save_user_scenario
from sumo_scenarios.demand import DemandConfig, DriverBehaviour, write_routes
from tests.fuzz.mutations import USER_ERRORS, json_edited, mutated

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _imported_payload(monkeypatch, folder) -> dict:
    monkeypatch.setenv("DIPA_SUMO_SCENARIOS", str(folder))
    path = save_user_scenario(dataclasses.replace(get_scenario("t_junction"), name="fuzzed"), {})
    return json.loads(path.read_text())


def _builds_inside_the_cache_or_refuses(folder) -> None:
    try:
        scenario = get_scenario("fuzzed")
        net = build_network(scenario)
        write_routes(scenario, DemandConfig(duration_s=10.0), 0, folder / "routes.xml")
    except USER_ERRORS:
        return
    assert net.resolve().is_relative_to(cache_root().resolve())


def test_an_edited_scenario_file_builds_inside_the_cache_or_is_refused(tmp_path_factory, monkeypatch):
    folder = tmp_path_factory.mktemp("scenarios")
    payload = _imported_payload(monkeypatch, folder)

    @FUZZ
    @given(doc=json_edited(payload))
    def check(doc):
        (folder / "fuzzed.json").write_text(json.dumps(doc))
        _builds_inside_the_cache_or_refuses(folder)

    check()


def test_a_scenario_file_with_mutated_bytes_builds_or_is_refused(tmp_path_factory, monkeypatch):
    folder = tmp_path_factory.mktemp("scenarios")
    original = json.dumps(_imported_payload(monkeypatch, folder)).encode()

    @settings(FUZZ, max_examples=30)
    @given(data=mutated(original))
    def check(data):
        (folder / "fuzzed.json").write_bytes(data)
        _builds_inside_the_cache_or_refuses(folder)

    check()


CALIBRATION = {"scenario": "t_junction", "behaviour": dataclasses.asdict(DriverBehaviour()), "rate_scale": 1.2,
               "view_radius_m": 55.0, "score": 3.0}


@FUZZ
@given(doc=json_edited(CALIBRATION))
def test_an_edited_calibration_is_usable_or_refused(tmp_path_factory, doc):
    path = tmp_path_factory.mktemp("calib") / "c.json"
    path.write_text(json.dumps(doc))
    try:
        behaviour, rate, view = read_calibration(path)
    except UserInputError:
        return
    assert isinstance(behaviour, DriverBehaviour) and rate > 0 and (view is None or view > 0)
    write_routes(get_scenario("t_junction"), DemandConfig(duration_s=10.0, rate_scale=rate, behaviour=behaviour), 0,
                 path.with_name("routes.xml"))
