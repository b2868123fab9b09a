import pytest
import torch

from cosim.online_run import run_online
from cosim.simulation import SumoSimulation
from dipa.data.instances import WindowConfig
from dipa.model.config import DiPAConfig
from dipa.model.network import DiPA
from dipa.model.predictor import DiPAPredictor
from dipa.predictors.constant_velocity import ConstantVelocity


@pytest.fixture(scope="package")
def sim_run(tmp_path_factory):
    """A short real simulate run with cv and an (untrained) DiPA, as the report reads it."""
    out = tmp_path_factory.mktemp("sim_run")
    torch.manual_seed(0)
    predictors = {"cv": ConstantVelocity(30), "dipa:model.pt": DiPAPredictor(DiPA(DiPAConfig(hidden=16)))}
    with SumoSimulation("roundabout_1lane", minutes=1.0, warmup_s=40.0) as sim:
        run_online(sim, predictors, WindowConfig(), seed=1, out_dir=out, progress=False)
    return out
