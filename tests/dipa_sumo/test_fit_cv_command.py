import json

from dipa_sumo.cli import main


def test_fit_cv_writes_parameters_that_cv_file_predictor_reads(interaction_dir, tmp_path, capsys):
    params = tmp_path / "cv.json"
    assert main(["fit-cv", "--data", f"interaction:{interaction_dir}?split=train", "--out", str(params)]) == 0
    fitted = json.loads(params.read_text())
    assert fitted["future_frames"] == 30 and len(fitted["sigma_lon_m"]) == 30
    assert fitted["sigma_lon_m"][-1] > fitted["sigma_lon_m"][0] > 0
    out = tmp_path / "m.json"
    assert main(["evaluate", "--predictor", f"cv:{params}", "--data", f"interaction:{interaction_dir}?split=test",
                 "--out", str(out)]) == 0
    assert json.loads(out.read_text())["predictors"]["cv:cv"]["K"] == 1


def test_unwritable_output_is_one_line_and_exit_2(interaction_dir, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("keep me")
    code = main(["fit-cv", "--data", f"interaction:{interaction_dir}", "--out", str(blocker / "cv.json")])
    err = capsys.readouterr().err
    assert code == 2 and "error:" in err and len(err.strip().splitlines()) == 1
    assert blocker.read_text() == "keep me"
