"""From data specs to instance sets, with each source's default windowing and a disk cache."""

from __future__ import annotations

from dataclasses import replace

from dipa.data import cache
from dipa.data.instances import InstanceSet, WindowConfig, make_instances
from dipa.data.specs import DataSpec, load_spec
from dipa.errors import UserInputError


def window_for(spec: DataSpec, base: WindowConfig | None = None) -> WindowConfig:
    """The source's history/future lengths (INTERACTION 1 s / 3 s, NGSIM 3 s / 5 s) and
    instance stride."""
    base = base or WindowConfig()
    return replace(base, history_frames=spec.source.history_frames, future_frames=spec.source.future_frames,
                   stride=spec.stride)


def load_instances(spec: DataSpec, cfg: WindowConfig | None = None, use_cache: bool = True) -> InstanceSet:
    """All instances of one spec; its split picks targets, other tracks are context only.

    Reused from the cache when the same file contents were windowed the same way before.
    """
    cfg = cfg or window_for(spec)
    key = cache.cache_key(spec.source.files(spec.path), spec.scheme,
                          spec.split_key, cfg) if use_cache else None
    instances = cache.load_cached(key) if key else None
    if instances is None:
        tracks, in_split = load_spec(spec)
        if tracks.empty:
            raise UserInputError(f"{spec}: the files hold no track rows (a header only?)")
        instances = make_instances(tracks, cfg, in_split=in_split)
        if key:
            cache.store(key, instances)
    if len(instances) == 0:
        raise UserInputError(f"{spec}: no track is observed long enough to make an instance")
    return instances
