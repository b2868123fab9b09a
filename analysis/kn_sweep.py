"""The k_n trade-off recomputed from a simulate run's outputs: W_o = (1 - k_n) W_s + k_n W_n
needs no model, only the stored W_s, W_n, means, scales and the realised futures."""

from __future__ import annotations

import numpy as np

from analysis.runs import realised_paths
from dipa import metrics
from dipa.prediction_file import PredictionArrays


def kn_sweep(preds: PredictionArrays, tracks, future_frames: int,
             k_values: np.ndarray = np.linspace(0.0, 1.0, 11)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(k_n [S], predRMS at the last step [S] in m, NLL at the last step [S] in ln m^-2),
    over the predictions whose whole horizon was realised."""
    gt, mask = realised_paths(tracks, preds.track_id, preds.frame, future_frames)
    full = mask.all(1)
    mu, sigma, rho, gt = preds.means[full], preds.scales[full], preds.rho[full], gt[full]
    rms, nll = [], []
    for k in k_values:
        w = (1.0 - k) * preds.weights_s[full] + k * preds.weights_n[full]
        rms.append(metrics.pred_rms(mu, w, gt)[-1])
        nll.append(metrics.nll(mu, sigma, rho, w, gt)[-1])
    return np.asarray(k_values), np.asarray(rms), np.asarray(nll)
