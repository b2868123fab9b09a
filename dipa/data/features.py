"""The names of the agent types and of the featuriser's channels, in their tensor order.

Kept apart from the track table and the featuriser, which need numpy and pandas, so that
what only needs these names or their number (a model's configuration, a command's
`--help`) loads neither.
"""

from __future__ import annotations

AGENT_TYPES: tuple[str, ...] = ("car", "truck", "bus", "motorcycle", "bicycle", "pedestrian")
# history [..., F]: position and velocity in m and m/s, heading as its cosine and sine
HISTORY_FEATURES: tuple[str, ...] = ("x", "y", "cos_yaw", "sin_yaw", "vx", "vy", "speed")
# attributes [..., C]: footprint in m, then the agent type one-hot
ATTRIBUTE_FEATURES: tuple[str, ...] = ("length", "width") + tuple(f"is_{t}" for t in AGENT_TYPES)
