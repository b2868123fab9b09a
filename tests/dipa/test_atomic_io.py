import json

import numpy as np
import pytest

from dipa.atomic_io import refuse_overwrite, write_json_atomic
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
