"""The outside predictor in examples/ctra_predictor, installed as a user would install it
(its own pyproject.toml, a wheel into a folder of its own) and named `example` on the
command line: scored offline and online (in a worker and in process), in whatif, report
and study, and fitted by its own script."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import small_recording

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict:
    """The environment of a process in which `example` is installed."""
    root = tmp_path_factory.mktemp("ctra")
    source = shutil.copytree(REPO / "examples" / "ctra_predictor", root / "src")   # builds leave files beside it
    site = root / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--target", str(site), str(source)], check=True, capture_output=True, timeout=300)
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(REPO)])}


def cli(env: dict, *args: str) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "dipa_sumo.cli", *args], capture_output=True, text=True, env=env,
                       cwd=REPO, timeout=600)
    assert r.returncode == 0, r.stderr
    return r


def test_the_installed_plugin_is_scored_offline_beside_cv(installed, tmp_path):
    out = tmp_path / "m.json"
    r = cli(installed, "evaluate", "--predictor", "cv", "--predictor", "example", "--data",
            small_recording(tmp_path / "data"), "--out", str(out), "--conflicts", "--workers", "2")
    assert "| example |" in r.stdout
    m = json.loads(out.read_text())
    assert m["predictors"]["example"]["K"] == 5
    assert m["predictors"]["example"]["source"]["spec"] == "example"
    assert "minFDE" in m["paired"]["differences"]["example"]
    assert m["conflicts"]["example"]["n_pairs"] > 0


def test_the_installed_plugin_is_scored_online_alike_in_a_worker_and_in_process(installed, tmp_path):
    from dipa.runtime.cpu import usable_cores

    runs = {}
    for mode in ("worker", "in-process"):
        r = cli(installed, "simulate", "--scenario", "roundabout_1lane", "--predictor", "cv", "--predictor", "example",
            "--minutes", "0.5", "--warmup", "20", "--seed", "3", "--out", str(tmp_path / mode), "--conflicts",
            *(["--in-process"] if mode == "in-process" else []))
        assert ("in a second process" in r.stdout) == (mode == "worker" and usable_cores() >= 2)
        runs[mode] = json.loads((tmp_path / mode / "online_metrics.json").read_text())
    a, b = (runs[m]["predictors"]["example"] for m in ("worker", "in-process"))
    assert a["n_instances"] == b["n_instances"] > 50 and a["K"] == 5
    assert a["minFDE"] == pytest.approx(b["minFDE"], rel=1e-6)
    pairs = [runs[m]["conflicts"]["example"]["n_pairs"] for m in ("worker", "in-process")]
    assert pairs[0] == pairs[1] > 0
    report = tmp_path / "report"
    cli(installed, "report", str(tmp_path / "worker"), "--out", str(report))
    assert "| example |" in (report / "report.md").read_text()


def test_the_installed_plugin_ranks_whatif_plans(installed, tmp_path):
    cli(installed, "whatif", "--scenario", "roundabout_1lane", "--seed", "1", "--predictor", "example",
        "--decisions", "1", "--minutes", "1", "--warmup", "30", "--out", str(tmp_path))
    result = json.loads((tmp_path / "whatif.json").read_text())
    assert result["predictor"] == "example" and len(result["decisions"]) == 1


def test_its_own_fit_script_writes_parameters_it_then_predicts_with(installed, interaction_dir, tmp_path):
    params = tmp_path / "ctra.json"
    subprocess.run([sys.executable, "-m", "ctra_predictor.fit", "--data", f"interaction:{interaction_dir}?split=train",
                    "--out", str(params)], check=True, env=installed, capture_output=True, timeout=300)
    fitted = json.loads(params.read_text())
    assert len(fitted["priors"]) == 5 and sum(fitted["priors"]) == pytest.approx(1.0)
    assert fitted["spread_m"][-1] > fitted["spread_m"][0] > 0
    out = tmp_path / "m.json"
    cli(installed, "evaluate", "--predictor", "guess=example", "--predictor", f"fitted=example?params={params}",
        "--data", f"interaction:{interaction_dir}?split=test", "--out", str(out))
    paired = json.loads(out.read_text())["paired"]["differences"]["fitted"]
    assert paired["NLL"]["3.0"]["difference"] < 0      # its own fit states a better spread than the guess
