import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from cosim.pool import run_tasks
from tests.finalised_at_exit import exit_output


def _fail(item: int) -> int:
    raise ValueError(f"task {item} failed")


def _interrupt_or_mark(item: tuple[str, str]) -> None:
    kind, path = item
    if kind == "interrupt":    # Ctrl-C, as it reaches every process of the group
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(30)
    Path(path).touch()


def test_a_worker_interrupted_by_ctrl_c_runs_none_of_its_queued_tasks(tmp_path):
    # one worker holds both tasks at once: the executor queues one more than it has workers
    script = ("from cosim.pool import run_tasks\n"
              "from tests.cosim.test_pool import _interrupt_or_mark\n"
              "try:\n"
              f"    run_tasks(_interrupt_or_mark, [('interrupt', {str(tmp_path / 'first')!r}), "
              f"('mark', {str(tmp_path / 'queued')!r})], backend='process', workers=1)\n"
              "except KeyboardInterrupt:\n"
              "    print('interrupted')\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.stdout.strip() == "interrupted"
    # the interpreter's exit waits for the pool's workers: a queued task would have run by now
    assert not (tmp_path / "first").exists() and not (tmp_path / "queued").exists()


def test_a_worker_exits_without_the_collectors_passes():
    # the pool waits for its workers' exit: with pandas and libsumo loaded, those passes
    # make most of it. The worker keeps a cycle that only such a pass would finalise
    out = exit_output("from cosim.pool import run_tasks\n"
                      "run_tasks(keep_a_cycle_until_exit, [None], backend='process', workers=1)")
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
