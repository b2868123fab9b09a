"""Track files (INTERACTION csv, NGSIM text) with mutated bytes: a validated track table
whose instances are finite, or one user error."""

import numpy as np
from hypothesis import HealthCheck, given, settings

from dipa.data.instances import WindowConfig, make_instances
from dipa.data.interaction import load_interaction_file
from dipa.data.ngsim import load_ngsim_file
from tests.dipa.data.ngsim_fixture import ngsim_rows, write_ngsim
from tests.fuzz.mutations import accepted, mutated, written

HEADER = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n"
INTERACTION = (HEADER + "".join(f"{t},{f},{f * 100},car,{f * 0.8:.3f},{3.5 * t:.3f},8.000,0.000,0.000,4.500,1.800\n"
                                for t in (1, 2) for f in range(1, 26))).encode()
FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _usable(tracks) -> None:
    if len(tracks):
        inst = make_instances(tracks, WindowConfig(history_frames=10, future_frames=5, stride=5))
        for name in ("history", "future", "attributes"):
            assert np.isfinite(getattr(inst, name)).all()


@FUZZ
@given(data=mutated(INTERACTION))
def test_a_mutated_interaction_file_is_read_whole_or_refused_in_one_error(tmp_path_factory, data):
    tracks = accepted(load_interaction_file, written(tmp_path_factory, "vehicle_tracks_000.csv", data))
    if tracks is not None:
        _usable(tracks)


def _ngsim_bytes(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("ngsim_seed") / "r.txt"
    write_ngsim(path, ngsim_rows(1, np.arange(0, 30), 12.0, 0.0, 20.0))
    return path.read_bytes()


def test_a_mutated_ngsim_file_is_read_whole_or_refused_in_one_error(tmp_path_factory):
    original = _ngsim_bytes(tmp_path_factory)

    @FUZZ
    @given(data=mutated(original))
    def check(data):
        tracks = accepted(load_ngsim_file, written(tmp_path_factory, "r.txt", data))
        if tracks is not None:
            _usable(tracks)

    check()
