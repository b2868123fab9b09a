import json
import re

import pytest

from dipa_sumo.cli import main

pytestmark = [pytest.mark.integration, pytest.mark.slow]


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    from cosim.generation import ShardTask, generate_shard

    out = tmp_path_factory.mktemp("synth")
    generate_shard(ShardTask("roundabout_1lane", 0, 1.0, str(out), warmup_s=30.0))
    return out


def test_augmentation_end_to_end_with_report(interaction_dir, synthetic, tmp_path, capsys):
    r = interaction_dir / "recorded_trackfiles" / "DR_DEU_Roundabout_OF"
    out = tmp_path / "aug"
    assert main(["experiment", "augmentation", "--real", f"interaction:{r}?split=train",
                 "--val", f"interaction:{r}?split=val&hz=5", "--test", f"interaction:{r}?split=test&hz=5",
                 "--synthetic", f"sumo:{synthetic}", "--out", str(out), "--budget", "4", "--epochs", "2",
                 "--seeds", "0,1", "--threads", "1"]) == 0
    results = json.loads((out / "results.json").read_text())
    assert results["plan"]["seeds"] == [0, 1] and results["test"].endswith("split=test&hz=5")
    arms = {s["arm"]: s for s in results["summary"]}
    assert set(arms) == {"cv (fitted on real)", "real only", "mix", "pretrain + fine-tune", "synthetic only"}
    assert all(arms[a]["n_seeds"] == 2 for a in arms if a != "cv (fitted on real)")
    assert "mean ± std over seeds" in (out / "table.md").read_text()
    assert main(["report", str(out), "--out", str(tmp_path / "report")]) == 0
    assert (tmp_path / "report" / "augmentation_aug.png").stat().st_size > 10_000


def test_folds_in_two_worker_processes_give_the_runs_of_one(interaction_dir, synthetic, tmp_path, capfd):
    r = interaction_dir / "recorded_trackfiles" / "DR_DEU_Roundabout_OF"
    common = ["experiment", "augmentation", "--real", f"interaction:{r}?split=train",
              "--val", f"interaction:{r}?split=val&hz=2", "--test", f"interaction:{r}?split=test&hz=2",
              "--synthetic", f"sumo:{synthetic}", "--budget", "2", "--epochs", "1", "--seeds", "0,1",
              "--folds", "1,3", "--threads", "1"]
    assert main(common + ["--out", str(tmp_path / "two"), "--jobs", "2"]) == 0
    # four seeds' runs on two workers: a reused worker's lines name the fold and seed it runs now
    starts = re.findall(r"\[fold (\d) seed (\d)\] \[fold (\d), seed (\d)", capfd.readouterr().out)
    assert len(starts) == 16 and all(a == c and b == d for a, b, c, d in starts)
    assert main(common + ["--out", str(tmp_path / "one")]) == 0
    two, one = (json.loads((tmp_path / d / "results.json").read_text()) for d in ("two", "one"))
    assert [(x["arm"], x["fold"]) for x in two["rows"]] == [(x["arm"], x["fold"]) for x in one["rows"]]
    assert [x["metrics"]["minFDE"] for x in two["rows"]] == [x["metrics"]["minFDE"] for x in one["rows"]]
    assert {x["fold"] for x in two["rows"]} == {1, 3} and two["folds"] == [1, 3]
    assert (tmp_path / "two" / "runs" / "fold3" / "pretrain_finetune-dipa-seed0" / "best.pt").exists()
    # each fold is evaluated on its own test blocks
    assert len({x["metrics"]["n_instances"] for x in two["rows"]}) == 2
    assert "2 cross-validation folds" in (tmp_path / "two" / "table.md").read_text()


@pytest.mark.parametrize("flag, value, message", [
    pytest.param("--seeds", "0,x", "--seeds '0,x': expected comma-separated whole numbers", id="bad-seeds"),
    pytest.param("--variants", "dipa,best", "--variants 'dipa,best'", id="unknown-variant"),
    pytest.param("--mix-share", "1", "--mix-share 1.0: must be strictly between 0 and 1", id="mix-of-one"),
    pytest.param("--folds", "0,5", "--folds '0,5': folds are 0 to 4", id="fold-out-of-range"),
    pytest.param("--jobs", "0", "--jobs 0: expected a whole number of at least 1", id="no-jobs"),
    pytest.param("--arms", "pretrain_finetune", "pretrain_finetune fine-tunes the synthetic_only model",
                 id="fine-tuning-without-its-pre-training"),
    pytest.param("--arms", "everything", "--arms 'everything': expected comma-separated arms", id="unknown-arm"),
    pytest.param("--offroad-loss", "nan", "--offroad-loss nan: must be 0 (off) or a positive weight",
                 id="nan-offroad"),
    pytest.param("--offroad-loss", "-2", "--offroad-loss -2.0: must be 0 (off) or a positive weight",
                 id="negative-offroad"),
])
def test_augmentation_rejects_bad_options_in_one_line(tmp_path, capsys, flag, value, message):
    code = main(["experiment", "augmentation", "--real", "interaction:x", "--val", "interaction:x",
                 "--synthetic", "sumo:y", "--out", str(tmp_path), flag, value])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_paper_tables_runs_both_arms_for_map_free_and_map_aware_variants(interaction_dir, synthetic, tmp_path):
    r = interaction_dir / "recorded_trackfiles" / "DR_DEU_Roundabout_OF"
    out = tmp_path / "paper"
    assert main(["experiment", "paper-tables", "--real", f"interaction:{r}?split=train",
                 "--val", f"interaction:{r}?split=val&hz=2", "--test", f"interaction:{r}?split=test&hz=2",
                 "--synthetic", f"sumo:{synthetic}", "--out", str(out), "--budget", "2", "--epochs", "1",
                 "--seeds", "0", "--folds", "1", "--variants", "dipa,standard-nll,dipa+map", "--threads", "1"]) == 0
    results = json.loads((out / "results.json").read_text())
    runs = {(x["arm"], x["variant"]) for x in results["rows"] if x["variant"] != "cv"}
    assert runs == {(arm, v) for arm in ("synthetic only", "pretrain + fine-tune")
                    for v in ("dipa", "standard-nll", "dipa+map")}
    assert all(x["metrics"]["offroad_rate"] is not None for x in results["rows"])      # the recording has a map
    paper = (out / "paper_table.md").read_text()
    assert "| dipa+map | 1 |" in paper and "DiPA's minFDE below standard-nll's" in paper
    assert "dipa+map below dipa in" in paper


def test_a_second_experiment_on_a_folder_in_use_stops_in_one_line(interaction_dir, synthetic, tmp_path, capsys):
    # both would pass the overwrite check at their start; the later would replace the
    # earlier's results.json when it ends
    from dipa.io.atomic import exclusive_output

    r = interaction_dir / "recorded_trackfiles" / "DR_DEU_Roundabout_OF"
    with exclusive_output(tmp_path):          # a run in this process holds the folder
        code = main(["experiment", "augmentation", "--real", f"interaction:{r}?split=train",
                     "--val", f"interaction:{r}?split=val&hz=2", "--synthetic", f"sumo:{synthetic}",
                     "--out", str(tmp_path), "--budget", "2", "--epochs", "1", "--seeds", "0", "--threads", "1"])
    err = capsys.readouterr().err
    assert code == 2 and "is writing there; wait for it to end or choose another --out" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "results.json").exists()
