"""Checkpoints with mutated bytes or edited contents: a model whose predictions are finite
(or refused by name as non-finite), or one user error."""

import io

import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dipa.model.checkpoint import load_checkpoint_predictor, save_checkpoint
from dipa.model.config import DiPAConfig
from dipa.model.network import DiPA
from dipa.prediction import require_finite
from tests.dipa.model.helpers import random_batch
from tests.fuzz.mutations import JSON_VALUES, USER_ERRORS, json_edited, mutated, written

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _original(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt_seed") / "m.pt"
    save_checkpoint(path, DiPA(DiPAConfig(hidden=4, modes=2)), epoch=0)
    return path


def _predicts_or_refuses(path) -> None:
    try:
        predictor = load_checkpoint_predictor(path)
        batch = random_batch(b=2, a=3, th=predictor.window.history_frames, tf=predictor.window.future_frames)
        require_finite(predictor.predict(batch, targets_only=True), "fuzzed", str)
    except USER_ERRORS:
        return


def test_a_checkpoint_with_mutated_bytes_loads_and_predicts_or_is_refused(tmp_path_factory):
    original = _original(tmp_path_factory).read_bytes()

    @FUZZ
    @given(data=mutated(original))
    def check(data):
        _predicts_or_refuses(written(tmp_path_factory, "m.pt", data))

    check()


def test_a_checkpoint_with_edited_config_or_weights_loads_and_predicts_or_is_refused(tmp_path_factory):
    payload = torch.load(_original(tmp_path_factory), weights_only=True)
    weight_names = sorted(payload["state_dict"])

    @FUZZ
    @given(config=json_edited(payload["config"]), weights=st.one_of(
        st.just(None), JSON_VALUES, st.sampled_from(weight_names).map(lambda k: {k: payload["state_dict"][k]}),
        st.tuples(st.sampled_from(weight_names), st.sampled_from([float("nan"), 1e30, 0.0])).map(
            lambda kv: {**payload["state_dict"], kv[0]: torch.full_like(payload["state_dict"][kv[0]], kv[1])})))
    def check(config, weights):
        edited = {**payload, "config": config, "state_dict": payload["state_dict"] if weights is None else weights}
        buffer = io.BytesIO()
        torch.save(edited, buffer)
        _predicts_or_refuses(written(tmp_path_factory, "m.pt", buffer.getvalue()))

    check()
