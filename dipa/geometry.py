"""Frame transforms: the one place where vectors turn between a parent frame and a frame
rotated by a heading (cos, sin). Arrays or tensors [..., 2]; c and s broadcast against
the leading axes. Also the oriented rectangles (vehicle footprints) built on them."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch

    Vectors = np.ndarray | torch.Tensor


def _stack(a: Vectors, b: Vectors) -> Vectors:
    # torch is not imported here: a tensor exists only where torch is already loaded, and
    # processes that only simulate (generation workers) would pay its import at every start
    torch = sys.modules.get("torch")
    return torch.stack([a, b], -1) if torch is not None and isinstance(a, torch.Tensor) else np.stack([a, b], -1)


def to_frame(v: Vectors, c: Vectors, s: Vectors, out: np.ndarray | None = None) -> Vectors:
    """Parent-frame vectors seen from a frame whose x axis has heading (c, s) in the parent:
    (c x + s y, -s x + c y). `out` (numpy only): an array [..., 2], or a view of one, to
    write them into instead of a new array."""
    x, y = v[..., 0], v[..., 1]
    if out is None:
        return _stack(c * x + s * y, -s * x + c * y)
    np.add(c * x, s * y, out=out[..., 0])
    np.add(-s * x, c * y, out=out[..., 1])
    return out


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


def rectangles_overlap(xy_a: np.ndarray, yaw_a: np.ndarray, length_a: np.ndarray, width_a: np.ndarray,
                       xy_b: np.ndarray, yaw_b: np.ndarray, length_b: np.ndarray, width_b: np.ndarray) -> np.ndarray:
    """[...] whether oriented rectangles a and b (centres [..., 2] (m), yaw [...] (rad),
    sizes [...] (m)) overlap, touching included: the separating-axis test on the four
    edge directions, with each rectangle's extent along an axis from its half-sizes, so no
    corners are built."""
    return _half_size_overlap(xy_b - xy_a, np.cos(yaw_a), np.sin(yaw_a), length_a / 2, width_a / 2,
                              np.cos(yaw_b), np.sin(yaw_b), length_b / 2, width_b / 2)


def rectangles_distance(xy_a: np.ndarray, yaw_a: np.ndarray, length_a: np.ndarray, width_a: np.ndarray,
                        xy_b: np.ndarray, yaw_b: np.ndarray, length_b: np.ndarray, width_b: np.ndarray) -> np.ndarray:
    """[...] exact distance (m) between oriented rectangles a and b (centres [..., 2] (m), yaw
    [...] (rad), sizes [...] (m)); 0 where they overlap (rectangles_overlap)."""
    return _half_size_distance(xy_b - xy_a, np.cos(yaw_a), np.sin(yaw_a), length_a / 2, width_a / 2,
                               np.cos(yaw_b), np.sin(yaw_b), length_b / 2, width_b / 2)


def rectangles_within(xy_a: np.ndarray, yaw_a: np.ndarray, length_a: np.ndarray, width_a: np.ndarray,
                      xy_b: np.ndarray, yaw_b: np.ndarray, length_b: np.ndarray, width_b: np.ndarray,
                      margin_m: float) -> np.ndarray:
    """[...] bool: whether rectangles_distance of the same rectangles [...] is at most
    margin_m, computed exactly only where the largest gap along the four edge normals (a
    lower bound on the distance of two convex shapes) does not already exceed it."""
    d = np.asarray(xy_b, float) - xy_a
    shape = d.shape[:-1]
    d = d.reshape(-1, 2)
    ya, yb = (np.broadcast_to(y, shape).reshape(-1) for y in (yaw_a, yaw_b))
    la, wa, lb, wb = (np.broadcast_to(np.asarray(v, float) / 2, shape).reshape(-1)
                      for v in (length_a, width_a, length_b, width_b))
    ca, sa, cb, sb = np.cos(ya), np.sin(ya), np.cos(yb), np.sin(yb)
    cos_ab, sin_ab = np.abs(ca * cb + sa * sb), np.abs(sa * cb - ca * sb)
    dx, dy = d[:, 0], d[:, 1]
    gap = np.maximum.reduce([np.abs(ca * dx + sa * dy) - (la + lb * cos_ab + wb * sin_ab),
                             np.abs(-sa * dx + ca * dy) - (wa + lb * sin_ab + wb * cos_ab),
                             np.abs(cb * dx + sb * dy) - (lb + la * cos_ab + wa * sin_ab),
                             np.abs(-sb * dx + cb * dy) - (wb + la * sin_ab + wa * cos_ab)])
    within = gap <= margin_m
    e = np.flatnonzero(within)
    within[e] = _half_size_distance(d[e], ca[e], sa[e], la[e], wa[e], cb[e], sb[e], lb[e], wb[e]) <= margin_m
    return within.reshape(shape)


def _half_size_overlap(d: np.ndarray, ca: np.ndarray, sa: np.ndarray, la: np.ndarray, wa: np.ndarray,
                       cb: np.ndarray, sb: np.ndarray, lb: np.ndarray, wb: np.ndarray) -> np.ndarray:
    """The separating-axis test of rectangles a and b, b's centre at d [..., 2] from a's, by
    their headings (c, s) and half-sizes: on each of the four edge normals, the centres lie
    no further apart than the two extents along it."""
    cos_ab = np.abs(ca * cb + sa * sb)          # |cos| and |sin| of the heading difference
    sin_ab = np.abs(sa * cb - ca * sb)
    dx, dy = d[..., 0], d[..., 1]
    return ((np.abs(ca * dx + sa * dy) <= la + lb * cos_ab + wb * sin_ab)
            & (np.abs(-sa * dx + ca * dy) <= wa + lb * sin_ab + wb * cos_ab)
            & (np.abs(cb * dx + sb * dy) <= lb + la * cos_ab + wa * sin_ab)
            & (np.abs(-sb * dx + cb * dy) <= wb + la * sin_ab + wa * cos_ab))


def _half_size_distance(d: np.ndarray, ca: np.ndarray, sa: np.ndarray, la: np.ndarray, wa: np.ndarray,
                        cb: np.ndarray, sb: np.ndarray, lb: np.ndarray, wb: np.ndarray) -> np.ndarray:
    """The distance between rectangles a and b (as _half_size_overlap takes them), 0 where
    they overlap. Two disjoint convex polygons are closest at a corner of one of them, so it
    is the least distance of a corner of either to the other rectangle, each taken in that
    rectangle's frame, where it is a box about the origin: 8 corner-box distances instead
    of 32 corner-edge ones."""
    cos_ab, sin_ab = ca * cb + sa * sb, ca * sb - sa * cb       # b's heading in a's frame
    dx, dy = d[..., 0], d[..., 1]
    gap2 = np.minimum(
        _corners_box_gap2(ca * dx + sa * dy, -sa * dx + ca * dy, cos_ab, sin_ab, lb, wb, la, wa),
        _corners_box_gap2(-(cb * dx + sb * dy), sb * dx - cb * dy, cos_ab, -sin_ab, la, wa, lb, wb))
    return np.where(_half_size_overlap(d, ca, sa, la, wa, cb, sb, lb, wb), 0.0, np.sqrt(gap2))


def _corners_box_gap2(x: np.ndarray, y: np.ndarray, c: np.ndarray, s: np.ndarray, half_length: np.ndarray,
                      half_width: np.ndarray, box_half_length: np.ndarray, box_half_width: np.ndarray
                      ) -> np.ndarray:
    """The least squared distance (m^2) from the corners of a rectangle (centre (x, y),
    heading (c, s), half-sizes) to the box of the given half-sizes about the origin, along
    the axes; 0 for a corner inside it."""
    # the corners are the centre plus or minus the two diagonals (u + v) and (u - v)
    ux, uy, vx, vy = c * half_length, s * half_length, -s * half_width, c * half_width
    least = None
    for ex, ey in ((ux + vx, uy + vy), (ux - vx, uy - vy)):
        for sign in (1.0, -1.0):
            gx = np.maximum(np.abs(x + sign * ex) - box_half_length, 0.0)
            gy = np.maximum(np.abs(y + sign * ey) - box_half_width, 0.0)
            gap2 = gx * gx + gy * gy
            least = gap2 if least is None else np.minimum(least, gap2)
    return least
