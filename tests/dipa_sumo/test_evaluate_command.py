import json
import subprocess
import sys

import pytest

from dipa_sumo.cli import main
from tests.conftest import small_recording

pytestmark = pytest.mark.integration


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dipa_sumo.cli", *args], capture_output=True, text=True)


def test_evaluate_cv_on_real_excerpts_writes_table_and_json(interaction_dir, tmp_path, capsys):
    out = tmp_path / "metrics.json"
    assert main(["evaluate", "--predictor", "cv", "--data", f"interaction:{interaction_dir}",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "predRMS@3.0s (m)" in printed and "| cv |" in printed
    result = json.loads(out.read_text())["predictors"]["cv"]
    for key in ("n_instances", "K", "minADE", "minFDE", "MR", "brier_minFDE", "predRMS", "NLL", "NLL_raw", "units"):
        assert key in result
    assert list(result["NLL"]) == ["1.0", "2.0", "3.0"] and result["K"] == 1
    assert result["n_instances"] > 1000 and 0 < result["minADE"] < result["minFDE"]
    assert all(v >= -2.7676 for v in result["NLL"].values())


def test_evaluate_refuses_to_overwrite(interaction_dir, tmp_path):
    out = tmp_path / "metrics.json"
    out.write_text("{}")
    r = run_cli("evaluate", "--predictor", "cv", "--data", f"interaction:{interaction_dir}", "--out", str(out))
    assert r.returncode == 2 and "--overwrite" in r.stderr and out.read_text() == "{}"


@pytest.mark.parametrize("data, predictor, extra, message", [
    pytest.param("nope:x", "cv", (), "unknown scheme 'nope'", id="unknown-scheme"),
    pytest.param("interaction:/does/not/exist", "cv", (), "no such file or directory", id="missing-path"),
    pytest.param("interaction:x?split=holdout", "cv", (), "query keys are split=train|val|test", id="bad-split"),
    pytest.param("interaction:x", "lstm", (), "predictor 'lstm': unknown", id="unknown-predictor"),
    # settings that would crash the process or the machine
    pytest.param("interaction:x", "cv", ("--threads", "100000"), "only slow torch down", id="absurd-threads"),
    pytest.param("interaction:x", "cv", ("--workers", "100000"), "local worker processes only share them",
                 id="absurd-workers"),
    pytest.param("interaction:x", "cv", ("--seed", "-1"), "--seed -1: must be a whole number from 0 to 2147483647",
                 id="negative-seed"),
    pytest.param("interaction:x", "cv", ("--seed", "4294967296"), "--seed 4294967296: must be a whole number",
                 id="seed-past-32-bits"),
])
def test_bad_input_is_one_line_exit_2(data, predictor, extra, message, tmp_path):
    if data.endswith(":x"):
        (tmp_path / "vehicle_tracks_000.csv").write_text(
            "track_id,frame_id,timestamp_ms,x,y,vx,vy,psi_rad,length,width\n" +
            "".join(f"1,{f},{f * 100},{f * 0.1},0,1,0,0,4,2\n" for f in range(1, 50)))
        data = data.replace(":x", f":{tmp_path}")
    r = run_cli("evaluate", "--predictor", predictor, "--data", data, *extra)
    assert r.returncode == 2, r.stderr
    assert message in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bare_dipa_is_the_shipped_model_under_a_short_label(interaction_dir, tmp_path, capsys):
    out = tmp_path / "metrics.json"
    assert main(["evaluate", "--predictor", "dipa", "--data", f"interaction:{interaction_dir}?split=test",
                 "--out", str(out)]) == 0
    assert "| dipa |" in capsys.readouterr().out
    assert json.loads(out.read_text())["predictors"]["dipa"]["K"] == 6


@pytest.mark.parametrize("k_n", ["5", "-3", "nan"], ids=["above-one", "negative", "nan"])
def test_k_n_outside_zero_one_is_refused(interaction_dir, tmp_path, capsys, k_n):
    assert main(["evaluate", "--predictor", "dipa", "--data", f"interaction:{interaction_dir}",
                 "--k-n", k_n]) == 2
    assert "--k-n" in capsys.readouterr().err


def test_evaluate_keeps_world_predictions_that_report_draws_on_the_real_map(interaction_dir, tmp_path):
    from analysis.report import build_report
    from dipa.io.prediction_file import read_prediction_metadata, read_predictions

    out = tmp_path / "metrics.json"
    data = f"interaction:{interaction_dir / 'recorded_trackfiles' / 'DR_DEU_Roundabout_OF'}?split=test"
    assert main(["evaluate", "--predictor", "dipa", "--predictor", "cv", "--data", data, "--out", str(out)]) == 0
    predictions = tmp_path / "metrics.predictions.parquet"
    meta = read_prediction_metadata(predictions)
    assert meta["maps"] == {"recorded_trackfiles/DR_DEU_Roundabout_OF/000":
                            str((interaction_dir / "maps" / "DR_DEU_Roundabout_OF.osm").resolve())}
    dipa = read_predictions(predictions, "dipa")
    n = json.loads(out.read_text())["predictors"]["dipa"]["n_instances"]
    assert len(dipa.frame) == n and dipa.means.shape[1:] == (6, 30, 2)
    assert 950 < dipa.means[:, :, 0].mean() < 1050                   # world metres, not the target frame
    text = build_report([out], tmp_path / "report").read_text()
    assert "on its map `DR_DEU_Roundabout_OF.osm`" in text and (tmp_path / "report" / "scenes_metrics.png").is_file()


def test_evaluate_scores_conflict_risk_on_a_real_recording(interaction_dir, tmp_path, capsys):
    import pandas as pd

    out = tmp_path / "m.json"
    data = f"interaction:{interaction_dir / 'recorded_trackfiles' / 'DR_DEU_Roundabout_OF'}"
    assert main(["evaluate", "--predictor", "cv", "--data", data, "--out", str(out), "--conflicts"]) == 0
    assert "cv conflict risk:" in capsys.readouterr().out
    block = json.loads(out.read_text())["conflicts"]["cv"]
    pairs = pd.read_parquet(tmp_path / "m.conflicts.parquet")
    assert block["n_pairs"] == len(pairs) > 100 and pairs["scene"].str.contains("DR_DEU_Roundabout_OF").all()


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["process", "ray"])
def test_parallel_evaluation_scores_what_one_process_scores(interaction_dir, tmp_path, backend):
    if backend == "ray":
        pytest.importorskip("ray", reason="Ray is in the test extra; not installed here")
    data = f"interaction:{interaction_dir}?split=test"
    one, many = tmp_path / "one.json", tmp_path / "many.json"
    assert main(["evaluate", "--predictor", "dipa", "--data", data, "--out", str(one)]) == 0
    assert main(["evaluate", "--predictor", "dipa", "--data", data, "--out", str(many), "--workers", "2",
                 "--backend", backend]) == 0
    a, b = (json.loads(f.read_text())["predictors"]["dipa"] for f in (one, many))
    assert b["n_instances"] == a["n_instances"]
    for key in ("minADE", "minFDE", "MR", "brier_minFDE"):
        assert b[key] == pytest.approx(a[key], rel=1e-5), key
    assert b["NLL"] == pytest.approx(a["NLL"], rel=1e-5)
    from dipa.io.prediction_file import read_predictions
    assert len(read_predictions(tmp_path / "many.predictions.parquet", "dipa").frame) == a["n_instances"]


def inflated_checkpoint(path, factor: float = 1e30):
    """The shipped model with every weight multiplied by `factor`: finite weights whose
    predictions overflow."""
    import torch

    from dipa_sumo.shipped import SHIPPED_MODEL

    payload = torch.load(str(SHIPPED_MODEL), map_location="cpu", weights_only=True)
    payload["state_dict"] = {k: v * factor for k, v in payload["state_dict"].items()}
    torch.save(payload, path)
    return path


def test_a_predictor_returning_nan_is_an_error_naming_it_never_a_hit(tmp_path):
    data = small_recording(tmp_path)
    ckpt = inflated_checkpoint(tmp_path / "inflated.pt")
    r = run_cli("evaluate", "--predictor", f"dipa:{ckpt}", "--data", data, "--out", str(tmp_path / "m.json"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "predictor 'dipa:inflated' returned NaN or infinite values" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "m.json").exists()


def test_the_same_predictor_twice_is_refused_not_written_twice(tmp_path):
    r = run_cli("evaluate", "--predictor", "cv", "--predictor", "cv", "--data", small_recording(tmp_path))
    assert r.returncode == 2 and "predictor 'cv' is given twice" in r.stderr


def test_two_evaluations_into_one_file_do_not_both_run(tmp_path):
    from dipa.io.atomic import exclusive_output

    out = tmp_path / "same.json"
    with exclusive_output(out, file=True):
        r = run_cli("evaluate", "--predictor", "cv", "--data", small_recording(tmp_path), "--out", str(out))
    assert r.returncode == 2 and "another run (process" in r.stderr and not out.exists()


def test_evaluate_gives_off_road_rates_where_the_recording_has_a_map(interaction_dir, tmp_path, capsys):
    out = tmp_path / "m.json"
    assert main(["evaluate", "--predictor", "cv", "--data", f"interaction:{interaction_dir}?split=test",
                 "--out", str(out)]) == 0
    m = json.loads(out.read_text())["predictors"]["cv"]
    # the realised futures leave the lanelets (plus 0.5 m) far less often than a straight line does
    assert 0.0 < m["offroad_rate_realised"] < m["offroad_rate"] < 1.0
    assert "| off-road | off-road (realised) |" in capsys.readouterr().out


def test_a_recording_without_a_map_has_no_off_road_rates_and_says_so(tmp_path, capsys):
    out = tmp_path / "m.json"
    assert main(["evaluate", "--predictor", "cv", "--data", small_recording(tmp_path / "data"),
                 "--out", str(out)]) == 0
    m = json.loads(out.read_text())["predictors"]["cv"]
    assert m["offroad_rate"] is None and m["offroad_rate_realised"] is None
    assert "no lanelet2 map found for it" in capsys.readouterr().out


def test_plain_cv_uses_the_shipped_parameters_and_fitting_on_the_scored_data_is_warned_of(tmp_path, capsys):
    data = small_recording(tmp_path / "data")
    out = tmp_path / "m.json"
    assert main(["evaluate", "--predictor", "cv", "--data", data, "--out", str(out)]) == 0
    assert "uses the shipped constant-velocity parameters" in capsys.readouterr().out
    source = json.loads(out.read_text())["predictors"]["cv"]["source"]
    assert source["spec"].endswith("cv_synthetic.json") and source["fit_on"] is None
    assert main(["evaluate", "--predictor", "cv", "--data", data, "--fit", data]) == 0
    assert "warning: --fit names the evaluated data itself" in capsys.readouterr().out
