import numpy as np
import pytest

from dipa.data import cache, datasets
from dipa.data.instances import WindowConfig
from dipa.data.specs import parse_spec
from tests.dipa.data.ngsim_fixture import ngsim_rows, write_ngsim


@pytest.fixture
def spec(tmp_path, monkeypatch):
    monkeypatch.setenv("DIPA_SUMO_CACHE", str(tmp_path / "cache"))
    write_ngsim(tmp_path / "data" / "r.txt", ngsim_rows(1, np.arange(0, 100), 12.0, 0.0, 20.0))
    return parse_spec(f"ngsim:{tmp_path / 'data'}")


def count_builds(monkeypatch) -> list[int]:
    calls = []
    real = datasets.load_spec

    def counting(spec):
        calls.append(1)
        return real(spec)

    monkeypatch.setattr(datasets, "load_spec", counting)
    return calls


def test_second_load_comes_from_the_cache(spec, monkeypatch):
    calls = count_builds(monkeypatch)
    a = datasets.load_instances(spec)
    b = datasets.load_instances(spec)
    assert len(calls) == 1 and len(list(cache.cache_dir().glob("*.npz"))) == 1
    np.testing.assert_array_equal(a.history, b.history)
    assert list(a.track_ids[:, 0]) == list(b.track_ids[:, 0]) and b.track_ids.dtype == object


def test_changed_content_or_windowing_rebuilds(spec, monkeypatch, tmp_path):
    calls = count_builds(monkeypatch)
    datasets.load_instances(spec)
    write_ngsim(tmp_path / "data" / "r.txt", ngsim_rows(1, np.arange(0, 100), 12.0, 0.0, 21.0))
    datasets.load_instances(spec)
    datasets.load_instances(parse_spec(f"{spec}?hz=10"))
    assert len(calls) == 3


def test_corrupt_entry_is_rebuilt_not_trusted(spec, monkeypatch):
    calls = count_builds(monkeypatch)
    first = datasets.load_instances(spec)
    (entry,) = cache.cache_dir().glob("*.npz")
    entry.write_bytes(entry.read_bytes()[:200])
    again = datasets.load_instances(spec)
    assert len(calls) == 2
    np.testing.assert_array_equal(first.future, again.future)
    assert cache.load_cached(entry.stem) is not None        # the rebuilt entry is whole again


def test_the_same_bytes_in_another_recording_folder_are_other_scenes(spec, monkeypatch, tmp_path):
    calls = count_builds(monkeypatch)
    other = tmp_path / "elsewhere" / "us-101"
    other.mkdir(parents=True)
    (other / "r.txt").write_bytes((tmp_path / "data" / "r.txt").read_bytes())
    first = datasets.load_instances(spec)
    second = datasets.load_instances(parse_spec(f"ngsim:{other}"))
    assert len(calls) == 2                                   # not served from the first folder's entry
    assert set(first.scene) == {"data/r"} and set(second.scene) == {"us-101/r"}



def test_another_split_rule_or_fold_is_another_entry(spec, monkeypatch, tmp_path):
    # 200 s of one vehicle: each of the ten time blocks holds whole windows
    write_ngsim(tmp_path / "data" / "r.txt", ngsim_rows(1, np.arange(0, 2000), 12.0, 0.0, 20.0))
    calls = count_builds(monkeypatch)
    frames = {}
    for query in ("split=train", "split=train&by=time", "split=train&by=time&fold=0", "split=train&by=time&fold=1",
                  "split=train&by=time&fold=1"):
        frames[query] = set(datasets.load_instances(parse_spec(f"{spec}?{query}")).frame)
    assert len(calls) == 4
    assert len({frozenset(f) for f in frames.values()}) == 4


def test_a_well_formed_entry_copied_from_another_key_is_rebuilt_not_used(spec, monkeypatch, tmp_path):
    calls = count_builds(monkeypatch)
    full = datasets.load_instances(spec)
    (entry,) = cache.cache_dir().glob("*.npz")
    small = full.subset(np.arange(3))
    cache.store("another_key", small)                    # a whole, valid entry, for other data
    (cache.cache_dir() / "another_key.npz").replace(entry)
    again = datasets.load_instances(spec)
    assert len(calls) == 2 and len(again) == len(full)


def test_an_edited_entry_with_consistent_arrays_is_rebuilt(spec, monkeypatch):
    calls = count_builds(monkeypatch)
    full = datasets.load_instances(spec)
    (entry,) = cache.cache_dir().glob("*.npz")
    with np.load(entry) as data:
        arrays = dict(data)
    arrays["future"] = arrays["future"] + 1.0           # the same shapes, other numbers
    with open(entry, "wb") as fh:
        np.savez(fh, **arrays)
    again = datasets.load_instances(spec)
    assert len(calls) == 2
    np.testing.assert_array_equal(again.future, full.future)


def test_an_unwritable_cache_is_skipped_with_a_note(spec, monkeypatch, tmp_path, capsys):
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    monkeypatch.setattr(cache, "_unwritable_said", False)
    monkeypatch.setenv("DIPA_SUMO_CACHE", str(blocked / "cache"))
    assert len(datasets.load_instances(spec)) > 0
    assert "instance cache" in capsys.readouterr().err


def test_a_given_window_keeps_the_specs_hz(spec):
    # a predictor's windowing (evaluate, experiment plans, cv's --fit) sets the lengths, not
    # the stride: 100 frames at 10 Hz hold 100 - (30 + 50) + 1 = 21 windows of 3 s + 5 s
    window = WindowConfig(history_frames=30, future_frames=50)
    every_frame = datasets.load_instances(parse_spec(f"{spec}?hz=10"), window)
    assert len(every_frame) == 21
    assert len(datasets.load_instances(parse_spec(f"{spec}?hz=1"), window)) == 3       # t0 at frames 29, 39 and 49
