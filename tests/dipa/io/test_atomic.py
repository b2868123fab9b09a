import json
import os
import subprocess
import sys

import numpy as np
import pytest

from dipa.errors import UserInputError
from dipa.io.atomic import LOCK_NAME, exclusive_output, refuse_overwrite, write_json_atomic


def _no_constants(name: str):
    raise ValueError(f"bare {name} in the file")


def test_values_that_cannot_be_computed_are_written_as_null(tmp_path):
    path = tmp_path / "m.json"
    write_json_atomic(path, {"minFDE": float("nan"), "NLL": {"3.0": float("inf")}, "n": [1.5, np.float64("-inf")]})
    data = json.loads(path.read_text(), parse_constant=_no_constants)     # strict JSON
    assert data == {"minFDE": None, "NLL": {"3.0": None}, "n": [1.5, None]}
    assert not list(tmp_path.glob(".*tmp"))


def test_an_existing_result_is_not_overwritten_silently(tmp_path):
    path = tmp_path / "m.json"
    write_json_atomic(path, {"a": 1})
    with pytest.raises(UserInputError, match="already exists; pass --overwrite"):
        refuse_overwrite(path, overwrite=False)
    refuse_overwrite(path, overwrite=True)


def test_a_second_run_on_a_folder_in_use_stops_and_a_dead_runs_lock_is_taken_over(tmp_path):
    with exclusive_output(tmp_path):
        assert (tmp_path / LOCK_NAME).read_text().strip() == str(os.getpid())
        with pytest.raises(UserInputError, match=rf"another run \(process {os.getpid()}\) is writing there"):
            with exclusive_output(tmp_path):
                pass
    assert not (tmp_path / LOCK_NAME).exists()              # released at the end
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    (tmp_path / LOCK_NAME).write_text(dead.stdout)           # a run that was killed left its lock
    with exclusive_output(tmp_path):
        assert (tmp_path / LOCK_NAME).read_text().strip() == str(os.getpid())


def _dead_pid() -> int:
    return int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                              text=True).stdout)


def test_taking_a_folder_removes_what_dead_runs_left_and_keeps_the_living_ones(tmp_path):
    dead, alive = _dead_pid(), os.getpid()
    (tmp_path / f".predictions.parquet.{dead}.tmp").write_bytes(b"x" * 100)
    (tmp_path / f".seed_0001.partial-{dead}").mkdir()
    (tmp_path / f".metrics.json.{alive}.tmp").write_text("{}")          # another run of this process, still going
    (tmp_path / "results.json").write_text("{}")
    with exclusive_output(tmp_path):
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == [f".metrics.json.{alive}.tmp", "results.json"]


def test_a_file_output_is_locked_beside_it_and_a_folder_made_for_nothing_is_removed(tmp_path):
    out = tmp_path / "new" / "metrics.json"
    with exclusive_output(out, file=True):
        assert (tmp_path / "new" / ".metrics.json.lock").is_file()
        with pytest.raises(UserInputError, match="another run"):
            with exclusive_output(out, file=True):
                pass
    assert not (tmp_path / "new").exists()                  # nothing was written: the folder goes again


def test_an_atomic_output_that_fails_leaves_neither_file_nor_temporary(tmp_path):
    from dipa.io.atomic import atomic_output

    with pytest.raises(OSError):
        with atomic_output(tmp_path / "out.bin") as tmp:
            tmp.write_bytes(b"half")
            raise OSError(27, "File too large")
    assert list(tmp_path.iterdir()) == []


def test_a_dead_runs_staging_deeper_in_the_folder_is_removed_too(tmp_path):
    dead = _dead_pid()
    nested = tmp_path / "tracks" / "roundabout_1lane"
    (nested / f".seed_0000.partial-{dead}").mkdir(parents=True)
    (nested / f".seed_0000.partial-{dead}" / "vehicle_tracks_000.csv").write_text("x")
    (nested / "seed_0001").mkdir()
    with exclusive_output(tmp_path):
        pass
    assert [p.name for p in nested.iterdir()] == ["seed_0001"]


def test_a_file_outputs_lock_cleans_only_its_own_folder_not_those_below(tmp_path):
    dead = _dead_pid()
    (tmp_path / f".m.json.{dead}.tmp").write_text("{")
    (tmp_path / "someone_elses").mkdir()
    (tmp_path / "someone_elses" / f".x.{dead}.tmp").write_text("")
    with exclusive_output(tmp_path / "m.json", file=True):
        pass
    assert not (tmp_path / f".m.json.{dead}.tmp").exists()
    assert (tmp_path / "someone_elses" / f".x.{dead}.tmp").exists()
