import os
from concurrent.futures import ProcessPoolExecutor

import pytest

from cosim.pool import run_tasks


def _fail(item: int) -> int:
    raise ValueError(f"task {item} failed")


class _FinalisedWrites:
    def __init__(self, path: str):
        self.path = path
        self.cycle = self

    def __del__(self, open_=os.open, close=os.close):
        close(open_(self.path, os.O_CREAT | os.O_WRONLY))


_ALIVE_UNTIL_EXIT = []


def _leave_a_cycle_alive_until_exit(path: str) -> None:
    _ALIVE_UNTIL_EXIT.append(_FinalisedWrites(path))


def test_a_worker_exits_without_the_collectors_passes(tmp_path):
    # the pool waits for its workers' exit: with pandas and libsumo loaded, those passes
    # make most of it. Only such a pass would finalise the cycle and write its file
    marker = tmp_path / "finalised"
    run_tasks(_leave_a_cycle_alive_until_exit, [str(marker)], backend="process", workers=1)
    assert not marker.exists()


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
