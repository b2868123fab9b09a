"""From data specs to instance sets, with the windowing each source uses by default."""

from __future__ import annotations

from dataclasses import replace

from dipa.data.instances import InstanceSet, WindowConfig, make_instances
from dipa.data.specs import DataSpec, load_spec
from dipa.errors import UserInputError


def window_for(spec: DataSpec, base: WindowConfig | None = None) -> WindowConfig:
    """The source's history/future lengths (INTERACTION 1 s / 3 s, NGSIM 3 s / 5 s) and
    instance stride."""
    base = base or WindowConfig()
    return replace(base, history_frames=spec.source.history_frames, future_frames=spec.source.future_frames,
                   stride=spec.stride)


def load_instances(spec: DataSpec, cfg: WindowConfig | None = None) -> InstanceSet:
    """All instances of one spec; its split picks targets, other tracks are context only."""
    tracks, in_split = load_spec(spec)
    instances = make_instances(tracks, cfg or window_for(spec), in_split=in_split)
    if len(instances) == 0:
        raise UserInputError(f"{spec}: no track is observed long enough to make an instance")
    return instances
