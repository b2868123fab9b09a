"""The commands themselves on a damaged file of each kind they read: one line on stderr and
exit status 2, never a traceback (the readers' fuzz tests cover the many mutations)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import small_recording

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]


def run_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    import os

    return subprocess.run([sys.executable, "-m", "dipa_sumo.cli", *args], capture_output=True, text=True,
                          cwd=REPO, env={**os.environ, **(env or {})}, timeout=300)


def _half(path: Path) -> Path:
    path.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    return path


def _track_csv(tmp: Path) -> list[str]:
    data = small_recording(tmp / "data")
    _half(tmp / "data" / "vehicle_tracks_000.csv")
    return ["evaluate", "--predictor", "cv", "--data", data]


def _checkpoint(tmp: Path) -> list[str]:
    from dipa_sumo.shipped import SHIPPED_MODEL

    (tmp / "m.pt").write_bytes(Path(str(SHIPPED_MODEL)).read_bytes())
    return ["evaluate", "--predictor", f"dipa:{_half(tmp / 'm.pt')}", "--data", small_recording(tmp / "data")]


def _scenario_json(tmp: Path) -> list[str]:
    folder = tmp / "scenarios"
    folder.mkdir()
    (folder / "broken.json").write_text(json.dumps({"format": "dipa-sumo-scenario-v1", "name": "broken",
                                                    "nodes": "x"}))
    return ["simulate", "--scenario", "broken", "--predictor", "cv", "--minutes", "0.2", "--out", str(tmp / "run")]


def _calibration_json(tmp: Path) -> list[str]:
    (tmp / "c.json").write_text('{"behaviour": {"sigma": 7}, "rate_scale": 1}')
    return ["generate", "--scenario", "t_junction", "--minutes", "0.1", "--calibration", str(tmp / "c.json"),
            "--out", str(tmp / "gen")]


def _cv_params(tmp: Path) -> list[str]:
    (tmp / "cv.json").write_text('{"future_frames": 30, "sigma_lon_m": [NaN], "sigma_lat_m": []}')
    return ["evaluate", "--predictor", f"cv:{tmp / 'cv.json'}", "--data", small_recording(tmp / "data")]


def _lanelet2_map(tmp: Path) -> list[str]:
    (tmp / "m.osm").write_text("<osm><node id='1' lat='0' lon='0'/><relation id='3'>"
                               "<tag k='type' v='lanelet'/></relation></osm>")
    return ["import-map", "--lanelet2", str(tmp / "m.osm"), "--name", "fuzzed"]


def _predictions_parquet(tmp: Path) -> list[str]:
    run = tmp / "run"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps({"n_instances": 1, "K": 1, "minADE": 1.0, "minFDE": 1.0, "MR": 0.0,
                                                  "predRMS": {"1.0": 1.0}, "NLL": {"1.0": 1.0},
                                                  "NLL_raw": {"1.0": 1.0}}))
    (run / "metrics.predictions.parquet").write_bytes(b"PAR1" + b"\0" * 100 + b"PAR1")
    return ["report", str(run / "metrics.json"), "--out", str(tmp / "report")]


@pytest.mark.parametrize("damaged", [_track_csv, _checkpoint, _scenario_json, _calibration_json, _cv_params,
                                     _lanelet2_map, _predictions_parquet],
                         ids=["track-csv", "checkpoint", "scenario-json", "calibration-json", "cv-params",
                              "lanelet2-map", "predictions-parquet"])
def test_a_damaged_input_is_one_line_and_exit_2(tmp_path, damaged):
    args = damaged(tmp_path)
    r = run_cli(*args, env={"DIPA_SUMO_SCENARIOS": str(tmp_path / "scenarios"),
                            "DIPA_SUMO_CACHE": str(tmp_path / "cache")})
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_a_damaged_cache_entry_is_rebuilt_and_the_command_succeeds(tmp_path):
    data = small_recording(tmp_path / "data")
    env = {"DIPA_SUMO_CACHE": str(tmp_path / "cache")}
    first = run_cli("evaluate", "--predictor", "cv", "--data", data, env=env)
    (entry,) = (tmp_path / "cache" / "instances").glob("*.npz")
    _half(entry)
    again = run_cli("evaluate", "--predictor", "cv", "--data", data, env=env)
    assert first.returncode == again.returncode == 0 and again.stdout == first.stdout
