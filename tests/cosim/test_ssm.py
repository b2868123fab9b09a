"""SUMO's surrogate-safety device: its log read from a real run, and matched to scored pairs."""

import pandas as pd
import pytest

from cosim.simulation import SumoSimulation
from cosim.ssm import SSM_THRESHOLDS, read_ssm, ssm_flags

pytestmark = pytest.mark.integration


def test_ssm_log_of_a_real_run_is_parsed():
    with SumoSimulation("junction_priority", 3.0, warmup_s=30.0, ssm=True) as sim:
        sim.reset(1)
        tracks = sim.run()
        sim.close()
        log = read_ssm(sim.ssm_log)
    assert len(log) > 5
    # the device also logs the warm-up, whose vehicles may have left before recording began
    assert log["ego"].isin(tracks["track_id"]).mean() > 0.5
    past = (log["min_ttc_s"] < SSM_THRESHOLDS["TTC"]) | (log["pet_s"] < SSM_THRESHOLDS["PET"]) | (
        log["max_drac_mps2"] > SSM_THRESHOLDS["DRAC"])
    assert past.any() and (log["end_s"] >= log["begin_s"]).all()


def test_ssm_flags_need_a_measure_past_its_threshold_inside_the_horizon():
    ssm = pd.DataFrame({"ego": ["a", "c"], "foe": ["b", "d"], "begin_s": [9.0, 9.0], "end_s": [15.0, 15.0],
                        "min_ttc_s": [3.0, 1.0], "min_ttc_time_s": [11.0, 20.0], "max_drac_mps2": [0.5, 0.5],
                        "max_drac_time_s": [11.0, 11.0], "pet_s": [0.6, 5.0], "pet_time_s": [12.0, 12.0]})
    pairs = pd.DataFrame({"track_a": ["b", "c", "a"], "track_b": ["a", "d", "b"], "frame": [100, 100, 130]})
    # b-a: PET 0.6 s at 12 s lies in (10, 13] s; c-d: its TTC 1.0 s is at 20 s, outside;
    # a-b predicted at 13 s: the PET at 12 s is before its horizon
    assert ssm_flags(pairs, ssm, 0.1, 30).tolist() == [True, False, False]
