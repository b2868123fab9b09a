"""`dipa-sumo study`: its seeds, its mistakes in one line, and its report."""

import pytest

from dipa.errors import UserInputError
from dipa_sumo.cli import main
from dipa_sumo.commands.study import parse_seeds


@pytest.mark.parametrize("text, seeds", [
    pytest.param("0-7", tuple(range(8)), id="range"),
    pytest.param("0,2,5", (0, 2, 5), id="list"),
    pytest.param("0-2,8", (0, 1, 2, 8), id="both"),
])
def test_seeds(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["3-1", "a", "1,1", ""])
def test_bad_seeds_are_refused(text):
    with pytest.raises(UserInputError, match="--seeds"):
        parse_seeds(text)


def test_study_writes_one_report_with_intervals(tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["study", "--scenario", "roundabout_1lane", "--seeds", "0-1", "--minutes", "0.3", "--warmup", "10",
                 "--predictor", "cv", "--predictor", "dipa", "--out", str(out), "--workers", "2"]) == 0
    assert "2 of 2 runs done" in capsys.readouterr().out
    text = (out / "study.md").read_text()
    assert "## roundabout_1lane" in text and "paired differences from cv" in text and "| dipa |" in text
    assert (out / "study_ranking.png").is_file() and (out / "study_horizon_pooled.png").is_file()


def test_an_unknown_scenario_is_one_line(tmp_path, capsys):
    assert main(["study", "--scenario", "nowhere", "--predictor", "cv", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "nowhere" in err and len(err.strip().splitlines()) == 1


def test_a_predictor_that_cannot_load_is_one_line_before_any_run(tmp_path, capsys):
    out = tmp_path / "study"
    assert main(["study", "--scenario", "t_junction", "--predictor", f"dipa:{tmp_path / 'missing.pt'}",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "missing.pt" in err and len(err.strip().splitlines()) == 1 and not out.exists()
