"""The ragged memory-mapped store gives back the instances it was given."""

import json
from dataclasses import fields

import numpy as np
import pandas as pd
import torch

from dipa.data.batch import AgentBatch, collate
from dipa.data.cache import open_store
from dipa.data.datasets import load_instances, store_instances
from dipa.data.instance_store import InstanceStore, write_store
from dipa.data.instances import InstanceSet, WindowConfig, make_instances
from dipa.data.lane_context import LanePieces
from dipa.data.lanes import Lanes
from dipa.data.specs import parse_spec
from tests.conftest import small_recording, straight_track


def scene(name: str, agents: int, seed: int) -> InstanceSet:
    rng = np.random.default_rng(seed)
    tracks = pd.concat([straight_track(f"t{i}", *rng.uniform(-40, 40, 2), *rng.uniform(-6, 6, 2), range(50),
                                       scene=name) for i in range(agents)], ignore_index=True)
    road = Lanes(("x", "y"), (np.stack([np.linspace(-80, 80, 161), np.zeros(161)], 1),
                              np.stack([np.zeros(161), np.linspace(-80, 80, 161)], 1)), np.array([3.5, 3.0]))
    # t1 the scene's ego, so that the round trip carries where it is an agent
    return make_instances(tracks, WindowConfig(max_neighbours=6), maps={name: LanePieces.of_lanes(road)},
                          egos={name: "t1"})


def assert_same_batches(a: AgentBatch, b: AgentBatch) -> None:
    for f in fields(AgentBatch):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert x.shape == y.shape, f.name
        assert torch.equal(x.nan_to_num(), y.nan_to_num()), f.name


def test_a_store_gives_back_its_instances_with_their_lanes_and_names(tmp_path):
    # two scenes of different widths (3 and 8 agents): the store keeps each instance's own
    # agents only, and a batch is padded to its own widest
    parts = [scene("narrow", 3, 0), scene("wide", 8, 1)]
    joined = InstanceSet.concat(parts)
    store = write_store(tmp_path / "store", parts)
    assert len(store) == len(joined) and store.width == 7 and store.frames == (10, 30)
    index = np.array([len(joined) - 1, 0, 3, len(parts[0]) + 2])
    back, want = store.subset(index), joined.subset(index)
    assert_same_batches(collate(back), collate(want))
    a = want.agent_mask.sum(1).max()
    np.testing.assert_array_equal(back.track_ids[:, :a], want.track_ids[:, :a])
    np.testing.assert_array_equal(back.scene, want.scene)
    np.testing.assert_array_equal(store.has_lanes, joined.has_lanes)
    assert want.ego.any() and (want.ego.sum(1) <= 1).all()


def test_rows_are_stored_without_padding(tmp_path):
    parts = [scene("narrow", 3, 0), scene("wide", 8, 1)]
    write_store(tmp_path / "store", parts)
    manifest = json.loads((tmp_path / "store" / "manifest.json").read_text())
    assert manifest["agent_rows"] == sum(int(p.agent_mask.sum()) for p in parts)
    history_row = 10 * 7 * 4                                   # Th x F float32
    assert manifest["bytes"]["history"] == manifest["agent_rows"] * history_row


def test_a_spec_stored_in_the_cache_matches_its_in_memory_instances_and_is_reused(tmp_path):
    spec = parse_spec(small_recording(tmp_path / "data"))
    store = store_instances(spec)
    inst = load_instances(spec)
    assert len(store) == len(inst)
    assert_same_batches(collate(store.subset(np.arange(len(store)))), collate(inst))
    again = store_instances(spec)
    assert again.folder == store.folder


def test_a_damaged_cached_store_is_rebuilt_never_used(tmp_path):
    spec = parse_spec(small_recording(tmp_path / "data"))
    folder = store_instances(spec).folder
    key = json.loads((folder / "manifest.json").read_text())["key"]
    with open(folder / "history.bin", "r+b") as f:
        f.truncate(100)
    assert open_store(folder, key) is None and not folder.exists()
    assert len(store_instances(spec)) == len(load_instances(spec))
    assert isinstance(open_store(folder, key), InstanceStore)
