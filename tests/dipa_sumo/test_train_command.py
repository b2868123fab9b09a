import json

from dipa_sumo.cli import main


def test_trained_dipa_beats_cv_on_held_out_real_tracks(interaction_dir, tmp_path, capsys):
    d = interaction_dir
    assert main(["train", "--data", f"interaction:{d}?split=train", "--val", f"interaction:{d}?split=val",
                 "--out", str(tmp_path / "run"), "--epochs", "12", "--seed", "0"]) == 0
    metrics = {}
    for name, pred in (("cv", "cv"), ("dipa", f"dipa:{tmp_path / 'run' / 'best.pt'}")):
        out = tmp_path / f"{name}.json"
        assert main(["evaluate", "--predictor", pred, "--data", f"interaction:{d}?split=test",
                     "--fit", f"interaction:{d}?split=train", "--out", str(out)]) == 0
        metrics[name] = json.loads(out.read_text())
    cv, dipa = metrics["cv"], metrics["dipa"]
    assert dipa["K"] == 6 and dipa["n_instances"] == cv["n_instances"]
    assert dipa["minADE"] < cv["minADE"] and dipa["minFDE"] < cv["minFDE"]
    assert sum(dipa["NLL"].values()) < sum(cv["NLL"].values())


def test_train_rejects_bad_mix(interaction_dir, tmp_path, capsys):
    code = main(["train", "--data", f"interaction:{interaction_dir}", "--val", f"interaction:{interaction_dir}",
                 "--out", str(tmp_path), "--mix", "sumo=0.5"])
    assert code == 2 and "no --data source uses scheme 'sumo'" in capsys.readouterr().err


def test_mixed_real_and_synthetic_training_records_the_mix(interaction_dir, tmp_path):
    from cosim.generation import ShardTask, generate_shard

    generate_shard(ShardTask("roundabout_1lane", 0, 0.5, str(tmp_path / "synth"), warmup_s=30.0))
    d = interaction_dir
    assert main(["train", "--data", f"interaction:{d}?split=train", "--data", f"sumo:{tmp_path / 'synth'}",
                 "--mix", "sumo=0.5", "--val", f"interaction:{d}?split=val", "--out", str(tmp_path / "run"),
                 "--epochs", "1", "--hidden", "16"]) == 0
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["mix"] == [0.5, 0.5]
    assert config["data"]["train"][1].startswith("sumo:")
