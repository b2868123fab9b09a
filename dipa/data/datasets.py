"""From data specs to instance sets, with each source's default windowing and a disk cache."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from dipa.data import cache
from dipa.data.instance_store import InstanceStore, StoreWriter
from dipa.data.instances import InstanceSet, WindowConfig, make_instances
from dipa.data.lane_context import LanePieces
from dipa.data.specs import DataSpec, load_spec
from dipa.errors import UserInputError
from dipa.runtime.progress import ProgressBar


def window_for(spec: DataSpec, base: WindowConfig | None = None) -> WindowConfig:
    """The source's history/future lengths (INTERACTION 1 s / 3 s, NGSIM 3 s / 5 s) and
    instance stride."""
    base = base or WindowConfig()
    return replace(base, history_frames=spec.source.history_frames, future_frames=spec.source.future_frames,
                   stride=spec.stride)


def load_instances(spec: DataSpec, cfg: WindowConfig | None = None, use_cache: bool = True) -> InstanceSet:
    """All instances of one spec; its split picks targets, other tracks are context only.

    `cfg` (e.g. a predictor's windowing) sets the history and future lengths; the stride
    between a track's instances is always the spec's (its hz, else the source's default).
    Each recording with a lanelet2 map (its INTERACTION `maps/<scenario>.osm`, or a SUMO
    export's own `map.osm`) gives its instances lane context. Reused from the cache when the
    same file contents (maps included) were windowed the same way before.
    """
    cfg = window_for(spec) if cfg is None else replace(cfg, stride=spec.stride)
    files, maps, key = _sources(spec, cfg)
    instances = cache.load_cached(key) if use_cache else None
    if instances is None:
        tracks, in_split = load_spec(spec)
        if tracks.empty:
            raise UserInputError(f"{spec}: the files hold no track rows (a header only?)")
        instances = make_instances(tracks, cfg, in_split=in_split, maps=_lane_pieces(maps),
                                   egos=recording_egos(spec, files))
        if use_cache:
            cache.store(key, instances)
    if len(instances) == 0:
        raise UserInputError(f"{spec}: no track is observed long enough to make an instance")
    return instances


def store_instances(spec: DataSpec, cfg: WindowConfig | None = None) -> InstanceStore:
    """The instances of load_instances, in the same order, in a ragged memory-mapped store
    (dipa.data.instance_store) in the cache: built one recording at a time, so that
    neither building nor training holds the whole set in memory. Reused like a cache entry."""
    from dipa.data.interaction import scene_name

    cfg = window_for(spec) if cfg is None else replace(cfg, stride=spec.stride)
    files, maps, key = _sources(spec, cfg)
    folder = cache.cache_dir() / f"{key}.store"
    if (store := cache.open_store(folder, key)) is not None:
        return store
    # a recording's vehicle and pedestrian files together (neighbours of each other), in
    # scene order, as make_instances orders one table of them all
    groups: dict[str, list[Path]] = {}
    for f in files:
        groups.setdefault(scene_name(f), []).append(f)
    pieces = _lane_pieces(maps)
    egos = recording_egos(spec, files)
    writer = StoreWriter(folder)
    try:
        for scene in ProgressBar(sorted(groups), desc=f"windowing {spec.scheme}", unit="recording", leave=False,
                                 disable=True if len(groups) < 4 else None):
            tracks, in_split = load_spec(spec, groups[scene])
            if not tracks.empty:
                writer.add(make_instances(tracks, cfg, in_split=in_split, maps=pieces, egos=egos))
        cache.seal_store(writer, key)
    except BaseException:
        writer.abort()
        raise
    store = InstanceStore(folder)
    if len(store) == 0:
        raise UserInputError(f"{spec}: no track is observed long enough to make an instance")
    return store


def _sources(spec: DataSpec, cfg: WindowConfig) -> tuple[list[Path], dict[str, Path], str]:
    """The spec's track files, its recordings' maps by scene, and the cache key of both (and
    of the branch files that name egos) windowed by `cfg`."""
    from dipa.data.interaction import branch_file

    files = spec.source.files(spec.path)
    maps = recording_maps(spec, files)
    branches = sorted({b for f in files if (b := branch_file(f)) is not None}) if _reads_interaction(spec) else []
    return files, maps, cache.cache_key(files + sorted(set(maps.values())) + branches, spec.scheme,
                                        spec.split_key, cfg)


def _lane_pieces(maps: dict[str, Path]) -> dict[str, LanePieces]:
    """Each scene's lane pieces, every map file read once."""
    read = {osm: LanePieces.of_lanelet2(osm) for osm in sorted(set(maps.values()))}
    return {scene: read[osm] for scene, osm in maps.items()}


def _reads_interaction(spec: DataSpec) -> bool:
    """Whether `spec` reads INTERACTION's layout (INTERACTION or a SUMO export), whose
    recordings may carry maps and branch files."""
    from dipa.data.interaction import load_interaction_file

    return spec.source.load_file is load_interaction_file


def recording_maps(spec: DataSpec, files: list[Path]) -> dict[str, Path]:
    """The lanelet2 map of each recording of `spec` that has one, by scene name; {} for a
    source whose files have no maps (NGSIM)."""
    from dipa.data.interaction import scene_maps

    return scene_maps(files) if _reads_interaction(spec) else {}


def recording_egos(spec: DataSpec, files: list[Path]) -> dict[str, str]:
    """The ego of each recording of `spec` that is an intervention branch, by scene name."""
    from dipa.data.interaction import scene_egos

    return scene_egos(files) if _reads_interaction(spec) else {}


def drivable_areas(spec: DataSpec) -> dict:
    """Each recording's drivable area test (DrivableArea.contains of its lanelet2 map's
    lanelets, dipa.data.lanes), by scene, for the recordings of `spec` that have a map."""
    from dipa.data.lanelet2_maps import read_lanelet2_map
    from dipa.data.lanes import DrivableArea

    read: dict = {}
    areas = {}
    for scene, osm in recording_maps(spec, spec.source.files(spec.path)).items():
        if osm not in read:
            read[osm] = DrivableArea.of_lanelet2(read_lanelet2_map(osm)).contains
        areas[scene] = read[osm]
    return areas
