import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from cosim.pool import START_METHODS, run_tasks
from sumo_scenarios.errors import ScenarioError
from tests.finalised_at_exit import exit_output

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]


def _fail(item: int) -> int:
    raise ValueError(f"task {item} failed")


def _interrupt_or_mark(item: tuple[str, str]) -> None:
    kind, path = item
    if kind == "interrupt":    # Ctrl-C, as it reaches every process of the group
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(30)
    Path(path).touch()


class _SignalledInItsFinaliser:
    def __del__(self):
        os.kill(os.getpid(), signal.SIGTERM)   # the stop arrives while Python runs a finaliser
        time.sleep(0.05)


def _signalled_in_a_finaliser(path: str) -> None:
    _SignalledInItsFinaliser()                 # collected at once, inside its __del__ the signal lands
    time.sleep(5)
    Path(path).touch()                         # the task went on: the stop was lost


def _sleep(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def _has_parent_only_module(_: object) -> bool:
    return "colorsys" in sys.modules


@pytest.mark.parametrize("method", START_METHODS)
def test_a_worker_interrupted_by_ctrl_c_runs_none_of_its_queued_tasks(tmp_path, method):
    # one worker holds both tasks at once: the executor queues one more than it has workers
    script = ("from cosim.pool import run_tasks\n"
              "from tests.cosim.test_pool import _interrupt_or_mark\n"
              "try:\n"
              f"    run_tasks(_interrupt_or_mark, [('interrupt', {str(tmp_path / 'first')!r}), "
              f"('mark', {str(tmp_path / 'queued')!r})], backend='process', workers=1, method={method!r})\n"
              "except KeyboardInterrupt:\n"
              "    print('interrupted')\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert done.stdout.strip() == "interrupted"
    # the interpreter's exit waits for the pool's workers: a queued task would have run by now
    assert not (tmp_path / "first").exists() and not (tmp_path / "queued").exists()


def test_a_stop_that_lands_in_a_finaliser_still_stops_the_task(tmp_path):
    script = ("from cosim.pool import run_tasks\n"
              "from tests.cosim.test_pool import _signalled_in_a_finaliser\n"
              "try:\n"
              f"    run_tasks(_signalled_in_a_finaliser, [{str(tmp_path / 'went_on')!r}], backend='process', "
              "workers=1)\n"
              "except KeyboardInterrupt:\n"
              "    print('interrupted')\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert done.stdout.strip() == "interrupted" and "Exception ignored" not in done.stderr, done.stderr
    assert not (tmp_path / "went_on").exists()


@pytest.mark.parametrize("method", START_METHODS)
def test_a_worker_exits_without_the_collectors_passes(method):
    # the pool waits for its workers' exit: with pandas and libsumo loaded, those passes
    # make most of it. The worker keeps a cycle that only such a pass would finalise
    out = exit_output("from cosim.pool import run_tasks\n"
                      f"run_tasks(keep_a_cycle_until_exit, [None], backend='process', workers=1, method={method!r})")
    assert out == ""


def test_a_shutdown_that_breaks_does_not_hide_what_stopped_the_run(monkeypatch):
    # Ctrl-C also reaches the pool's processes, so its pipes can break while it shuts down
    real = ProcessPoolExecutor.shutdown

    def breaking(self, wait=True, *, cancel_futures=False):
        real(self, wait=True, cancel_futures=cancel_futures)
        if cancel_futures:
            raise BrokenPipeError("the pool's pipe broke")

    monkeypatch.setattr(ProcessPoolExecutor, "shutdown", breaking)
    with pytest.raises(ValueError, match="task 0 failed"):
        run_tasks(_fail, [0], backend="process", workers=1)


def test_a_plain_process_on_linux_forks_its_workers_which_start_with_its_imports():
    script = ("import colorsys\n"    # imported here, not by the task's module
              "from cosim.pool import run_tasks, start_method\n"
              "from tests.cosim.test_pool import _has_parent_only_module\n"
              "print(start_method(), run_tasks(_has_parent_only_module, [None], workers=1)[0])\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=REPO,
                          check=True)
    assert done.stdout.split() == (["fork", "True"] if sys.platform == "linux" else ["spawn", "False"])


def start_methods_seen(script: str) -> list[str]:
    """start_method() at each report() in `script`, run by a new Python process: one that
    runs no other thread and has not imported torch, unlike this test process."""
    prelude = "from cosim.pool import start_method\n\n\ndef report():\n    print(start_method())\n\n\n"
    done = subprocess.run([sys.executable, "-c", prelude + script], capture_output=True, text=True, timeout=120,
                          cwd=REPO, check=True)
    return done.stdout.split()


linux_only = pytest.mark.skipif(sys.platform != "linux", reason="workers are forked on Linux only")


@linux_only
def test_a_second_thread_means_spawn_while_it_runs():
    assert start_methods_seen("import threading\n"
                              "release = threading.Event()\n"
                              "thread = threading.Thread(target=release.wait)\n"
                              "thread.start()\n"
                              "report()\n"
                              "release.set()\n"
                              "thread.join()\n"
                              "report()\n") == ["spawn", "fork"]


@linux_only
def test_torch_imported_means_spawn():
    assert start_methods_seen("report()\nimport torch\nreport()\n") == ["fork", "spawn"]


@linux_only
def test_a_loaded_libsumo_simulation_means_spawn():
    assert start_methods_seen("from cosim.simulation import SumoSimulation\n"
                              "with SumoSimulation('t_junction', 0.05, warmup_s=0.0) as sim:\n"
                              "    sim.reset(0)\n"
                              "    report()\n"
                              "report()\n") == ["spawn", "fork"]


@pytest.mark.parametrize("platform", ["darwin", "win32"])
def test_other_platforms_spawn(platform):
    assert start_methods_seen(f"import sys\nsys.platform = {platform!r}\nreport()\n") == ["spawn"]


def test_on_wait_is_called_in_the_callers_thread_while_the_tasks_run():
    calls = []
    results = run_tasks(_sleep, [0.5, 0.1], workers=2, on_wait=lambda: calls.append(threading.get_ident()))
    assert results == [0.5, 0.1]
    assert len(calls) >= 3 and set(calls) == {threading.get_ident()}    # every 0.1 s for at least 0.5 s


def test_an_unknown_start_method_is_refused():
    with pytest.raises(ScenarioError, match="unknown start method 'forkserver'"):
        run_tasks(_sleep, [0.0], workers=1, method="forkserver")
