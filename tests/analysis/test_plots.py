import numpy as np
import pytest
from matplotlib.patches import Ellipse, Polygon

from analysis import plots
from dipa.prediction_file import read_predictions
from analysis.kn_sweep import kn_sweep
from analysis.runs import load_run, realised_paths
from analysis.scene_plot import box_corners, ellipse_of, plot_scenes
from dipa import metrics


def test_box_corners_by_hand():
    np.testing.assert_allclose(box_corners(0, 0, 0, 4, 2), [[2, 1], [2, -1], [-2, -1], [-2, 1]], atol=1e-12)
    np.testing.assert_allclose(box_corners(1, 1, np.pi / 2, 4, 2)[0], [0, 3], atol=1e-12)


@pytest.mark.parametrize("sx, sy, width, height, angle", [
    pytest.param(2.0, 1.0, 4.0, 2.0, 0.0, id="wide-along-x"),
    pytest.param(1.0, 2.0, 4.0, 2.0, 90.0, id="wide-along-y"),
])
def test_one_sigma_ellipse(sx, sy, width, height, angle):
    e = ellipse_of(sx, sy, 0.0, np.zeros(2))
    assert (e.width, e.height) == pytest.approx((width, height))
    assert abs(np.cos(np.radians(e.angle))) == pytest.approx(abs(np.cos(np.radians(angle))), abs=1e-9)


def test_horizon_plot_draws_the_metrics(online_run, tmp_path):
    run = load_run(online_run[0])
    fig = plots.plot_horizon(run.methods, tmp_path / "h.png")
    assert (tmp_path / "h.png").stat().st_size > 10_000
    drawn = fig.axes[0].lines[0].get_ydata()
    np.testing.assert_allclose(drawn, list(run.methods["cv"]["predRMS"].values()))
    assert len(fig.axes[2].patches) == 3 * len(run.methods)


def test_timeline_plot_has_one_point_per_scoring_tick(online_run, tmp_path):
    run = load_run(online_run[0])
    fig = plots.plot_timeline(run.online, tmp_path / "t.png")
    assert len(fig.axes[0].lines[0].get_xdata()) == len(run.online["predictors"]["cv"]["timeline"]) > 10


def test_kn_sweep_end_points_are_w_s_and_w_n(online_run):
    run = load_run(online_run[0])
    preds = read_predictions(online_run[0] / "predictions.parquet", "dipa")
    tracks = run.tracks()
    k, rms, nll = kn_sweep(preds, tracks, 30, np.array([0.0, 1.0]))
    gt, mask = realised_paths(tracks, preds.track_id, preds.frame, 30)
    full = mask.all(1)
    expected = metrics.pred_rms(preds.means[full], preds.weights_s[full], gt[full])[-1]
    assert rms[0] == pytest.approx(expected)
    expected_nll = metrics.nll(preds.means[full], preds.scales[full], preds.rho[full], preds.weights_n[full],
                               gt[full])[-1]
    assert nll[1] == pytest.approx(expected_nll)


def test_scene_plot_draws_boxes_history_and_ellipses(online_run, tmp_path):
    run = load_run(online_run[0])
    preds = read_predictions(online_run[0] / "predictions.parquet", "dipa")
    fig = plot_scenes(run.tracks(), preds, "dipa", tmp_path / "s.png", 10, moments=2)
    assert len(fig.axes) == 2
    ax = fig.axes[0]
    assert sum(isinstance(p, Ellipse) for p in ax.patches) >= 6 * 5      # K modes x 6 steps, >= 1 target
    assert sum(isinstance(p, Polygon) for p in ax.patches) >= 2           # vehicles as boxes
    assert ax.get_title().startswith("t = ")
