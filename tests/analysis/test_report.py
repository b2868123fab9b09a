import json

import pytest

from analysis import plots
from analysis.report import build_report
from dipa.errors import UserInputError
from dipa_sumo.cli import main

pytestmark = pytest.mark.integration


def test_report_writes_pngs_and_embeds_them(online_run, tmp_path):
    report = build_report([online_run[0]], tmp_path)
    text = report.read_text()
    for png in ("metrics_vs_horizon.png", f"timeline_{online_run[0].name}.png", f"scenes_{online_run[0].name}.png",
                f"kn_tradeoff_{online_run[0].name}.png"):
        assert (tmp_path / png).stat().st_size > 10_000
        assert f"]({png})" in text
    assert "| cv |" in text and "| dipa |" in text and "minFDE (m)" in text


def test_report_refuses_to_overwrite_and_rejects_unknown_folders(online_run, tmp_path, capsys):
    assert main(["report", str(online_run[0]), "--out", str(tmp_path)]) == 0
    assert main(["report", str(online_run[0]), "--out", str(tmp_path)]) == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(UserInputError, match=r"holds no online_metrics\.json"):
        build_report([empty], tmp_path / "r2")


def test_report_reads_evaluate_json(tmp_path):
    metrics = {"n_instances": 3, "K": 1, "minADE": 1.0, "minFDE": 2.0, "MR": 0.5, "brier_minFDE": 2.0,
               "predRMS": {"1.0": 0.5, "2.0": 1.0}, "NLL": {"1.0": 1.0, "2.0": 2.0},
               "NLL_raw": {"1.0": 1.0, "2.0": 2.0}, "units": {}}
    (tmp_path / "cv.json").write_text(json.dumps(metrics))
    report = build_report([tmp_path / "cv.json"], tmp_path / "out")
    assert "| cv | 3 | 1 | 0.500 | 1.000 |" in report.read_text()


def _training_run(folder, fde, seed=0, hidden=64):
    folder.mkdir(parents=True)
    epochs = [{"epoch": i + 1, "train_loss": 3.0 - i, "val": {"minADE": v / 2, "minFDE": v, "n_instances": 40,
                                                              "NLL": {"3.0": 1.0}}} for i, v in enumerate(fde)]
    (folder / "history.json").write_text(json.dumps({"epochs": epochs, "val_instances": 40}))
    (folder / "config.json").write_text(json.dumps({"model": {"hidden": hidden}, "train": {"seed": seed},
                                                    "data": {"files": {"a.csv": "0"}}}))
    return folder


def test_report_compares_training_runs_with_mean_and_spread_of_best_epochs(tmp_path):
    a = _training_run(tmp_path / "seed0", [1.0, 0.8, 0.9])
    b = _training_run(tmp_path / "seed1", [1.2, 0.6], seed=1)
    text = build_report([a, b], tmp_path / "out").read_text()
    assert "| seed0 | 1.000 | 0.800 | 0.900 | 0.800 |" in text
    assert "| seed1 | 1.200 | 0.600 |  | 0.600 |" in text
    assert "| mean ± std of seed0, seed1 (seeds of one recipe) |" in text
    assert "| 0.700 ± 0.141 |" in text                        # mean 0.7, sample std sqrt(0.02)
    assert "Best epoch 2 of 3 (kept as best.pt): validation minFDE 0.800 m" in text


def test_runs_of_different_recipes_are_not_averaged(tmp_path):
    a = _training_run(tmp_path / "small", [1.0], hidden=16)
    b = _training_run(tmp_path / "large", [0.6], seed=1)
    c = _training_run(tmp_path / "large_again", [0.8], seed=2)
    text = build_report([a, b, c], tmp_path / "out").read_text()
    assert "mean ± std of large, large_again" in text and "| 0.700 ± 0.141 |" in text
    assert "small," not in text and "of small" not in text


def test_report_draws_a_toy_fork_experiment(tmp_path):
    folder = tmp_path / "toy"
    folder.mkdir(parents=True)
    outcome = {"left_ade_m": 0.2, "right_ade_m": 0.3, "left_mass": 0.71, "data_left_share": 0.7}
    (folder / "results.json").write_text(json.dumps({
        "outcomes": [{"variant": v, **outcome} for v in ("dipa", "standard-nll")], "epochs": 5, "seed": 0}))
    text = build_report([folder], tmp_path / "out").read_text()
    assert "## Toy fork: toy" in text and "| dipa | 0.20 | 0.30 | 0.71 | 0.70 |" in text
    assert (tmp_path / "out" / "toy_fork_toy.png").is_file()


def test_report_reads_a_calibration_and_its_trials(tmp_path):
    calib = tmp_path / "calib.json"
    calib.write_text(json.dumps({"scenario": "roundabout_1lane", "behaviour": {"speed_factor": 0.5}, "rate_scale": 0.4,
                                 "score": 3.0, "uncalibrated_score": 9.0, "plan": {"seed": 0}}))
    (tmp_path / "calib.json.trials.json").write_text(json.dumps({"trials": [
        {"params": {"speed_factor": 1.0, "rate_scale": 1.0}, "score": 9.0},
        {"params": {"speed_factor": 0.5, "rate_scale": 0.4}, "score": 3.0}]}))
    text = build_report([calib], tmp_path / "out").read_text()
    assert "Realism score 9.00 uncalibrated -> 3.00 calibrated (seed 0)." in text
    assert "| speed_factor | 1 | 0.5 |" in text and "| rate_scale | 1 | 0.4 |" in text
    assert (tmp_path / "out" / "calibration_calib.png").is_file()


def test_report_names_a_calibrations_pooled_and_held_out_seeds(tmp_path):
    calib = tmp_path / "pooled.json"
    calib.write_text(json.dumps({"scenario": "roundabout_1lane", "behaviour": {"speed_factor": 0.5}, "rate_scale": 0.4,
                                 "score": 3.0, "uncalibrated_score": 9.0, "search_seeds": [0, 1],
                                 "held_out_seeds": [2, 3], "held_out_score": 3.5,
                                 "held_out_uncalibrated_score": 9.5, "plan": {"seed": 0}}))
    text = build_report([calib], tmp_path / "out").read_text()
    assert "3.00 calibrated (seeds 0-1); held-out seeds 2-3: 9.50 -> 3.50." in text


def test_report_summarises_generated_shards_on_their_map(tmp_path):
    from cosim.generation import ShardTask, generate_shard

    generate_shard(ShardTask("t_junction", 0, 0.2, str(tmp_path / "data"), warmup_s=20.0))
    text = build_report([tmp_path / "data"], tmp_path / "out").read_text()
    assert "## Synthetic data: data" in text and "| t_junction/seed_0000 | recording | 0.2 |" in text
    assert (tmp_path / "out" / "shard_data.png").is_file()


def test_report_reads_whatif_and_cv_parameters(tmp_path):
    from dipa_sumo.shipped import SHIPPED_CV

    folder = tmp_path / "whatif"
    folder.mkdir(parents=True)
    candidate = {"plan": "stop", "target_mps": 0.0, "predicted_risk": 0.25, "predicted_least_distance_m": 3.0,
                 "unconditioned": {"predicted_risk": 0.25, "predicted_least_distance_m": 3.0},
                 "realised": {"min_distance_m": 1.5, "conflict": False, "ego_collided": False}}
    both = {"conditioned": 0.5, "unconditioned": 0.5}
    (folder / "whatif.json").write_text(json.dumps({
        "scenario": "roundabout_1lane", "seed": 0, "predictor": "cv", "reads_plans": False, "definition": "d",
        "rank_agreement": both, "rank_agreement_ci95": {"conditioned": [0.5, 0.5], "unconditioned": [0.5, 0.5]},
        "decisions_with_agreement": {"conditioned": 1, "unconditioned": 1},
        "decisions": [{"ego": "a", "time_s": 61.0, "ego_speed_mps": 7.0, "candidates": [candidate],
                       "rank_agreement": both}]}))
    text = build_report([folder, SHIPPED_CV], tmp_path / "out").read_text()
    assert "| a | 61.0 | 7.0 | 0.25 / 1.5 m | 0.50 |" in text
    assert "- Mean rank agreement, unconditioned: 0.50 (95 % interval 0.50 to 0.50) over 1 decisions." in text
    assert "cv reads no plan" in text and (tmp_path / "out" / "rank_agreement_whatif.png").is_file()
    assert "![predicted risk against realised closeness](whatif_whatif.png)" in text
    fig = plots.plot_whatif(json.loads((folder / "whatif.json").read_text()), tmp_path / "w.png")
    assert list(fig.axes[0].lines[0].get_xdata()) == [0.25] and list(fig.axes[0].lines[0].get_ydata()) == [1.5]
    assert "## Constant-velocity parameters: cv_synthetic" in text and "| spread along the heading (m) |" in text


def test_runs_whose_folders_share_a_name_get_their_own_figures(tmp_path):
    a = _training_run(tmp_path / "A" / "run", [1.0, 0.8])
    b = _training_run(tmp_path / "B" / "run", [2.0, 1.5])
    text = build_report([a, b], tmp_path / "out").read_text()
    assert "## Training: A/run" in text and "## Training: B/run" in text
    assert (tmp_path / "out" / "training_A--run.png").is_file() and (tmp_path / "out" / "training_B--run.png").is_file()
    assert "| A/run |" in text and "| B/run |" in text


def test_the_same_run_twice_is_refused(tmp_path):
    a = _training_run(tmp_path / "run", [1.0])
    with pytest.raises(UserInputError, match="given more than once"):
        build_report([a, tmp_path / "." / "run"], tmp_path / "out")


@pytest.mark.parametrize("damage", [
    pytest.param(lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), id="truncated"),
    pytest.param(lambda p: p.write_bytes(b""), id="empty"),
    pytest.param(lambda p: p.write_bytes(b"PAR1 not parquet at all"), id="garbage"),
])
def test_a_damaged_predictions_file_is_one_line_and_leaves_no_half_report(online_run, tmp_path, damage, capsys):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(online_run[0], run)
    damage(run / "predictions.parquet")
    out = tmp_path / "report"
    assert main(["report", str(run), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "predictions.parquet: not a readable" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("fde", [[1.0], [1.0, 0.8], [1.0 - 0.01 * e for e in range(30)]],
                         ids=["one-epoch", "two-epochs", "thirty-epochs"])
def test_training_figures_tick_whole_epochs(tmp_path, fde):
    history = json.loads((_training_run(tmp_path / "run", fde) / "history.json").read_text())["epochs"]
    fig = plots.plot_training(history, tmp_path / "t.png", "two epochs")
    for ax in fig.axes:
        ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
        assert ticks and all(float(t).is_integer() for t in ticks), ticks


@pytest.mark.parametrize("offroad, drawn", [
    pytest.param([0.2, 0.1], {"L_spatial", "L_MSE", "L_dist", "off-road W_n"}, id="map-aware"),
    pytest.param([0.0, 0.0], {"L_spatial", "L_MSE", "L_dist"}, id="map-free-zero-term-left-out"),
])
def test_training_figure_draws_the_off_road_term_a_run_has(tmp_path, offroad, drawn):
    history = json.loads((_training_run(tmp_path / "run", [1.0, 0.8]) / "history.json").read_text())["epochs"]
    for epoch, value in zip(history, offroad):
        epoch["loss_terms"] = {"spatial": 1.0, "mse": 0.5, "dist": 0.2, "offroad": value}
    fig = plots.plot_training(history, tmp_path / "t.png", "off-road")
    assert {t.get_text() for t in fig.axes[0].get_legend().get_texts()} == drawn | {"total"}


def test_two_checkpoints_named_best_pt_stay_two_rows_with_their_intervals(tmp_path, capsys):
    from dipa.model.checkpoint import save_checkpoint
    from dipa.model.network import DiPA, DiPAConfig
    from tests.conftest import small_recording

    specs = []
    for run in ("seed0", "seed1"):
        (tmp_path / run).mkdir()
        save_checkpoint(tmp_path / run / "best.pt", DiPA(DiPAConfig(hidden=8)))
        specs += ["--predictor", f"dipa:{tmp_path / run / 'best.pt'}"]
    out = tmp_path / "m.json"
    assert main(["evaluate", *specs, "--data", small_recording(tmp_path / "data"), "--out", str(out)]) == 0
    text = build_report([out], tmp_path / "report").read_text()
    assert "| dipa:seed0/best |" in text and "| dipa:seed1/best |" in text
    assert "Paired differences of `m`" in text and "dipa:seed1/best: minADE" in text
    legend = [t.get_text() for t in plots.plot_horizon(json.loads(out.read_text())["predictors"], tmp_path / "h.png")
              .axes[0].get_legend().get_texts()]
    assert legend == ["dipa:seed0/best", "dipa:seed1/best"]
