import json
import math
from collections import deque
from dataclasses import replace

import pytest
import torch

from dipa.errors import UserInputError
from dipa.experiments.toy_fork import fork_instances
from dipa.model.checkpoint import read_checkpoint
from dipa.model.config import DiPAConfig
from dipa.model.losses import LossTerms
from dipa.model.network import DiPA
from dipa.training.sampling import BatchSampler
from dipa.training.trainer import TrainConfig, backpropagate_batch, clip_threshold, train
from tests.dipa.training.convoys import convoy_instances

CFG = DiPAConfig(hidden=16, modes=2)


@pytest.fixture(scope="module")
def data():
    return fork_instances(96, seed=0), fork_instances(32, seed=1)


def test_writes_config_checkpoints_and_history(tmp_path, data):
    train(tmp_path, CFG, TrainConfig(epochs=2, batch_size=32), [data[0]], data[1], progress=False)
    assert {p.name for p in tmp_path.iterdir()} >= {"config.json", "last.pt", "best.pt", "history.json"}
    assert len(json.loads((tmp_path / "history.json").read_text())["epochs"]) == 2
    assert json.loads((tmp_path / "config.json").read_text())["model"]["hidden"] == 16


def test_an_interrupted_run_resumes_to_the_same_weights_as_one_run(tmp_path, data, monkeypatch):
    straight, resumed = tmp_path / "a", tmp_path / "b"
    cfg = TrainConfig(epochs=3, batch_size=32)
    train(straight, CFG, cfg, [data[0]], data[1], progress=False)

    from dipa.training import trainer
    calls = {"n": 0}
    real_collate = trainer.collate

    def interrupted_collate(part, index=None):  # Ctrl-C in the middle of the third epoch (3 batches an epoch)
        calls["n"] += 1
        if calls["n"] == 8:
            raise KeyboardInterrupt
        return real_collate(part, index)

    monkeypatch.setattr(trainer, "collate", interrupted_collate)
    with pytest.raises(KeyboardInterrupt):
        train(resumed, CFG, cfg, [data[0]], data[1], progress=False)
    assert read_checkpoint(resumed / "last.pt")["epoch"] == 1
    monkeypatch.setattr(trainer, "collate", real_collate)
    train(resumed, CFG, cfg, [data[0]], data[1], progress=False)
    a, b = read_checkpoint(straight / "last.pt"), read_checkpoint(resumed / "last.pt")
    assert b["epoch"] == 2
    for k in a["state_dict"]:
        torch.testing.assert_close(a["state_dict"][k], b["state_dict"][k])


def test_a_run_written_before_bucketing_existed_still_resumes(tmp_path, data):
    cfg = TrainConfig(epochs=1, batch_size=32)
    first = train(tmp_path, CFG, cfg, [data[0]], data[1], progress=False)
    state = read_checkpoint(tmp_path / "last.pt")
    del state["run_config"]["train"]["bucket_batches"]           # as written by the release before
    torch.save(state, tmp_path / "last.pt")
    assert train(tmp_path, CFG, cfg, [data[0]], data[1], progress=False) == first   # found complete, not refused
    with pytest.raises(UserInputError, match="another train config"):               # unbucketed, as it was
        train(tmp_path, CFG, TrainConfig(epochs=1, batch_size=32, bucket_batches=True), [data[0]], data[1],
              progress=False)


def test_checkpoints_record_seed_threads_commit_and_data(tmp_path, data):
    train(tmp_path, CFG, TrainConfig(epochs=1, batch_size=32, seed=3), [data[0]], data[1],
          data={"train": ["x"], "files": {"x.csv": "ab12"}}, progress=False)
    prov = read_checkpoint(tmp_path / "best.pt")["provenance"]
    assert prov["seed"] == 3 and prov["threads"] == torch.get_num_threads()
    assert prov["data"]["files"] == {"x.csv": "ab12"}
    assert "commit" in prov
    assert json.loads((tmp_path / "config.json").read_text())["runtime"]["threads"] == torch.get_num_threads()


def test_history_records_loss_terms_gradient_norms_and_validation_size(tmp_path, data):
    train(tmp_path, CFG, TrainConfig(epochs=1, batch_size=32), [data[0]], data[1], progress=False)
    stored = json.loads((tmp_path / "history.json").read_text())
    epoch = stored["epochs"][0]
    assert stored["val_instances"] == len(data[1])
    assert set(epoch["loss_terms"]) == {"spatial", "mse", "dist", "offroad"}
    assert epoch["grad_norm"]["max"] >= epoch["grad_norm"]["median"] > 0
    assert 0 <= epoch["clipped_fraction"] <= 1


@pytest.mark.parametrize("field, value", [
    pytest.param("epochs", 0, id="no-epochs"),
    pytest.param("batch_size", 0, id="empty-batches"),
    pytest.param("learning_rate", float("nan"), id="nan-lr"),
    pytest.param("learning_rate", -1e-3, id="negative-lr"),
    pytest.param("ema_decay", 1.0, id="ema-that-never-moves"),
    pytest.param("plan_dropout", 1.5, id="plan-dropout-above-one"),
])
def test_bad_training_settings_are_refused_before_anything_is_written(tmp_path, field, value):
    with pytest.raises(UserInputError, match="must be"):
        TrainConfig(**{field: value})


def test_a_loss_that_becomes_infinite_stops_training_with_a_clear_error(tmp_path, data):
    bad = data[0].subset(slice(None))
    bad.future = bad.future.copy()
    bad.future[0, 0] = 1e30
    with pytest.raises(UserInputError, match="training loss became"):
        train(tmp_path, CFG, TrainConfig(epochs=1, batch_size=len(bad)), [bad], data[1], progress=False)


def test_resume_with_another_config_is_refused(tmp_path, data):
    train(tmp_path, CFG, TrainConfig(epochs=1, batch_size=32), [data[0]], data[1], progress=False)
    with pytest.raises(UserInputError, match="another model config"):
        train(tmp_path, DiPAConfig(hidden=8, modes=2), TrainConfig(epochs=2, batch_size=32),
              [data[0]], data[1], progress=False)


def test_mixing_draws_each_source_by_share(data):
    big, small = fork_instances(200, seed=3), data[1]
    sampler = BatchSampler([big, small], batch_size=100, shares=[0.5, 0.5])
    from_small = sum(int((b.scene[:, None] == small.scene[None]).any(1).sum()) for b in sampler.epoch(0, 0))
    total = len(sampler) * 100
    # 300 draws of a fair share: one standard deviation is sqrt(0.25 / 300) = 0.029, so 0.1
    # is 3.5 of them, while a sampler that ignored the shares would draw 32 / 232 = 0.14
    assert abs(from_small / total - 0.5) < 0.1


def test_fine_tuning_starts_from_the_initial_weights(tmp_path, data):
    pretrained, tuned, scratch = tmp_path / "pre", tmp_path / "tuned", tmp_path / "scratch"
    more = fork_instances(320, seed=4)
    train(pretrained, CFG, TrainConfig(epochs=10, batch_size=32), [more], data[1], progress=False)
    one_epoch = TrainConfig(epochs=1, batch_size=32, seed=5)
    train(tuned, CFG, one_epoch, [data[0]], data[1], progress=False, init=pretrained / "best.pt")
    train(scratch, CFG, one_epoch, [data[0]], data[1], progress=False)

    def fde(run):
        return json.loads((run / "history.json").read_text())["epochs"][-1]["val"]["minFDE"]

    assert fde(tuned) < 0.8 * fde(scratch)
    assert json.loads((tuned / "config.json").read_text())["init"]["path"] == str(pretrained / "best.pt")


def test_fine_tuning_from_another_network_size_is_refused(tmp_path, data):
    train(tmp_path / "pre", CFG, TrainConfig(epochs=1, batch_size=32), [data[0]], data[1], progress=False)
    with pytest.raises(UserInputError, match=r"--init .*hidden 16 vs 8"):
        train(tmp_path / "tuned", DiPAConfig(hidden=8, modes=2), TrainConfig(epochs=1), [data[0]], data[1],
              progress=False, init=tmp_path / "pre" / "best.pt")



def test_fine_tuning_a_dipa_checkpoint_into_mfp_general_is_refused(tmp_path, data):
    train(tmp_path / "pre", CFG, TrainConfig(epochs=1, batch_size=32), [data[0]], data[1], progress=False)
    with pytest.raises(UserInputError, match=r"--init .*variant dipa vs mfp-general"):
        train(tmp_path / "tuned", DiPAConfig(hidden=16, modes=2, variant="mfp-general"), TrainConfig(epochs=1),
              [data[0]], data[1], progress=False, init=tmp_path / "pre" / "best.pt")


def test_a_fine_tuning_run_resumes_after_its_folder_and_pre_training_move(tmp_path, data):
    """The initial weights are known by their hash: a copied experiment folder resumes;
    other initial weights are another run."""
    import shutil

    one = TrainConfig(epochs=1, batch_size=32)
    train(tmp_path / "a" / "pre", CFG, one, [data[0]], data[1], progress=False)
    train(tmp_path / "a" / "tuned", CFG, TrainConfig(epochs=2, batch_size=32), [data[0]], data[1], progress=False,
          init=tmp_path / "a" / "pre" / "best.pt")
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    before = (tmp_path / "b" / "tuned" / "last.pt").read_bytes()
    train(tmp_path / "b" / "tuned", CFG, TrainConfig(epochs=2, batch_size=32), [data[0]], data[1], progress=False,
          init=tmp_path / "b" / "pre" / "best.pt")
    assert (tmp_path / "b" / "tuned" / "last.pt").read_bytes() == before          # nothing left to train
    train(tmp_path / "other", CFG, TrainConfig(epochs=1, batch_size=32, seed=3), [data[0]], data[1], progress=False)
    with pytest.raises(UserInputError, match="another init config"):
        train(tmp_path / "b" / "tuned", CFG, TrainConfig(epochs=2, batch_size=32), [data[0]], data[1],
              progress=False, init=tmp_path / "other" / "best.pt")

def test_training_steps_run_with_denormals_flushed_and_the_mode_ends_with_the_run(tmp_path, data, monkeypatch):
    if not torch.set_flush_denormal(False):
        pytest.skip("this CPU cannot flush denormal numbers")

    def denormal_product() -> float:          # 1e-40, below float32's smallest normal number
        return float(torch.tensor([1e-20]) * torch.tensor([1e-20]))

    from dipa.training import trainer
    flushed = []
    real_loss = trainer.batch_loss

    def loss(*args, **kwargs):
        flushed.append(denormal_product() == 0.0)
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(trainer, "batch_loss", loss)
    train(tmp_path, CFG, TrainConfig(epochs=1, batch_size=32), [data[0]], data[1], progress=False)
    assert flushed and all(flushed)
    assert denormal_product() > 0.0


def test_a_batch_split_by_width_backpropagates_the_whole_batchs_gradients():
    part = convoy_instances([1, 1, 2, 3, 7])
    assert sorted(set(part.agent_mask.sum(1).tolist())) == [1, 2, 3, 7]
    torch.manual_seed(0)
    net = DiPA(CFG)
    grads, terms = [], []
    for by_width in (False, True):
        net.zero_grad()
        terms.append(backpropagate_batch(net, part, CFG, torch.device("cpu"), 1.0, by_width, False))
        grads.append([p.grad.clone() for p in net.parameters()])
    for whole, split in zip(*grads):
        torch.testing.assert_close(split, whole, rtol=1e-4, atol=1e-6)
    for name in LossTerms.NAMES:
        torch.testing.assert_close(getattr(terms[1], name), getattr(terms[0], name), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("spike, norms, expected", [
    pytest.param(0.0, [1.0, 2.0, 3.0, 100.0], 10.0, id="fixed-norm-of-the-recipe"),
    pytest.param(3.0, [1.0, 2.0, 3.0, 100.0], 7.5, id="three-times-the-median-2.5"),
    pytest.param(3.0, [], math.inf, id="first-step-unclipped"),
])
def test_clip_threshold_by_hand(spike, norms, expected):
    assert clip_threshold(TrainConfig(grad_clip_spike=spike), deque(norms)) == expected


def test_the_fixed_norm_clips_every_step_and_spike_clipping_none_of_a_steady_run(tmp_path, data):
    # the fork's gradient norms stay at 11.8-15.2 here: above the recipe's 10 at every step
    # by 18 % or more, and below three times their median (about 38) by far
    clipped = {}
    for spike in (0.0, 3.0):
        run = tmp_path / f"spike{spike:g}"
        train(run, CFG, TrainConfig(epochs=2, batch_size=16, grad_clip_spike=spike), [data[0]], data[1],
              progress=False)
        clipped[spike] = [e["clipped_fraction"] for e in json.loads((run / "history.json").read_text())["epochs"]]
    assert clipped == {0.0: [1.0, 1.0], 3.0: [0.0, 0.0]}


def test_checkpoints_keep_the_recent_norms_a_resumed_spike_threshold_needs(tmp_path, data):
    train(tmp_path, CFG, TrainConfig(epochs=2, batch_size=16, grad_clip_spike=3.0), [data[0]], data[1],
          progress=False)
    norms = read_checkpoint(tmp_path / "last.pt")["train_state"]["recent_grad_norms"]
    epochs = json.loads((tmp_path / "history.json").read_text())["epochs"]
    assert len(norms) == 12                                  # 96 / 16 steps an epoch, two epochs
    # the steps' own norms, in order: each epoch's largest is what its history records
    assert [max(norms[:6]), max(norms[6:])] == [e["grad_norm"]["max"] for e in epochs]


def test_choose_egos_keeps_a_recorded_ego_picks_one_elsewhere_and_drops_plans_by_share():
    import numpy as np

    from dipa.training.trainer import choose_egos

    inst = convoy_instances([4])          # four instances of the same four cars
    whole = inst.future_mask.all(-1)
    assert whole[:, 1:].all()
    recorded = inst.ego.copy()
    recorded[0, 2] = True          # a branch's ego, a neighbour of instance 0
    recorded[1, 0] = True          # the target of instance 1 is the ego
    part = replace(inst, ego=recorded)
    kept = choose_egos(part, 0.0, np.random.default_rng(0))
    assert kept.ego[0].tolist() == [False, False, True, False] and kept.ego[1].tolist() == [True, False, False, False]
    assert (kept.ego[2:].sum(1) == 1).all() and not kept.ego[2:, 0].any()      # one neighbour each, at random
    assert np.array_equal(kept.future_mask, part.future_mask)
    dropped = choose_egos(part, 1.0, np.random.default_rng(0))
    assert not dropped.ego[0].any() and not dropped.future_mask[0, 2].any()
    assert dropped.ego[1, 0] and not dropped.ego[2:].any()                       # the target-ego stays marked
    assert np.array_equal(dropped.future_mask[2:], part.future_mask[2:])


def test_a_network_without_plans_fine_tunes_into_one_with_them(tmp_path, data):
    train(tmp_path / "pre", CFG, TrainConfig(epochs=1, batch_size=32), [data[0]], data[1], progress=False)
    plain = read_checkpoint(tmp_path / "pre" / "best.pt")["state_dict"]
    train(tmp_path / "tuned", replace(CFG, plan=True), TrainConfig(epochs=1, batch_size=32), [data[0]], data[1],
          progress=False, init=tmp_path / "pre" / "best.pt")
    assert json.loads((tmp_path / "tuned" / "config.json").read_text())["model"]["plan"] is True
    assert set(read_checkpoint(tmp_path / "tuned" / "best.pt")["state_dict"]) - set(plain) == {
        "plan_input.weight", "plan_decoder.weight"}
