import json

import pytest

from dipa_sumo.cli import main
from tests.conftest import small_recording

pytestmark = pytest.mark.integration


def evaluated_against_cv(recording: str, checkpoint, folder) -> dict[str, dict]:
    """`evaluate` of cv (fitted on the train split) and of the checkpoint on the test split."""
    metrics = {}
    for name, pred in (("cv", "cv"), ("trained", f"dipa:{checkpoint}")):
        out = folder / f"{name}.json"
        assert main(["evaluate", "--predictor", pred, "--data", f"interaction:{recording}?split=test",
                     "--fit", f"interaction:{recording}?split=train", "--out", str(out)]) == 0
        metrics[name] = next(iter(json.loads(out.read_text())["predictors"].values()))
    return metrics


@pytest.mark.slow
def test_trained_dipa_beats_cv_on_held_out_real_tracks(interaction_dir, tmp_path, capsys):
    d = interaction_dir
    assert main(["train", "--data", f"interaction:{d}?split=train", "--val", f"interaction:{d}?split=val",
                 "--out", str(tmp_path / "run"), "--epochs", "12", "--seed", "0"]) == 0
    metrics = evaluated_against_cv(d, tmp_path / "run" / "best.pt", tmp_path)
    cv, dipa = metrics["cv"], metrics["trained"]
    assert dipa["K"] == 6 and dipa["n_instances"] == cv["n_instances"]
    assert dipa["minADE"] < cv["minADE"] and dipa["minFDE"] < cv["minFDE"]
    assert sum(dipa["NLL"].values()) < sum(cv["NLL"].values())


@pytest.mark.slow
def test_mfp_general_trains_on_a_mapped_recording_and_scores_as_a_predictor(interaction_dir, tmp_path):
    d = f"{interaction_dir}/recorded_trackfiles/DR_DEU_Roundabout_OF"
    assert main(["train", "--data", f"interaction:{d}?split=train", "--val", f"interaction:{d}?split=val",
                 "--variant", "mfp-general", "--out", str(tmp_path / "run"), "--epochs", "4", "--seed", "0"]) == 0
    config = json.loads((tmp_path / "run" / "config.json").read_text())["model"]
    assert config["variant"] == "mfp-general" and config["lanes"] is True
    metrics = evaluated_against_cv(d, tmp_path / "run" / "best.pt", tmp_path)
    assert metrics["trained"]["K"] == 6 and metrics["trained"]["minFDE"] < metrics["cv"]["minFDE"]
    assert 0.0 <= metrics["trained"]["offroad_rate"] <= 1.0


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


def test_threads_are_applied_and_recorded_with_data_file_hashes(interaction_dir, tmp_path):
    import torch

    from dipa.model.checkpoint import read_checkpoint

    d = interaction_dir
    before = torch.get_num_threads()
    try:
        assert main(["train", "--data", f"interaction:{d}/recorded_trackfiles/Roundabout_v1_0_excerpt",
                     "--val", f"interaction:{d}?split=val", "--out", str(tmp_path / "run"), "--epochs", "1",
                     "--hidden", "8", "--threads", "1"]) == 0
    finally:
        torch.set_num_threads(before)
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["runtime"]["threads"] == 1
    files = config["data"]["files"]
    assert any(p.endswith("vehicle_tracks_000.csv") for p in files) and all(len(h) == 64 for h in files.values())
    assert read_checkpoint(tmp_path / "run" / "best.pt")["provenance"]["data"]["files"] == files



@pytest.mark.parametrize("flag, value, message", [
    pytest.param("--epochs", "0", "--epochs 0: must be at least 1", id="no-epochs"),
    pytest.param("--batch-size", "0", "--batch-size 0: must be at least 1", id="empty-batches"),
    pytest.param("--lr", "nan", "--lr nan: must be positive", id="nan-lr"),
    pytest.param("--modes", "0", "modes 0: must be a whole number from 1 to 64", id="no-modes"),
    pytest.param("--threads", "0", "expected a whole number of at least 1", id="no-threads"),
    pytest.param("--offroad-loss", "-1", "--offroad-loss -1.0: must be 0 (off) or more", id="negative-offroad"),
    pytest.param("--offroad-loss", "inf", "--offroad-loss inf: must be 0 (off) or more", id="infinite-offroad"),
])
def test_bad_settings_end_in_one_line_and_write_nothing(interaction_dir, tmp_path, capsys, flag, value, message):
    code = main(["train", "--data", f"interaction:{interaction_dir}", "--val", f"interaction:{interaction_dir}",
                 "--out", str(tmp_path / "run"), flag, value])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("flag, value, message", [
    pytest.param("--hidden", "100000", "model hidden 100000: must be a whole number from 1 to 2048", id="huge-hidden"),
    pytest.param("--seed", "-1", "--seed -1: must be a whole number from 0 to 2147483647", id="negative-seed"),
    pytest.param("--seed", "4294967296", "--seed 4294967296: must be a whole number from 0", id="seed-past-32-bits"),
    pytest.param("--threads", "100000", "more than", id="absurd-threads"),
    pytest.param("--batch-size", "10000000", "--batch-size 10000000: one step on instances of 3 agents would take",
                 id="batch-beyond-memory"),
])
def test_settings_that_would_crash_or_exhaust_the_machine_end_in_one_line(tmp_path, capsys, flag, value, message):
    data = small_recording(tmp_path / "data")
    code = main(["train", "--data", data, "--val", data, "--out", str(tmp_path / "run"), "--steps-per-epoch", "1",
                 flag, value])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "run").exists()


def test_init_from_a_checkpoint_without_its_config_is_one_line(tmp_path, capsys):
    import torch

    data = small_recording(tmp_path / "data")
    torch.save({"format": "dipa-checkpoint-v1", "state_dict": {}}, tmp_path / "bare.pt")
    code = main(["train", "--data", data, "--val", data, "--out", str(tmp_path / "run"), "--init",
                 str(tmp_path / "bare.pt")])
    err = capsys.readouterr().err
    assert code == 2 and "lacks its config or weights" in err and len(err.strip().splitlines()) == 1


def test_two_trainings_into_one_folder_do_not_both_run(tmp_path, capsys):
    from dipa.io.atomic import exclusive_output

    data = small_recording(tmp_path / "data")
    with exclusive_output(tmp_path / "run"):          # a first run holds the folder
        code = main(["train", "--data", data, "--val", data, "--out", str(tmp_path / "run"), "--lr", "3e-4"])
    assert code == 2 and "another run (process" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("flag, lanes", [([], True), (["--map", "none"], False)], ids=["auto-reads-the-map", "none"])
def test_the_map_option_picks_the_network(interaction_dir, tmp_path, capsys, flag, lanes):
    data = f"interaction:{interaction_dir}/recorded_trackfiles/DR_DEU_Roundabout_OF"   # has maps/<scene>.osm
    assert main(["train", "--data", f"{data}?split=train", "--val", f"{data}?split=val", "--out", str(tmp_path / "run"),
                 "--epochs", "1", "--steps-per-epoch", "2", "--hidden", "8", *flag]) == 0
    assert json.loads((tmp_path / "run" / "config.json").read_text())["model"]["lanes"] is lanes
    assert ("training map-aware" if lanes else "training map-free") in capsys.readouterr().out


def test_auto_without_a_map_trains_map_free_and_a_map_aware_model_says_when_it_masks(interaction_dir, tmp_path,
                                                                                      capsys):
    unmapped = f"interaction:{interaction_dir}/recorded_trackfiles/Roundabout_v1_0_excerpt"
    mapped = f"interaction:{interaction_dir}/recorded_trackfiles/DR_DEU_Roundabout_OF"
    assert main(["train", "--data", unmapped, "--val", f"{mapped}?split=val", "--out", str(tmp_path / "free"),
                 "--epochs", "1", "--steps-per-epoch", "2", "--hidden", "8"]) == 0
    out = capsys.readouterr().out
    assert "no training recording has a lanelet2 map; training map-free" in out
    assert json.loads((tmp_path / "free" / "config.json").read_text())["model"]["lanes"] is False
    assert main(["train", "--data", f"{mapped}?split=train", "--val", f"{mapped}?split=val", "--out",
                 str(tmp_path / "map"), "--epochs", "1", "--steps-per-epoch", "2", "--hidden", "8"]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--predictor", f"dipa:{tmp_path / 'map' / 'best.pt'}", "--data", unmapped]) == 0
    assert "the map-aware" in (said := capsys.readouterr().out) and "with its lane input masked" in said


def test_the_run_ends_with_what_its_validation_history_says(interaction_dir, tmp_path, capsys, monkeypatch):
    import dipa.training.diagnostics as diagnostics

    seen = []
    monkeypatch.setattr(diagnostics, "overconfidence_note",
                        lambda epochs: seen.append(epochs) or f"note: judged {len(epochs)} epochs")
    data = f"interaction:{interaction_dir}/recorded_trackfiles/DR_DEU_Roundabout_OF"
    assert main(["train", "--data", f"{data}?split=train", "--val", f"{data}?split=val", "--out", str(tmp_path / "run"),
                 "--epochs", "2", "--steps-per-epoch", "2", "--hidden", "8"]) == 0
    assert [e["epoch"] for e in seen[0]] == [1, 2]           # the history.json of this run
    assert "note: judged 2 epochs\ncheckpoints in" in capsys.readouterr().out
