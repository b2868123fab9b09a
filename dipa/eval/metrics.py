"""Evaluation metrics, exactly as docs/formats.md defines them; numpy arrays and torch tensors alike.

Shapes: mu [N, K, T, 2] (m), sigma [N, K, T, 2] (standard deviations, m), rho [N, K, T],
weights [N, K] (sum to 1), gt [N, T, 2] (m), mask [N, T] (True where the future is known).
Each function returns the type it was given (numpy in, numpy out).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import torch

from dipa.geometry import to_frame

Array = TypeVar("Array", np.ndarray, torch.Tensor)

NLL_SIGMA_FLOOR_M = 0.1
# The density cap is that of an isotropic normal with sigma 0.1 m: NLL >= ln(2 pi 0.01).
NLL_MIN = math.log(2.0 * math.pi * NLL_SIGMA_FLOOR_M**2)
LOG_2PI = math.log(2.0 * math.pi)


def _torch_in_out(fn: Callable) -> Callable:
    def wrapper(*args, **kwargs):
        was_numpy = any(isinstance(a, np.ndarray) for a in (*args, *kwargs.values()))

        def conv(a):
            return torch.as_tensor(a, dtype=torch.float64) if isinstance(a, np.ndarray) else a

        out = fn(*map(conv, args), **{k: conv(v) for k, v in kwargs.items()})
        if was_numpy and isinstance(out, torch.Tensor):
            return out.detach().cpu().numpy()
        return out
    wrapper.__doc__, wrapper.__name__ = fn.__doc__, fn.__name__
    return wrapper


def squared_norm(v: torch.Tensor) -> torch.Tensor:
    """[...] x^2 + y^2 of vectors v [..., 2], written out: torch reduces over a last axis of
    two more slowly than it multiplies and adds the two halves."""
    x, y = v.unbind(-1)
    return x * x + y * y


def _displacement(mu: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """[N, K, T] Euclidean distance of each mode to the ground truth (m)."""
    return squared_norm(mu - gt[:, None]).sqrt()


@_torch_in_out
def min_ade(mu: Array, gt: Array) -> Array:
    """[N] min over modes of the mean displacement over T steps (m)."""
    return _displacement(mu, gt).mean(-1).min(-1).values


@_torch_in_out
def min_fde(mu: Array, gt: Array) -> Array:
    """[N] min over modes of the displacement at the last step (m)."""
    return _displacement(mu[..., -1:, :], gt[..., -1:, :])[..., 0].min(-1).values


@_torch_in_out
def miss_rate(mu: Array, gt: Array, threshold: float = 2.0) -> float:
    """Fraction of instances whose minFDE exceeds `threshold` metres (paper: 2 m); a NaN
    minFDE counts as a miss, never as a hit."""
    return float((~(min_fde(mu, gt) <= threshold)).double().mean())


@_torch_in_out
def missed_interpret(mu: Array, gt: Array, gt_yaw: Array, gt_speed: Array) -> Array:
    """[N] INTERPRET challenge miss rule at the last step: a mode hits when its error, in the
    ground truth's heading frame (gt_yaw [N] rad, gt_speed [N] m/s), is within 1 m laterally
    and within a longitudinal bound of 1 m below 1.4 m/s, 2 m above 11 m/s, linear between;
    True where no mode hits."""
    err = mu[..., -1, :] - gt[:, None, -1, :]                               # [N, K, 2]
    lon, lat = to_frame(err, torch.cos(gt_yaw)[:, None], torch.sin(gt_yaw)[:, None]).abs().unbind(-1)
    lon_bound = 1.0 + torch.clamp((gt_speed - 1.4) / (11.0 - 1.4), 0.0, 1.0)
    hit = (lat <= 1.0) & (lon <= lon_bound[:, None])          # NaN errors compare False: a miss
    return ~hit.any(-1)


@_torch_in_out
def miss_rate_interpret(mu: Array, gt: Array, gt_yaw: Array, gt_speed: Array) -> float:
    """Fraction of instances missed under the INTERPRET rule (`missed_interpret`)."""
    return float(missed_interpret(mu, gt, gt_yaw, gt_speed).double().mean())


def _masked_mean_over_n(values: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    if mask is None:
        return values.mean(0)
    m = mask.to(values.dtype)
    return (values * m).sum(0) / m.sum(0)


@_torch_in_out
def best_mode_sq_error(mu: Array, weights: Array, gt: Array) -> Array:
    """[N, T] squared error (m^2) of each instance's most probable mode (argmax weights)."""
    chosen = mu[torch.arange(mu.shape[0]), weights.argmax(-1)]              # [N, T, 2]
    return squared_norm(chosen - gt)


@_torch_in_out
def pred_rms(mu: Array, weights: Array, gt: Array, mask: Array | None = None) -> Array:
    """[T] RMS over instances of the error of the most probable mode (argmax weights), m."""
    return _masked_mean_over_n(best_mode_sq_error(mu, weights, gt), None if mask is None else mask.bool()).sqrt()


def component_log_density(mu: torch.Tensor, sigma: torch.Tensor, rho: torch.Tensor,
                          x: torch.Tensor) -> torch.Tensor:
    """ln N(x_t; mu_mt, Sigma_mt) of each mode, closed form.

    mu, sigma [..., K, T, 2], rho [..., K, T], x [..., T, 2] -> [..., K, T] (ln m^-2).
    Written out rather than through torch.distributions: about 5x faster on CPU; one log
    of the product sigma_x sigma_y sqrt(1 - rho^2) instead of three logs saves more.
    """
    dx, dy = ((x.unsqueeze(-3) - mu) / sigma).unbind(-1)
    one_minus = 1.0 - rho * rho
    z = (dx * dx + dy * dy - 2.0 * rho * dx * dy) / one_minus
    return -(torch.log(sigma[..., 0] * sigma[..., 1] * torch.sqrt(one_minus)) + LOG_2PI + 0.5 * z)


def gmm_log_density(mu: torch.Tensor, sigma: torch.Tensor, rho: torch.Tensor,
                    log_weights: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """ln sum_m W_m N(x_t; mu_mt, Sigma_mt) with logsumexp; log_weights [..., K] -> [..., T]."""
    return torch.logsumexp(component_log_density(mu, sigma, rho, x) + log_weights.unsqueeze(-1), dim=-2)


@_torch_in_out
def nll_per_instance(mu: Array, sigma: Array, rho: Array, weights: Array, gt: Array,
                     thresholded: bool = True) -> Array:
    """[N, T] -ln of the mixture density at the ground truth (ln m^-2); thresholded caps the
    density at that of a normal with sigma 0.1 m, so the value is >= NLL_MIN (about -2.767)."""
    value = -gmm_log_density(mu, sigma, rho, torch.log(weights.clamp_min(1e-300)), gt)
    return value.clamp_min(NLL_MIN) if thresholded else value


@_torch_in_out
def nll(mu: Array, sigma: Array, rho: Array, weights: Array, gt: Array,
        thresholded: bool = True, mask: Array | None = None) -> Array:
    """[T] NLL per step averaged over instances (ln m^-2), see `nll_per_instance`."""
    per = nll_per_instance(mu, sigma, rho, weights, gt, thresholded=thresholded)
    return _masked_mean_over_n(per, None if mask is None else mask.bool())


@_torch_in_out
def offroad_mass(inside: Array, weights: Array) -> Array:
    """[N] the share of mode weight whose mean path leaves the drivable area at any step:
    inside [N, K, T] bool (each mode's mean at each step on the road), weights [N, K] (W_o)."""
    leaves = ~inside.bool().all(-1)
    return (weights * leaves.to(weights.dtype)).sum(-1)


@_torch_in_out
def brier_min_fde(mu: Array, weights: Array, gt: Array) -> Array:
    """[N] Argoverse 2 brier-minFDE: minFDE + (1 - p)^2, p the weight of the endpoint-best mode."""
    fde = _displacement(mu[..., -1:, :], gt[..., -1:, :])[..., 0]           # [N, K]
    best = fde.argmin(-1)
    p = weights[torch.arange(mu.shape[0]), best]
    return fde.min(-1).values + (1.0 - p) ** 2
