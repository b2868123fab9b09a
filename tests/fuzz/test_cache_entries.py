"""Cache entries (windowed instances, built networks) with mutated bytes: used only when
they are exactly what was stored, else rebuilt; never trusted half-way."""

import numpy as np
from hypothesis import HealthCheck, given, settings

from dipa.data import cache
from dipa.data.instances import WindowConfig, make_instances
from sumo_scenarios.build import build_network
from sumo_scenarios.catalog import get_scenario
from tests.conftest import straight_track
from tests.fuzz.mutations import mutated

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def test_a_mutated_instance_entry_is_the_stored_one_or_not_found(tmp_path_factory, monkeypatch):
    import pandas as pd

    monkeypatch.setenv("DIPA_SUMO_CACHE", str(tmp_path_factory.mktemp("cache")))
    tracks = pd.concat([straight_track("1", 0, 0, 5, 0, range(40)), straight_track("2", 0, 4, 5, 0, range(40))])
    stored = make_instances(tracks, WindowConfig(history_frames=10, future_frames=10, stride=5))
    cache.store("k", stored)
    entry = cache.cache_dir() / "k.npz"
    original = entry.read_bytes()

    @FUZZ
    @given(data=mutated(original))
    def check(data):
        entry.write_bytes(data)
        found = cache.load_cached("k")
        if found is not None:
            np.testing.assert_array_equal(found.history, stored.history)
            np.testing.assert_array_equal(found.future, stored.future)
            assert list(found.track_ids.ravel()) == list(stored.track_ids.ravel())

    check()


def test_a_mutated_cached_network_is_rebuilt_to_the_same_network(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("DIPA_SUMO_CACHE", str(tmp_path_factory.mktemp("cache")))
    net = build_network(get_scenario("t_junction"))
    good = net.read_bytes()
    body = good[good.index(b"<net "):]             # netconvert's header comment holds a timestamp

    @settings(FUZZ, max_examples=15)
    @given(data=mutated(good))
    def check(data):
        net.write_bytes(data)
        rebuilt = build_network(get_scenario("t_junction")).read_bytes()
        assert rebuilt[rebuilt.index(b"<net "):] == body

    check()
