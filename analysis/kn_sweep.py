"""The k_n trade-off recomputed from a simulate run's outputs: W_o = (1 - k_n) W_s + k_n W_n
needs no model, only the stored W_s, W_n, means, scales and the realised futures."""

from __future__ import annotations

import numpy as np

from analysis.runs import realised_paths
from dipa.eval import metrics
from dipa.io.prediction_file import PredictionArrays

# predictions per pass: the metrics' float64 temporaries stay bounded however long the run
CHUNK_ROWS = 20_000


def kn_sweep(preds: PredictionArrays, tracks, future_frames: int,
             k_values: np.ndarray | None = None,
             chunk_rows: int = CHUNK_ROWS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(k_n [S], predRMS at the last step [S] in m, NLL at the last step [S] in ln m^-2),
    over the predictions whose whole horizon was realised, `chunk_rows` at a time; k_n runs
    over 0, 0.1, ..., 1 unless `k_values` is given."""
    k_values = np.linspace(0.0, 1.0, 11) if k_values is None else k_values
    gt, mask = realised_paths(tracks, preds.scene, preds.track_id, preds.frame, future_frames)
    full = np.flatnonzero(mask.all(1))
    squared, nll = np.zeros(len(k_values)), np.zeros(len(k_values))
    for start in range(0, len(full), chunk_rows):
        rows = full[start:start + chunk_rows]
        mu, sigma, rho, truth = preds.means[rows], preds.scales[rows], preds.rho[rows], gt[rows]
        for i, k in enumerate(k_values):
            w = (1.0 - k) * preds.weights_s[rows] + k * preds.weights_n[rows]
            squared[i] += float(metrics.best_mode_sq_error(mu, w, truth)[:, -1].sum())
            nll[i] += float(metrics.nll_per_instance(mu, sigma, rho, w, truth)[:, -1].sum())
    n = len(full) if len(full) else np.nan
    return np.asarray(k_values), np.sqrt(squared / n), nll / n
