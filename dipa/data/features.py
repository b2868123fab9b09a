"""The names of the agent types and of the featuriser's channels, in their tensor order.

Kept apart from the track table and the featuriser, which need numpy and pandas, so that
what only needs these names or their number (a model's configuration, a command's
`--help`) loads neither.
"""

from __future__ import annotations

AGENT_TYPES: tuple[str, ...] = ("car", "truck", "bus", "motorcycle", "bicycle", "pedestrian")
# Sizes (length, width, m) where a recording gives none: pedestrian files carry no size,
# and attributes, footprints and figures need finite ones.
DEFAULT_SIZE_M: dict[str, tuple[float, float]] = {
    "car": (4.5, 1.8), "truck": (10.0, 2.5), "bus": (12.0, 2.5), "motorcycle": (2.2, 0.8),
    "bicycle": (1.8, 0.6), "pedestrian": (0.5, 0.5),
}
# history [..., F]: position and velocity in m and m/s, heading as its cosine and sine
HISTORY_FEATURES: tuple[str, ...] = ("x", "y", "cos_yaw", "sin_yaw", "vx", "vy", "speed")
# attributes [..., C]: footprint in m, then the agent type one-hot
ATTRIBUTE_FEATURES: tuple[str, ...] = ("length", "width") + tuple(f"is_{t}" for t in AGENT_TYPES)
