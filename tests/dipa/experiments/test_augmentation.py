import json

from dipa.experiments.augmentation import arms, run_augmentation, source_shares
from dipa.experiments.toy_fork import fork_instances
from dipa.model.config import DiPAConfig


def test_arm_names_and_source_shares():
    assert [a.name for a in arms((0.0, 0.5, 1.0))] == ["real only", "real + 50% synthetic", "synthetic only"]
    real = [fork_instances(30, 0), fork_instances(10, 1)]
    assert source_shares(real, 0.5) == [0.375, 0.125, 0.5]


def test_every_arm_trains_with_the_same_budget_and_is_evaluated(tmp_path):
    real, synthetic, val = [fork_instances(64, 0)], fork_instances(64, 1), fork_instances(32, 2)
    rows = run_augmentation(real, synthetic, val, tmp_path, budget_steps=4, seed=0,
                            model_cfg=DiPAConfig(hidden=8, modes=2), epochs=2, shares=(0.0, 1.0), batch_size=16)
    assert [r["arm"] for r in rows] == ["cv (fitted on real)", "real only", "synthetic only"]
    assert all(r["metrics"]["n_instances"] == 32 for r in rows)
    for name, mix in (("real_only", [1.0, 0.0]), ("synthetic_only", [0.0, 1.0])):
        config = json.loads((tmp_path / "runs" / name / "config.json").read_text())
        assert config["mix"] == mix and config["train"]["steps_per_epoch"] == 2
        history = json.loads((tmp_path / "runs" / name / "history.json").read_text())["epochs"]
        assert len(history) == 2
