import json
import os
import subprocess
import sys

import numpy as np
import pytest

from dipa.atomic_io import LOCK_NAME, exclusive_output, refuse_overwrite, write_json_atomic
from dipa.errors import UserInputError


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
