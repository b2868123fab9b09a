import numpy as np
import pytest

from dipa.data.datasets import load_instances
from dipa.data.ngsim import FEET_TO_M
from dipa.data.specs import load_spec, parse_spec
from dipa.errors import UserInputError
from dipa.eval.evaluation import predict_targets
from dipa.eval.summary import summarise
from dipa.predictors.constant_velocity import ConstantVelocity
from tests.dipa.data.ngsim_fixture import ngsim_rows, write_ngsim

FRAMES = np.arange(100, 200)


@pytest.mark.parametrize("sep, header", [(" ", False), (",", True), ("  ", False)],
                         ids=["space-no-header", "comma-header", "double-space"])
def test_layouts_feet_to_metres_and_front_to_centre(tmp_path, sep, header):
    path = write_ngsim(tmp_path / "us101" / "trajectories-0750am.txt",
                       ngsim_rows(7, FRAMES, 12.0, 100.0, 30.0, length_ft=15.0), sep=sep, header=header)
    t = load_spec(parse_spec(f"ngsim:{path}"))[0]
    assert t["scene"].iloc[0] == "us101/trajectories-0750am" and t["track_id"].iloc[0] == "7"
    np.testing.assert_allclose(t["yaw"], np.pi / 2, atol=1e-9)
    np.testing.assert_allclose(t["x"], 12.0 * FEET_TO_M)
    np.testing.assert_allclose(t["y"].iloc[0], (100.0 - 7.5) * FEET_TO_M)     # half a length behind the front
    np.testing.assert_allclose(t["vy"], 30.0 * FEET_TO_M, atol=1e-9)
    assert t["length"].iloc[0] == pytest.approx(15 * FEET_TO_M) and t["agent_type"].iloc[0] == "car"


def test_v_class_maps_to_agent_types(tmp_path):
    rows = ngsim_rows(1, FRAMES, 0, 0, 20, v_class=1) + ngsim_rows(2, FRAMES, 12, 0, 20, v_class=3)
    t = load_spec(parse_spec(f"ngsim:{write_ngsim(tmp_path / 'r.txt', rows)}"))[0]
    assert dict(zip(t["track_id"], t["agent_type"])) == {"1": "motorcycle", "2": "truck"}


def test_known_acceleration_gives_the_known_cv_error_in_metres(tmp_path):
    # a = 4 ft/s^2: constant velocity misses by a t^2 / 2 = 2 * 25 = 50 ft at 5 s
    write_ngsim(tmp_path / "r.txt", ngsim_rows(1, np.arange(0, 81), 12.0, 0.0, 20.0, a_ftps2=4.0))
    inst = load_instances(parse_spec(f"ngsim:{tmp_path}"))
    assert inst.history.shape[2] == 30 and inst.future.shape[2] == 50 and len(inst) == 1
    result = summarise(predict_targets(ConstantVelocity(50), inst))
    assert result.min_fde == pytest.approx(50 * FEET_TO_M, rel=1e-4)
    assert list(result.pred_rms) == [1.0, 2.0, 3.0, 4.0, 5.0]
    assert result.pred_rms[1.0] == pytest.approx(0.5 * 4.0 * 1.0 * FEET_TO_M, rel=1e-3)


def test_split_by_vehicle_id_order_and_other_splits_are_context_only(tmp_path):
    rows = []
    for vid in range(1, 11):        # ten vehicles side by side: ids 1-7 train, 8 val, 9-10 test
        rows += ngsim_rows(vid, np.arange(0, 81), 12.0 * vid, 0.0, 20.0)
    write_ngsim(tmp_path / "r.txt", rows)
    splits = {s: load_instances(parse_spec(f"ngsim:{tmp_path}?split={s}")) for s in ("train", "val", "test")}
    assert {s: sorted(set(i.track_ids[:, 0])) for s, i in splits.items()} == {
        "train": [str(v) for v in sorted(range(1, 8), key=str)], "val": ["8"], "test": ["10", "9"]}
    train = splits["train"]
    others = np.isin(train.track_ids, ["8", "9", "10"])
    assert others.any() and not train.future_mask[others].any()


def test_instance_rate_5_hz_by_default_10_hz_on_request(tmp_path):
    write_ngsim(tmp_path / "r.txt", ngsim_rows(1, np.arange(0, 100), 12.0, 0.0, 20.0))
    five = load_instances(parse_spec(f"ngsim:{tmp_path}"))
    ten = load_instances(parse_spec(f"ngsim:{tmp_path}?hz=10"))
    assert np.diff(five.frame).tolist() == [2] * (len(five) - 1)
    assert np.diff(ten.frame).tolist() == [1] * (len(ten) - 1) and len(ten) == 100 - 80 + 1


@pytest.mark.parametrize("mutate, message", [
    pytest.param(lambda r: [row[:10] for row in r], "line 1 has 10 columns", id="too-few-columns"),
    pytest.param(lambda r: [row[:10] + [7] + row[11:] for row in r], "'v_Class' is 7", id="bad-class"),
])
def test_bad_ngsim_files(tmp_path, mutate, message):
    path = write_ngsim(tmp_path / "r.txt", mutate(ngsim_rows(1, FRAMES, 0, 0, 20)), sep=",", header=False)
    with pytest.raises(UserInputError, match=message):
        load_spec(parse_spec(f"ngsim:{path}"))
