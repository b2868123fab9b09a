import re

import numpy as np
import pyarrow.parquet as pq
import pytest
from matplotlib.patches import Ellipse, Polygon

from analysis import plots
from analysis.kn_sweep import kn_sweep
from analysis.runs import load_run, realised_paths
from analysis.scene_plot import ellipse_of, plot_scenes
from dipa.eval import metrics
from dipa.io.prediction_file import read_predictions

pytestmark = pytest.mark.integration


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
    _k, rms, nll = kn_sweep(preds, tracks, 30, np.array([0.0, 1.0]))
    gt, mask = realised_paths(tracks, preds.scene, preds.track_id, preds.frame, 30)
    full = mask.all(1)
    expected = metrics.pred_rms(preds.means[full], preds.weights_s[full], gt[full])[-1]
    assert rms[0] == pytest.approx(expected)
    expected_nll = metrics.nll(preds.means[full], preds.scales[full], preds.rho[full], preds.weights_n[full],
                               gt[full])[-1]
    assert nll[1] == pytest.approx(expected_nll)
    # in passes of a few predictions (a long run's bounded memory): the same figures
    _k_chunked, rms_chunked, nll_chunked = kn_sweep(preds, tracks, 30, np.array([0.0, 1.0]), chunk_rows=7)
    np.testing.assert_allclose(rms_chunked, rms, rtol=1e-9)
    np.testing.assert_allclose(nll_chunked, nll, rtol=1e-9)


def test_one_predictors_rows_are_read_and_means_are_stored_in_double_precision(online_run):
    import pyarrow as pa

    preds = read_predictions(online_run[0] / "predictions.parquet", "cv")
    means_type = pq.read_schema(online_run[0] / "predictions.parquet").field("means").type
    assert means_type.value_type.value_type.value_type == pa.float64()   # UTM metres keep their millimetres
    column = pq.read_table(online_run[0] / "predictions.parquet", columns=["predictor"]).column("predictor")
    assert len(preds.frame) == column.to_pylist().count("cv") < len(column)


def test_scene_plot_draws_boxes_history_and_ellipses(online_run, tmp_path):
    run = load_run(online_run[0])
    preds = read_predictions(online_run[0] / "predictions.parquet", "dipa")
    fig = plot_scenes(run.tracks(), preds, "dipa", tmp_path / "s.png", 10, moments=2)
    assert len(fig.axes) == 2
    ax = fig.axes[0]
    assert sum(isinstance(p, Ellipse) for p in ax.patches) >= 6 * 5      # K modes x 6 steps, >= 1 target
    assert sum(isinstance(p, Polygon) for p in ax.patches) >= 2           # vehicles as boxes
    # the simulation's clock, as the timeline counts it (warm-up included), not the export's frame
    shown = float(re.match(r"t = ([\d.]+) s \(simulated\)", ax.get_title()).group(1))
    assert shown in np.round(preds.time_s, 1) and shown > preds.frame.min() * 0.1


def test_scene_plot_labels_each_target_with_id_weight_and_error(online_run, tmp_path):
    run = load_run(online_run[0])
    preds = read_predictions(online_run[0] / "predictions.parquet", "dipa")
    ax = plot_scenes(run.tracks(), preds, "dipa", tmp_path / "s.png", 10, moments=1).axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels and all(re.match(r"^P?\d+: W_o max 0\.\d\d", t) for t in labels)
    # beside each box only its id, in its target's colour
    assert [t.get_text() for t in ax.texts] == [label.split(":")[0] for label in labels]
    assert len({t.get_color() for t in ax.texts}) == len(labels)


def test_predictor_keeps_its_colour_across_reports():
    assert plots.predictor_colour("dipa") == plots.predictor_colour("seed0/dipa") != plots.predictor_colour("cv")
    assert plots.predictor_colour("dipa:best") == plots.predictor_colour("dipa:best")


def test_kn_plot_marks_the_models_own_k_n(tmp_path):
    k = np.linspace(0, 1, 11)
    fig = plots.plot_kn_tradeoff(k, k + 1, k, 3.0, tmp_path / "k.png", "dipa", model_k_n=0.9)
    lines = [line for line in fig.axes[0].lines if list(line.get_xdata()) == [0.9, 0.9]]
    assert len(lines) == 1


def test_timeline_says_its_nll_horizon(online_run, tmp_path):
    run = load_run(online_run[0])
    fig = plots.plot_timeline(run.online, tmp_path / "t.png")
    assert "0.1-3 s" in fig.axes[1].get_title()


def test_network_plot_shows_direction_lights_and_crossings(tmp_path):
    import matplotlib.pyplot as plt

    from analysis.road_map import draw_sumo_network, interaction_area_centre
    from sumo_scenarios.build import build_network
    from sumo_scenarios.catalog import get_scenario

    fig, ax = plt.subplots()
    draw_sumo_network(ax, build_network(get_scenario("junction_signalised")))
    arrows = [t for t in ax.texts if t.arrow_patch is not None]
    assert len(arrows) >= 8                                           # two per approach and exit lane
    assert len(ax.lines) == 3                                         # red, amber, green lights
    plt.close(fig)
    # the merge's zoom holds its on-ramp's start (x = 150 m) and its joint (x = 370 m)
    cx, _ = interaction_area_centre(build_network(get_scenario("merge")))
    assert cx - 130 < 150 and cx + 130 > 370


def test_lanelet2_map_is_drawn_in_the_tracks_metres(interaction_dir):
    import matplotlib.pyplot as plt

    from analysis.road_map import draw_lanelet2_map

    fig, ax = plt.subplots()
    draw_lanelet2_map(ax, interaction_dir / "maps" / "DR_DEU_Roundabout_OF.osm")
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    plt.close(fig)
    assert 900 < x0 < x1 < 1100 and 900 < y0 < y1 < 1100               # DR_DEU_Roundabout_OF's extent


def test_cross_validated_augmentation_plot_draws_each_recipe_per_fold(tmp_path):
    from dipa.experiments.augmentation import summarise_arms

    def row(arm, fold, seed, fde):
        return {"arm": arm, "variant": "dipa", "seed": seed, "fold": fold,
                "metrics": {"minADE": fde / 2, "minFDE": fde, "MR": 0.0, "NLL": {"3.0": 1.0}}}
    rows = [row("real only", f, s, 1.0 + f) for f in (0, 1, 2) for s in (0, 1)]
    rows += [row("pretrain + fine-tune", f, s, 0.8 + f + 0.1 * s) for f in (0, 1, 2) for s in (0, 1)]
    fig = plots.plot_augmentation(summarise_arms(rows), tmp_path / "a.png", rows)
    assert len(fig.axes) == 3 and (tmp_path / "a.png").stat().st_size > 10_000
    per_fold = {line.get_label(): list(line.get_ydata()) for line in fig.axes[2].lines}
    assert per_fold["real only"] == [1.0, 2.0, 3.0]
    assert per_fold["pretrain + fine-tune"] == pytest.approx([0.85, 1.85, 2.85])   # mean of seeds 0 and 1
    assert "2 seeds x 3 cross-validation folds" in fig._suptitle.get_text()
    assert len(plots.plot_augmentation(summarise_arms(rows[:2]), tmp_path / "b.png", rows[:2]).axes) == 2
