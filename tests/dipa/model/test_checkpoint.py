import pytest
import torch

from dipa.errors import UserInputError
from dipa.model.checkpoint import load_checkpoint_predictor, load_model, save_checkpoint
from dipa.model.predictor import DiPAPredictor, cap_speed
from tests.dipa.model.helpers import random_batch, small_model


def test_round_trip_with_weights_only(tmp_path):
    model = small_model()
    path = tmp_path / "m.pt"
    save_checkpoint(path, model, epoch=3)
    raw = torch.load(path, weights_only=True)
    assert raw["epoch"] == 3 and raw["config"]["hidden"] == 16
    batch = random_batch()
    torch.testing.assert_close(load_model(path)(batch).means, model(batch).means)


def test_corrupt_file_is_one_clear_error(tmp_path):
    path = tmp_path / "m.pt"
    save_checkpoint(path, small_model())
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(UserInputError, match="not a readable checkpoint"):
        load_model(path)


def test_weights_of_another_config_are_refused(tmp_path):
    path = tmp_path / "m.pt"
    save_checkpoint(path, small_model())
    raw = torch.load(path, weights_only=True)
    raw["config"]["hidden"] = 32
    torch.save(raw, path)
    with pytest.raises(UserInputError, match="weights do not match its config"):
        load_model(path)


def test_other_horizon_is_refused(tmp_path):
    path = tmp_path / "m.pt"
    save_checkpoint(path, small_model())
    with pytest.raises(UserInputError, match="future_frames=30 but the data has 50"):
        load_checkpoint_predictor(path).window.require(10, 50, str(path))


def test_missing_checkpoint(tmp_path):
    with pytest.raises(UserInputError, match="checkpoint not found"):
        load_model(tmp_path / "nope.pt")


def test_k_n_is_settable_at_prediction_time():
    model = small_model()
    batch = random_batch()
    pred = DiPAPredictor(model, k_n=0.0).predict(batch)
    torch.testing.assert_close(pred.weights, pred.weights_s)


def test_speed_cap_shortens_fast_steps_only():
    model = small_model()
    batch = random_batch()
    pred = model(batch).detach()
    capped = cap_speed(pred, batch, max_speed_mps=5.0)
    start = batch.history[:, :, -1, :2][:, :, None, None]
    path = torch.cat([start.expand(*capped.means.shape[:3], 1, 2), capped.means], -2)
    speed = torch.linalg.vector_norm(path.diff(dim=-2), dim=-1) / 0.1
    assert speed.max() <= 5.0 + 1e-4
    loose = cap_speed(pred, batch, max_speed_mps=1e6)
    torch.testing.assert_close(loose.means, pred.means, atol=1e-4, rtol=0)


def test_checkpoints_with_non_finite_weights_or_no_config_are_refused(tmp_path):
    model = small_model()
    with torch.no_grad():
        model.head_means.bias[0] = float("nan")
    save_checkpoint(tmp_path / "nan.pt", model)
    with pytest.raises(UserInputError, match="NaN or infinite"):
        load_model(tmp_path / "nan.pt")
    torch.save({"format": "dipa-checkpoint-v1", "state_dict": {}}, tmp_path / "bare.pt")
    with pytest.raises(UserInputError, match="lacks its config"):
        load_model(tmp_path / "bare.pt")


def _written(tmp_path, change):
    path = tmp_path / "m.pt"
    save_checkpoint(path, small_model())
    raw = torch.load(path, weights_only=True)
    change(raw)
    torch.save(raw, path)
    return path


@pytest.mark.parametrize("change, message", [
    pytest.param(lambda r: r.update(state_dict=[1, 2]), "weights are a list, not named tensors", id="weights-list"),
    pytest.param(lambda r: r.update(state_dict=3.5), "weights are a float, not named tensors", id="weights-float"),
    pytest.param(lambda r: r.update(config="hidden=16"), "model config is a str", id="config-string"),
    pytest.param(lambda r: r["config"].update(hidden=100000), "model hidden 100000: must be a whole number from 1 "
                 "to 2048", id="config-huge"),
    pytest.param(lambda r: r["config"].update(modes="6"), "model modes '6'", id="config-text-number"),
    pytest.param(lambda r: r["config"].update(k_n=7.0), r"model k_n 7.0: must be a number in \[0, 1\]",
                 id="config-k_n-out-of-range"),
])
def test_a_checkpoint_of_the_wrong_shape_is_one_clear_error(tmp_path, change, message):
    with pytest.raises(UserInputError, match=message):
        load_model(_written(tmp_path, change))


def test_a_failed_checkpoint_write_is_an_oserror_leaving_no_temporary(tmp_path, monkeypatch):
    def full_disk(payload, f):
        raise RuntimeError("[enforce fail at inline_container.cc:664] . unexpected pos 64 vs 0")

    monkeypatch.setattr(torch, "save", full_disk)
    with pytest.raises(OSError, match="could not write the checkpoint"):
        save_checkpoint(tmp_path / "m.pt", small_model())
    assert list(tmp_path.iterdir()) == []


def test_a_plain_pickle_is_refused_in_one_line_without_torchs_warning(tmp_path, recwarn):
    import pickle

    path = tmp_path / "plain.pt"
    path.write_bytes(pickle.dumps({"format": "dipa-checkpoint-v1"}, protocol=4))
    with pytest.raises(UserInputError, match="not a readable checkpoint"):
        load_model(path)
    assert not [w for w in recwarn if "pickle protocol" in str(w.message)]
