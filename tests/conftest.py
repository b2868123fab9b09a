"""Shared fixtures: where the real INTERACTION excerpts live, and small generated tracks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import settings

# The property tests draw the same examples on every machine and run, seeded by each test's
# own code, so that CI's result is the one a developer reruns; `pytest --hypothesis-profile
# explore` draws fresh ones (and keeps failures in .hypothesis/ to replay them)
settings.register_profile("reproducible", derandomize=True, database=None)
settings.register_profile("explore")
settings.load_profile("reproducible")

REPO = Path(__file__).resolve().parents[1]


def pinned_version(package: str) -> str:
    """The version pyproject.toml pins `package` to (`package==X`): the one place tests
    read a dependency's version from."""
    import tomllib

    for requirement in tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]:
        name, _, pinned = requirement.partition("==")
        if name.strip() == package:
            return pinned.split(";")[0].strip()
    raise KeyError(f"pyproject.toml pins no {package}")


SHARED_DATA = REPO.parent / "shared" / "data"
INTERACTION_DIR = SHARED_DATA / "interaction"


@pytest.fixture(scope="session", autouse=True)
def isolated_cache(tmp_path_factory):
    """Network builds, instance caches and imported scenarios go to fresh folders, not the
    user's ~/.cache and ~/.local/share."""
    import os

    saved = {k: os.environ.get(k) for k in ("DIPA_SUMO_CACHE", "DIPA_SUMO_SCENARIOS")}
    os.environ["DIPA_SUMO_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    os.environ["DIPA_SUMO_SCENARIOS"] = str(tmp_path_factory.mktemp("scenarios"))
    yield
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture
def interaction_dir() -> Path:
    if not INTERACTION_DIR.is_dir():
        pytest.skip(f"real INTERACTION excerpts not found at {INTERACTION_DIR} (../shared/data is absent)")
    return INTERACTION_DIR


def straight_track(track_id: str, x0: float, y0: float, vx: float, vy: float, frames: range,
                   scene: str = "s", agent_type: str = "car") -> pd.DataFrame:
    """A constant-velocity track: position at frame f is (x0, y0) + v * 0.1 * (f - first)."""
    f = np.asarray(frames)
    t = (f - f[0]) * 0.1
    return pd.DataFrame({
        "scene": scene, "track_id": track_id, "frame": f, "x": x0 + vx * t, "y": y0 + vy * t,
        "vx": vx, "vy": vy, "yaw": np.arctan2(vy, vx), "length": 4.0, "width": 2.0,
        "agent_type": agent_type,
    })


def small_recording(folder: Path) -> str:
    """An INTERACTION file of three cars driving side by side for 6 s in `folder`; its data
    spec (every track, no split)."""
    rows = "".join(f"{t},{f},{f * 100},car,{f * 0.8:.1f},{3.5 * t},8,0,0,4.5,1.8\n"
                   for t in (1, 2, 3) for f in range(1, 61))
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "vehicle_tracks_000.csv").write_text(
        "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n" + rows)
    return f"interaction:{folder}"


@pytest.fixture
def one_torch_thread():
    """torch on one thread for the test, as simulate runs it (a prediction worker needs it)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def online_run(tmp_path_factory):
    """One short real co-simulation run with cv, untrained map-free and map-aware DiPAs and
    an untrained map-aware MFP-general, shared by the online scoring and analysis tests:
    (run folder, OnlineResult, predictors by name)."""
    import torch

    from cosim.online_run import run_online
    from cosim.simulation import SumoSimulation
    from dipa.data.instances import WindowConfig
    from dipa.model.build import build_network
    from dipa.model.config import DiPAConfig
    from dipa.model.network import DiPA
    from dipa.model.predictor import DiPAPredictor
    from dipa.predictors.constant_velocity import ConstantVelocity

    out = tmp_path_factory.mktemp("online_run")
    torch.manual_seed(0)
    predictors = {"cv": ConstantVelocity(30), "dipa": DiPAPredictor(DiPA(DiPAConfig(hidden=16))),
                  "dipa_map": DiPAPredictor(DiPA(DiPAConfig(hidden=16, lanes=True))),
                  "mfp_map": DiPAPredictor(build_network(DiPAConfig(hidden=16, lanes=True, variant="mfp-general")))}
    with SumoSimulation("roundabout_1lane", minutes=1.0, warmup_s=40.0) as sim:
        result = run_online(sim, predictors, WindowConfig(), seed=2, out_dir=out, progress=False)
    return out, result, predictors
