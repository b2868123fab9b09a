"""Prediction in a worker process beside the simulation gives the outputs of a run in one
process, byte for byte, and its failures say what happened."""

import hashlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import torch

from cosim.online_run import run_online
from cosim.prediction_worker import WorkerDied, worker_is_possible
from cosim.simulation import SumoSimulation
from dipa.data.instances import WindowConfig
from dipa.model.config import DiPAConfig
from dipa.model.network import DiPA
from dipa.model.predictor import DiPAPredictor
from dipa.predictors.constant_velocity import ConstantVelocity
from dipa.runtime.cpu import usable_cores

pytestmark = [pytest.mark.skipif(sys.platform != "linux", reason="prediction workers are forked on Linux only"),
              pytest.mark.usefixtures("one_torch_thread"), pytest.mark.integration]


def file_hashes(folder: Path) -> dict[str, str]:
    return {f.relative_to(folder).as_posix(): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted(folder.rglob("*")) if f.is_file()}


@pytest.mark.slow
def test_a_worker_writes_the_same_files_as_one_process(tmp_path):
    torch.manual_seed(0)
    predictors = {"cv": ConstantVelocity(30), "dipa": DiPAPredictor(DiPA(DiPAConfig(hidden=16)))}
    results = {}
    for worker in (False, True):
        # 2 minutes: two minute flushes and spills, and pairs scored for conflicts
        with SumoSimulation("roundabout_1lane", minutes=2.0, warmup_s=40.0) as sim:
            results[worker] = run_online(sim, predictors, WindowConfig(), seed=4, out_dir=tmp_path / str(worker),
                                         progress=False, conflicts=True, worker=worker)
    assert [results[w].worker for w in (False, True)] == [False, True]
    assert results[True].prediction_ticks == results[False].prediction_ticks > 100
    one, beside = file_hashes(tmp_path / "False"), file_hashes(tmp_path / "True")
    assert {"online_metrics.json", "predictions.parquet", "conflicts.parquet"} <= set(one)
    assert beside == one


def test_a_worker_that_dies_is_reported_with_its_exit_code(tmp_path):
    class Dying(ConstantVelocity):
        def predict_scene(self, scene):
            os._exit(3)

    with SumoSimulation("roundabout_1lane", minutes=0.5, warmup_s=40.0) as sim:
        with pytest.raises(WorkerDied, match=r"exit code 3\).*--in-process"):
            run_online(sim, {"cv": Dying(30)}, WindowConfig(), seed=0, out_dir=tmp_path, progress=False, worker=True)


def test_no_worker_is_forked_with_torch_on_two_threads():
    torch.set_num_threads(2)       # one_torch_thread puts it back
    assert worker_is_possible() == "torch runs on 2 threads, and a forked worker can run on one only"
    torch.set_num_threads(1)
    assert worker_is_possible() is None


def test_no_worker_is_forked_beside_another_thread(tmp_path):
    stop = threading.Event()
    other = threading.Thread(target=stop.wait)
    other.start()
    try:
        assert worker_is_possible() == "another thread is running"
        with SumoSimulation("roundabout_1lane", minutes=0.5, warmup_s=40.0) as sim:
            with pytest.raises(RuntimeError, match="cannot predict in a worker process: another thread is running"):
                run_online(sim, {"cv": ConstantVelocity(30)}, WindowConfig(), seed=0, out_dir=None, progress=False,
                           worker=True)
            result = run_online(sim, {"cv": ConstantVelocity(30)}, WindowConfig(), seed=0, out_dir=None,
                                progress=False)
        assert result.worker is False and result.prediction_ticks > 0
    finally:
        stop.set()
        other.join()


@pytest.mark.skipif(usable_cores() < 2, reason="simulate forks its worker where there are two cores or more")
def test_ctrl_c_at_the_terminal_stops_simulate_and_its_worker_and_keeps_what_was_scored(tmp_path):
    out = tmp_path / "run"
    # a terminal's Ctrl-C goes to the whole foreground process group: simulate and its worker
    run = subprocess.Popen([sys.executable, "-c", "from dipa_sumo.cli import main; main()", "simulate",
                            "--scenario", "roundabout_1lane",
                            "--predictor", "cv", "--minutes", "60", "--warmup", "40", "--out", str(out), "--force"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    children = Path(f"/proc/{run.pid}/task/{run.pid}/children")
    if not children.exists():
        run.kill()
        pytest.skip("this kernel does not list a process's children in /proc")
    deadline = time.monotonic() + 120
    while run.poll() is None and not children.read_text().split() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert children.read_text().split(), "simulate forked no prediction worker"
    # the Ctrl-C once the first scored predictions are flushed: their file is open under its temporary name
    while run.poll() is None and not list(out.glob(".predictions.parquet.*.tmp")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert list(out.glob(".predictions.parquet.*.tmp")), "no scored prediction was flushed"
    os.killpg(run.pid, signal.SIGINT)
    _, err = run.communicate(timeout=120)
    assert run.returncode == 130, err
    assert "interrupted (Ctrl-C) at step" in err and "Traceback" not in err
    metrics = (out / "online_metrics.json").read_text()
    assert '"stopped_early": "interrupted (Ctrl-C) at step' in metrics
    assert (out / "predictions.parquet").is_file()


def test_an_error_in_the_worker_comes_back_with_its_traceback(tmp_path):
    class NotAPrediction(ConstantVelocity):
        def predict_scene(self, scene):
            return "not a prediction"      # returned fine, then fails where it is checked

    with SumoSimulation("roundabout_1lane", minutes=0.5, warmup_s=40.0) as sim:
        with pytest.raises(WorkerDied, match=r"the prediction worker failed: AttributeError.*traceback:\n") as info:
            run_online(sim, {"cv": NotAPrediction(30)}, WindowConfig(), seed=0, out_dir=tmp_path, progress=False,
                       worker=True)
    assert "online_predicting.py" in info.value.worker_traceback
