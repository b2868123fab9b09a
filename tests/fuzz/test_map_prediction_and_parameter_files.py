"""Lanelet2 maps, predictions.parquet files and cv parameter files, mutated or edited: read
whole, or one user error."""

import contextlib
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.map_import import scenario_from_map
from dipa.data.lanelet2_maps import read_lanelet2_map
from dipa.errors import UserInputError
from dipa.io.prediction_file import (
    prediction_block,
    predictions_table,
    predictor_names,
    read_prediction_metadata,
    read_predictions,
)
from dipa.predictors.constant_velocity import ConstantVelocity
from dipa.predictors.registry import load_cv_params
from tests.dipa.model.helpers import random_batch
from tests.fuzz.mutations import USER_ERRORS, accepted, json_edited, mutated, written

FUZZ = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

# two lanelets in a row, 4 m wide, along +x near the origin (lat/lon as INTERACTION's maps hold them)
_NODES = [(1, 0.0, 0.0), (2, 0.0, 0.0002), (3, 0.0, 0.0004), (4, 0.000036, 0.0), (5, 0.000036, 0.0002),
          (6, 0.000036, 0.0004)]
MAP = ("<?xml version='1.0' encoding='UTF-8'?>\n<osm version='0.6'>\n"
       + "".join(f"  <node id='{i}' visible='true' version='1' lat='{lat}' lon='{lon}'/>\n" for i, lat, lon in _NODES)
       + "".join(f"  <way id='{w}' visible='true' version='1'><nd ref='{a}'/><nd ref='{b}'/>"
                 "<tag k='type' v='line_thin'/><tag k='subtype' v='solid'/></way>\n"
                 for w, a, b in ((10, 1, 2), (11, 2, 3), (12, 4, 5), (13, 5, 6)))
       + "".join(f"  <relation id='{r}' visible='true' version='1'><member type='way' ref='{left}' role='left'/>"
                 f"<member type='way' ref='{right}' role='right'/><tag k='type' v='lanelet'/>"
                 "<tag k='subtype' v='road'/><tag k='location' v='urban'/><tag k='one_way' v='yes'/></relation>\n"
                 for r, left, right in ((30, 12, 10), (31, 13, 11)))
       + "</osm>\n").encode()


def test_the_hand_made_map_imports():
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "m.osm").write_bytes(MAP)
        lanelet_map = read_lanelet2_map(Path(folder) / "m.osm")
    assert len(lanelet_map.lanelets) == 2 and scenario_from_map("m", lanelet_map, None, "").routes


@FUZZ
@given(data=mutated(MAP))
def test_a_mutated_lanelet2_map_is_read_and_imported_or_refused(tmp_path_factory, data):
    lanelet_map = accepted(read_lanelet2_map, written(tmp_path_factory, "m.osm", data))
    if lanelet_map is None:
        return
    assert 0.0 <= lanelet_map.share_inside(np.zeros((3, 2))) <= 1.0
    with contextlib.suppress(ValueError):   # import-map reports these as one line (a map with no road lanelets)
        scenario_from_map("fuzzed", lanelet_map, None, "")


def _predictions_file(folder) -> bytes:
    from dipa.model.config import DiPAConfig
    from dipa.model.network import DiPA

    torch.manual_seed(0)
    batch = random_batch(b=3, a=2)
    pred = DiPA(DiPAConfig(hidden=4, modes=2))(batch).detach().target().to_world(batch.origin, batch.yaw)
    block = prediction_block("dipa", np.array(["s"] * 3), np.arange(3), np.array(["1", "2", "3"]),
                             np.array(["car"] * 3), pred)
    path = folder / "p.parquet"
    pq.write_table(predictions_table([block], {"scenario": "s"}), path)
    return path.read_bytes()


def _read_whole_or_refuse(path) -> None:
    try:
        read_prediction_metadata(path)
        for name in predictor_names(path):
            arrays = read_predictions(path, name)
            assert arrays.means.shape[0] == len(arrays.frame)
    except USER_ERRORS:
        return


def test_a_predictions_file_with_mutated_bytes_is_read_or_refused(tmp_path_factory):
    original = _predictions_file(tmp_path_factory.mktemp("seed"))

    @FUZZ
    @given(data=mutated(original))
    def check(data):
        _read_whole_or_refuse(written(tmp_path_factory, "p.parquet", data))

    check()


COLUMN_VALUES = st.sampled_from([pa.array([1, 2, 3]), pa.array(["a", "b", "c"]), pa.array([None, None, None]),
                                 pa.array([[1.0], [2.0], []]), pa.array([1.5, float("nan"), 2.0])])


def test_a_predictions_file_with_a_column_of_another_type_is_read_or_refused(tmp_path_factory):
    folder = tmp_path_factory.mktemp("seed")
    table = pq.read_table(pa.BufferReader(_predictions_file(folder)))

    @FUZZ
    @given(column=st.sampled_from(table.column_names), values=COLUMN_VALUES, drop=st.booleans())
    def check(column, values, drop):
        i = table.column_names.index(column)
        edited = table.remove_column(i) if drop else table.set_column(i, column, values)
        path = tmp_path_factory.mktemp("parquet") / "p.parquet"
        pq.write_table(edited.replace_schema_metadata(table.schema.metadata), path)
        _read_whole_or_refuse(path)

    check()


@FUZZ
@given(doc=json_edited(ConstantVelocity(30).to_json()))
def test_an_edited_cv_parameter_file_predicts_finite_spreads_or_is_refused(tmp_path_factory, doc):
    path = tmp_path_factory.mktemp("cv") / "cv.json"
    path.write_text(json.dumps(doc))
    try:
        cv = load_cv_params(path)
    except UserInputError:
        return
    pred = cv.predict(random_batch(b=2, a=2, tf=cv.future_frames))
    assert torch.isfinite(pred.scales).all() and (pred.scales > 0).all()
