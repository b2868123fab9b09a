import json
import subprocess
import sys
import threading

import pytest

from dipa_sumo.cli import main

pytestmark = pytest.mark.integration


def test_simulate_roundabout_with_cv_writes_the_three_outputs(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "roundabout_1lane", "--predictor", "cv", "--minutes", "0.5",
                 "--warmup", "30", "--out", str(out)]) == 0
    assert "| cv |" in capsys.readouterr().out
    metrics = json.loads((out / "online_metrics.json").read_text())
    assert metrics["run"]["scenario"] == "roundabout_1lane" and metrics["predictors"]["cv"]["n_instances"] > 0
    assert (out / "predictions.parquet").is_file()
    assert (out / "tracks/roundabout_1lane/seed_0000/vehicle_tracks_000.csv").is_file()
    # a second run into the same folder does not overwrite silently
    assert main(["simulate", "--scenario", "roundabout_1lane", "--predictor", "cv", "--minutes", "0.5",
                 "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err


@pytest.mark.skipif(sys.platform != "linux", reason="prediction workers are forked on Linux only")
def test_in_process_scores_as_the_default_worker_does(tmp_path, capsys):
    from dipa.runtime.cpu import usable_cores

    run = ["simulate", "--scenario", "roundabout_1lane", "--predictor", "cv", "--minutes", "0.5", "--warmup", "30"]
    assert main(run + ["--out", str(tmp_path / "default")]) == 0
    beside = "(in a second process, while SUMO stepped)" in capsys.readouterr().out
    assert beside == (usable_cores() >= 2 and threading.active_count() == 1)
    assert main(run + ["--out", str(tmp_path / "one"), "--in-process"]) == 0
    assert "in a second process" not in capsys.readouterr().out
    for name in ("online_metrics.json", "predictions.parquet"):
        assert (tmp_path / "one" / name).read_bytes() == (tmp_path / "default" / name).read_bytes(), name


@pytest.mark.parametrize("args, message", [
    pytest.param(["--scenario", "roundabout_1lane", "--predictor", "lstm"], "predictor 'lstm': unknown",
                 id="unknown-predictor"),
    pytest.param(["--scenario", "roundabout_1lane", "--predictor", "dipa:/nope.pt"], "checkpoint not found",
                 id="missing-checkpoint"),
    pytest.param(["--scenario", "roundabout_9", "--predictor", "cv"], "unknown scenario 'roundabout_9'",
                 id="unknown-scenario"),
    pytest.param(["--scenario", "roundabout_1lane", "--predictor", "cv", "--minutes", "nan"],
                 "--minutes nan: must be a positive number", id="nan-minutes"),
    pytest.param(["--scenario", "roundabout_1lane", "--predictor", "cv", "--minutes", "inf"],
                 "--minutes inf: must be a positive number", id="inf-minutes"),
    pytest.param(["--scenario", "roundabout_1lane", "--predictor", "cv", "--minutes", "1e9"],
                 "simulated hours, more than 24; pass --force", id="a-typo-sized-run"),
    pytest.param(["--scenario", "roundabout_1lane", "--predictor", "cv", "--warmup", "-5"],
                 "--warmup -5: must be a number of seconds", id="negative-warmup"),
    pytest.param(["--scenario", "roundabout_1lane", "--predictor", "cv", "--predict-every", "0"],
                 "--predict-every 0: must be a positive number", id="no-prediction-interval"),
])
def test_simulate_bad_input(args, message, tmp_path):
    r = subprocess.run([sys.executable, "-m", "dipa_sumo.cli", "simulate", *args, "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr


def test_simulate_uses_the_checkpoints_window_for_every_predictor(tmp_path):
    from dipa.model.checkpoint import save_checkpoint
    from dipa.model.config import DiPAConfig
    from dipa.model.network import DiPA

    ckpt = tmp_path / "m.pt"
    save_checkpoint(ckpt, DiPA(DiPAConfig(history_frames=30, future_frames=50, hidden=8)))
    r = subprocess.run([sys.executable, "-m", "dipa_sumo.cli", "simulate", "--scenario", "roundabout_1lane",
                        "--predictor", f"dipa:{ckpt}", "--predictor", "cv", "--minutes", "0.2", "--warmup", "10",
                        "--out", str(tmp_path / "run")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr      # cv follows the checkpoint's 3 s / 5 s window
    m = json.loads((tmp_path / "run/online_metrics.json").read_text())
    assert m["run"]["future_frames"] == 50


@pytest.mark.parametrize("specs, labels", [
    pytest.param(["dipa", "cv"], ["dipa", "cv"], id="shipped"),
    pytest.param(["dipa:/runs/a/best.pt", "cv:/x/cv.json"], ["dipa:best", "cv:cv"], id="file-stems"),
    pytest.param(["dipa:/runs/a/best.pt", "dipa:/runs/b/best.pt"], ["dipa:a/best", "dipa:b/best"], id="clash"),
])
def test_predictor_labels_are_short(specs, labels):
    from dipa.predictors.specs import predictor_labels

    assert predictor_labels(specs) == labels


def test_help_states_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["generate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "(default: 10.0)" in text and "(default: recording)" in text and "%%" not in text


def test_simulate_scores_conflict_risk_against_what_sumo_realises(tmp_path, capsys):
    import pandas as pd

    out = tmp_path / "run"
    assert main(["simulate", "--scenario", "roundabout_1lane", "--predictor", "cv", "--minutes", "1",
                 "--warmup", "30", "--out", str(out), "--conflicts"]) == 0
    assert "cv conflict risk:" in capsys.readouterr().out
    block = json.loads((out / "online_metrics.json").read_text())["conflicts"]
    cv = block["cv"]
    assert cv["n_pairs"] > 20 and 0 <= cv["n_realised"] <= cv["n_pairs"] and cv["margin_m"] == 0.5
    assert 0.0 <= cv["brier"] <= 1.0 and set(cv["by_type"]) <= {"crossing", "merging", "following", "oncoming"}
    assert "0.5 m" in block["definition"]
    assert cv["ssm"]["thresholds"] == {"TTC": 1.5, "DRAC": 3.4, "PET": 1.0} and cv["ssm"]["n_pairs"] == cv["n_pairs"]
    pairs = pd.read_parquet(out / "conflicts.parquet")
    assert len(pairs) == cv["n_pairs"] and pairs["probability"].between(0, 1).all()
    assert (pairs["realised"] == (pairs["realised_min_distance_m"] <= 0.5)).all()
    tracks = pd.concat(pd.read_csv(f) for f in (out / "tracks").rglob("*_tracks_000.csv"))
    assert set(pairs["track_a"]) <= set(tracks["track_id"].astype(str))      # the exported ids
    from analysis.report import build_report

    text = build_report([out], tmp_path / "report").read_text()
    assert "### Conflict risk" in text and f"| cv | all | {cv['n_pairs']} |" in text
    assert (tmp_path / "report" / "conflicts_run.png").is_file()
    assert (tmp_path / "report" / "risky_pair_run.png").is_file()


def test_threads_default_to_the_online_loops_and_the_flag_sets_them_and_refuses_zero(tmp_path, capsys, monkeypatch):
    import torch

    from dipa_sumo.commands.compute import ENV, ONLINE_THREADS

    monkeypatch.delenv(ENV, raising=False)
    before = torch.get_num_threads()
    run = ["simulate", "--scenario", "t_junction", "--predictor", "cv", "--predictor", "dipa", "--minutes", "0.2",
           "--warmup", "10"]
    try:
        torch.set_num_threads(ONLINE_THREADS + 1)
        assert main(run + ["--out", str(tmp_path / "q")]) == 0
        assert torch.get_num_threads() == ONLINE_THREADS
        assert main(run + ["--out", str(tmp_path / "r"), "--threads", "2"]) == 0
        assert torch.get_num_threads() == 2
        # the thread count changes the speed, and the scores only by float rounding (a sum
        # split over two threads adds in another order)
        one, two = (json.loads((tmp_path / d / "online_metrics.json").read_text())["predictors"] for d in "qr")
        for name in ("cv", "dipa"):
            n = one[name]["n_instances"]
            assert n == two[name]["n_instances"] > 0
            for key in ("minADE", "minFDE", "brier_minFDE"):
                assert one[name][key] == pytest.approx(two[name][key], rel=1e-5), (name, key)
            # a miss is a threshold: rounding may carry one endpoint across 2 m, not more
            assert one[name]["MR"] == pytest.approx(two[name]["MR"], abs=1.01 / n), name
        assert main(["simulate", "--scenario", "t_junction", "--predictor", "cv", "--out", str(tmp_path / "s"),
                     "--threads", "0"]) == 2
        assert "--threads" in capsys.readouterr().err
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("args, message", [
    pytest.param(["--seed", "-1"], "--seed -1: must be a whole number from 0 to 2147483647", id="negative-seed"),
    pytest.param(["--seed", "4294967296"], "--seed 4294967296: must be a whole number", id="seed-past-32-bits"),
    pytest.param(["--predictor", "cv"], "predictor 'cv' is given twice", id="same-predictor-twice"),
])
def test_simulate_refuses_seeds_sumo_cannot_take_and_repeated_predictors(tmp_path, args, message):
    r = subprocess.run([sys.executable, "-m", "dipa_sumo.cli", "simulate", "--scenario", "t_junction", "--predictor",
                        "cv", "--minutes", "0.5", "--out", str(tmp_path / "run"), *args],
                       capture_output=True, text=True)
    assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "run").exists()
