from concurrent.futures import ProcessPoolExecutor

import pytest

from cosim.pool import run_tasks
from tests.finalised_at_exit import exit_output


def _fail(item: int) -> int:
    raise ValueError(f"task {item} failed")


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
