"""Frame transforms: the one place where vectors turn between a parent frame and a frame
rotated by a heading (cos, sin). Arrays or tensors [..., 2]; c and s broadcast against
the leading axes."""

from __future__ import annotations

import numpy as np
import torch

Vectors = np.ndarray | torch.Tensor


def _stack(a: Vectors, b: Vectors) -> Vectors:
    return torch.stack([a, b], -1) if isinstance(a, torch.Tensor) else np.stack([a, b], -1)


def to_frame(v: Vectors, c: Vectors, s: Vectors) -> Vectors:
    """Parent-frame vectors seen from a frame whose x axis has heading (c, s) in the parent:
    (c x + s y, -s x + c y)."""
    x, y = v[..., 0], v[..., 1]
    return _stack(c * x + s * y, -s * x + c * y)


def from_frame(v: Vectors, c: Vectors, s: Vectors) -> Vectors:
    """The inverse of to_frame: vectors of that frame in the parent, (c x - s y, s x + c y)."""
    x, y = v[..., 0], v[..., 1]
    return _stack(c * x - s * y, s * x + c * y)


def rectangle_corners(xy: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Oriented rectangles: centres [..., 2] (m), yaw [...] (rad), sizes [...] (m) -> corners
    [..., 4, 2], front-left, front-right, rear-right, rear-left."""
    offsets = np.stack([np.array([0.5, 0.5, -0.5, -0.5]) * np.asarray(length)[..., None],
                        np.array([0.5, -0.5, -0.5, 0.5]) * np.asarray(width)[..., None]], -1)   # [..., 4, 2]
    return xy[..., None, :] + from_frame(offsets, np.cos(yaw)[..., None], np.sin(yaw)[..., None])
