"""Outside predictors: specs and labels, `py:` code loaded without installing, the
conversion of trajectories to a mixture, and the one-line errors of a plugin that raises,
returns something else, or predicts another window."""

import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from dipa.errors import UserInputError
from dipa.eval import metrics
from dipa.prediction import TrajectoryPrediction
from dipa.predictors.plugins import PluginFailed, load_plugin, parse_options
from dipa.predictors.specs import labelled_specs, split_label
from dipa_sumo.shipped import SHIPPED_CV
from tests.conftest import small_recording

PLUGIN = textwrap.dedent('''
    import torch
    from dipa.prediction import PredictionWindow, TrajectoryPrediction


    class Still:
        """K copies of standing still, the last a metre ahead: real enough to score."""

        def __init__(self, k=2, future_frames=30, dt=0.1, fail=False):
            self.k, self.fail = k, fail
            self.window = PredictionWindow(None, future_frames, dt)

        def predict(self, batch, targets_only=False):
            if self.fail:
                raise ValueError("the model file is corrupt")
            h = batch.history[:, :1] if targets_only else batch.history
            b, a = h.shape[:2]
            paths = h[:, :, -1:, None, :2].expand(b, a, self.k, self.window.future_frames, 2).clone()
            paths[:, :, -1, :, 0] += 1.0
            return TrajectoryPrediction(paths, torch.full((b, a, self.k), 1.0 / self.k), 0.7)


    def make(**options):
        return Still(**options)


    def broken_factory():
        raise RuntimeError("weights not found")


    def not_a_predictor():
        return object()


    class Lying(Still):
        def predict(self, batch, targets_only=False):
            return "a guess"


    def lying():
        return Lying()
''')


@pytest.fixture
def plugin_file(tmp_path) -> Path:
    path = tmp_path / "my_plugin.py"
    path.write_text(PLUGIN)
    return path


def test_trajectories_become_a_mixture_with_their_stated_spread():
    paths = torch.arange(12, dtype=torch.float32).reshape(1, 1, 2, 3, 2)
    gmm = TrajectoryPrediction(paths, torch.tensor([[[0.25, 0.75]]]), torch.tensor([0.1, 0.2, 0.3])).to_mixture()
    assert torch.equal(gmm.means, paths)
    assert gmm.scales[0, 0, 1, 2].tolist() == pytest.approx([0.3, 0.3])     # step 3's spread, on x and y
    assert gmm.weights.tolist() == [[[0.25, 0.75]]] and not gmm.rho.any()


def test_the_nll_of_a_trajectory_on_the_truth_is_that_of_its_spread():
    # one mode on the realised path, spread 0.5 m: density 1 / (2 pi 0.25) at every step
    gt = torch.zeros(1, 4, 2, dtype=torch.float64)
    gmm = TrajectoryPrediction(gt[:, None, None], torch.ones(1, 1, 1, dtype=torch.float64), 0.5).to_mixture()
    nll = metrics.nll_per_instance(gmm.means[:, 0], gmm.scales[:, 0], gmm.rho[:, 0], gmm.weights[:, 0], gt)
    assert nll[0].tolist() == pytest.approx([math.log(2 * math.pi * 0.25)] * 4)


@pytest.mark.parametrize("spread, why", [
    pytest.param(0.0, "positive", id="zero-spread"),
    pytest.param(torch.tensor([0.1, 0.2]), "one per step", id="spread-of-the-wrong-length"),
])
def test_a_bad_spread_is_refused(spread, why):
    with pytest.raises(ValueError, match=why):
        TrajectoryPrediction(torch.zeros(1, 1, 1, 3, 2), torch.ones(1, 1, 1), spread).to_mixture()


@pytest.mark.parametrize("text, expected", [
    pytest.param("mine=cv", ("mine", "cv"), id="label"),
    pytest.param("py:pkg.mod:make?k=3", (None, "py:pkg.mod:make?k=3"), id="options-are-not-a-label"),
    pytest.param("dipa:runs/a=b/best.pt", (None, "dipa:runs/a=b/best.pt"), id="a-path-with-an-equals-sign"),
    pytest.param("v1.2=dipa:best.pt", ("v1.2", "dipa:best.pt"), id="dotted-label"),
])
def test_split_label(text, expected):
    assert split_label(text) == expected


def test_labels_keep_two_best_pt_apart_and_refuse_one_label_twice():
    assert list(labelled_specs(["dipa:/r/a/best.pt", "dipa:/r/b/best.pt"])) == ["dipa:a/best", "dipa:b/best"]
    assert labelled_specs(["x=cv", "cv:/p/cv.json"]) == {"x": "cv", "cv:cv": "cv:/p/cv.json"}
    with pytest.raises(UserInputError, match="two predictors are labelled 'cv'"):
        labelled_specs(["cv=dipa", "cv"])


def test_options_read_as_json_where_they_parse():
    assert parse_options("k=3&name=fast&on=true&w=[1,2]", "s") == {"k": 3, "name": "fast", "on": True, "w": [1, 2]}
    with pytest.raises(UserInputError, match="not key=value"):
        parse_options("k", "s")


def test_a_py_spec_runs_code_that_is_not_installed(plugin_file):
    import pickle

    predictor = load_plugin(f"py:{plugin_file}:make?k=3")
    assert predictor.k == 3 and predictor.window.future_frames == 30
    again = pickle.loads(pickle.dumps(predictor))      # as a spawned worker receives it: rebuilt from its spec
    assert again.spec == predictor.spec and again.k == 3


@pytest.mark.parametrize("factory, message", [
    pytest.param("broken_factory", "its factory raised RuntimeError: weights not found", id="factory-raises"),
    pytest.param("not_a_predictor", "has no `window`", id="no-window"),
    pytest.param("missing", "has no callable 'missing'", id="no-such-factory"),
])
def test_a_plugin_that_cannot_be_built_is_named_in_one_line(plugin_file, factory, message):
    with pytest.raises(UserInputError, match=message):
        load_plugin(f"py:{plugin_file}:{factory}")


def test_a_plugin_that_returns_no_prediction_is_named():
    from dipa.predictors.plugins import PluginPredictor

    with pytest.raises(PluginFailed, match="returned str; expected a GMMPrediction or a TrajectoryPrediction"):
        PluginPredictor("lying", __import__("types").SimpleNamespace(
            window=load_plugin_window(), predict=lambda batch, targets_only: "a guess")).predict(None)


def load_plugin_window():
    from dipa.prediction import PredictionWindow

    return PredictionWindow(None, 30)


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dipa_sumo.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("options, message", [
    pytest.param("fail=true", "raised ValueError: the model file is corrupt", id="raises-in-predict"),
    pytest.param("future_frames=20", "the predictors use different history/future lengths "
                                     "(cv:cv_synthetic: None + 30 frames, mine: None + 20 frames)",
                 id="window-unlike-the-others"),
    pytest.param("dt=0.2", "predicts steps of 0.2 s but the data has 0.1 s steps", id="another-frame-rate"),
])
def test_evaluate_names_a_failing_plugin_in_one_line(plugin_file, tmp_path, options, message):
    r = cli("evaluate", "--predictor", f"cv:{SHIPPED_CV}", "--predictor", f"mine=py:{plugin_file}:make?{options}",
            "--data", small_recording(tmp_path / "data"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_simulate_names_a_plugin_that_raises_and_keeps_what_was_scored(plugin_file, tmp_path):
    r = cli("simulate", "--scenario", "roundabout_1lane", "--predictor", f"py:{plugin_file}:make?fail=true",
            "--minutes", "0.2", "--warmup", "10", "--out", str(tmp_path / "run"), "--in-process")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "failed at step" in r.stderr and "ValueError: the model file is corrupt" in r.stderr


def test_a_plugin_is_scored_beside_cv_under_its_label(plugin_file, tmp_path, capsys):
    import json

    from dipa_sumo.cli import main

    out = tmp_path / "m.json"
    assert main(["evaluate", "--predictor", "cv", "--predictor", f"still=py:{plugin_file}:make",
                 "--data", small_recording(tmp_path / "data"), "--out", str(out)]) == 0
    m = json.loads(out.read_text())
    assert list(m["predictors"]) == ["cv", "still"] and m["predictors"]["still"]["K"] == 2
    assert m["paired"]["reference"] == "cv" and "still" in m["paired"]["differences"]


def test_the_documented_plugin_runs_as_written(tmp_path):
    import re

    from dipa.data.batch import collate
    from dipa.data.datasets import load_instances
    from dipa.data.specs import parse_spec

    page = (Path(__file__).resolve().parents[3] / "docs" / "predictors.md").read_text()
    code = re.search(r"## Your own predictor.*?```python\n(.*?)```", page, re.S).group(1)
    (tmp_path / "straight.py").write_text(code)
    predictor = load_plugin(f"py:{tmp_path / 'straight.py'}:make")
    instances = load_instances(parse_spec(small_recording(tmp_path / "data")), predictor.window.windowing())
    prediction = predictor.predict(collate(instances), targets_only=True)
    assert prediction.means.shape == (len(instances), 1, 1, 30, 2) and float(prediction.scales.max()) == 1.0
