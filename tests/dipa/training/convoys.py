"""Training instances of several widths: convoys of cars far enough apart that each
instance holds exactly its own convoy."""

import pandas as pd

from dipa.data.instances import InstanceSet, WindowConfig, make_instances
from tests.conftest import straight_track


def convoy_instances(sizes: list[int]) -> InstanceSet:
    """One instance per car (45 frames each), in convoys of the given sizes, 200 m apart
    (beyond the 50 m neighbour radius): the instances' agent counts are the sizes."""
    tracks = pd.concat([straight_track(f"c{c}_{k}", 200.0 * c, 6.0 * k, 8.0 + k, 0.3 * k, range(45))
                        for c, size in enumerate(sizes) for k in range(size)], ignore_index=True)
    return make_instances(tracks, WindowConfig())
